"""The physics bounds on what an agent may claim, from the scenario (pure).

An agent's camera adds ``dt / sigma`` of information per POI seen, ``sigma = k m c d^2``
(``sensor.variance_coeff`` ``k``, the inspection-sensor fault multiplier ``m``, the reported
variance's calibration factor ``c = exp(b + e)``, the range ``d``; paper eq. "information_gain").
So one agent adds to one POI at most ``1 / (k m_min c_min d_min^2)`` per second, where

* ``d_min = CLAIM_MIN_RANGE_M``: no camera is closer than that to the surface it images (a
  spacecraft is far larger; the shipped scenarios fly tens of metres out);
* ``m_min`` = the smallest ``inspection_sensor`` magnitude in the scenario's faults (1 if none
  is below 1), a fault that makes the camera better being a fault all the same;
* ``c_min = exp(-CALIBRATION_SIGMAS * sensor.sigma_calibration_noise)`` (bias and white part);

and ``H_i = sum phi psi dI <= max(phi) max(psi) sum dI`` with ``psi = 1 / I^2 <= prior_variance^2``
(information never falls below the prior). The bounds are deliberately loose (honest claims sit
orders of magnitude below them): what exceeds them is impossible, not merely unlikely.
"""

from __future__ import annotations

import math

from swarm_fdir.scenario import Scenario
from swarm_fdir.scenario.faults import INSPECTION_SENSOR
from swarm_fdir.wire.schema import Limits

CLAIM_MIN_RANGE_M = 0.1
"""The closest range [m] a claim may imply between a camera and a POI (module doc)."""

CALIBRATION_SIGMAS = 12.0
"""Standard deviations of the log calibration error allowed (6 for the bias, 6 for the noise)."""


def claim_limits(scenario: Scenario, n_pois: int, importance_max: float) -> Limits:
    """The :class:`Limits` of a scenario with the physics bounds on claims (module doc)."""
    sensor = scenario.sensor
    multipliers = [f.magnitude for f in scenario.faults if f.type == INSPECTION_SENSOR.name]
    m_min = min([1.0, *multipliers])
    c_min = math.exp(-CALIBRATION_SIGMAS * sensor.sigma_calibration_noise)
    rate = 1.0 / (sensor.variance_coeff * m_min * c_min * CLAIM_MIN_RANGE_M**2)
    psi_max = scenario.target.prior_variance**2
    return Limits(
        n_agents=scenario.agents.count,
        n_pois=n_pois,
        max_gain_rate=rate,
        max_h_per_gain=importance_max * psi_max,
        max_inv_range_sq=1.0 / CLAIM_MIN_RANGE_M**2,
        dt_s=scenario.time.dt_s,
    )
