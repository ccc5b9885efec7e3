"""The fault plan (truth labels): which agent is faulty, how, and from when (only the sim reads it).

Magnitudes, per type (SI units inside; docs/scenario.md gives the file units):

* ``orbit_actuator``: 1-sigma (per axis, LVLH) of a random velocity impulse in m/s, one impulse
  every ``ORBIT_IMPULSE_PERIOD_S`` of sim time from the fault start (the first at the start);
* ``pointing_actuator``: 1-sigma pointing error in rad (per axis perpendicular to the boresight),
  redrawn every tick, added on top of the slew-limited attitude;
* ``inspection_sensor``: variance multiplier of the camera (4: a quarter of the information);
* ``nav_sensor``: navigation position bias in m along a fixed random direction drawn once;
* ``spurious_report``: the agent lies by a multiplier; mode ``scaled`` (default): on the reported
  ``H_i`` increments only; mode ``consistent``: on the information it books (map, shares,
  reported gains and ``1/d^2`` sums, and so ``H_i`` through its own ``psi``), with its booked
  ranges divided by ``sqrt(multiplier)`` -- the images claimed as if taken closer -- so that its
  reported ratios (sensor, psi, range residual) stay those of a healthy agent;
* ``transmitter_loss``: nothing leaves the agent's radio.

Modes and keys added by issue 36 (all off by default):

* ``orbit_actuator`` mode ``bias``: a constant thruster bias, the same impulse of ``magnitude``
  m/s along one fixed LVLH direction (drawn once) every ``ORBIT_IMPULSE_PERIOD_S``;
* ``pointing_actuator`` mode ``stuck``: the camera frozen at its attitude at the fault start
  (no magnitude);
* ``spurious_report`` mode ``counts``: each image booked ``magnitude`` times -- its
  observation count, booked information, range and ``1/d^2`` sums alike, so every per-image
  ratio stays healthy (:attr:`SensorEffects.count_gain`);
* ``ramp_s`` (any type with a magnitude): an incipient fault, its magnitude growing linearly
  from healthy (0, or 1 for a multiplier) to ``magnitude`` over ``ramp_s`` seconds;
* ``colluding_with``: two liars telling the same lie (the parser checks the pair); each one's
  truth effect is its own lie.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, fields

import numpy as np

from swarm_fdir.inspection.vectors import Vec, as_vec, dot_blas, norm
from swarm_fdir.scenario import FaultSpec
from swarm_fdir.scenario.faults import FAULT_BY_NAME, Effect, Sizing

ORBIT_IMPULSE_PERIOD_S = 60.0


class ActiveFault(FaultSpec):
    """A fault of the plan (its :class:`~swarm_fdir.scenario.FaultSpec`, one definition of the
    fields) with what the truth asks of it; :class:`FaultPlan` gives each its own random stream."""

    @property
    def effect(self) -> Effect:
        """The truth channel the fault acts on (``scenario.faults``)."""
        return FAULT_BY_NAME[self.type].effect

    def ramp_fraction(self, t_s: float) -> float:
        """How much of the magnitude acts at ``t_s``: ``(t - start) / ramp_s`` up to 1 (an
        incipient fault), 1 without a ramp."""
        if self.ramp_s <= 0.0:
            return 1.0
        return min(1.0, max(0.0, (t_s - self.start_s) / self.ramp_s))

    def magnitude_at(self, t_s: float) -> float:
        """The magnitude acting at ``t_s`` (SI): ramped from healthy (0, or 1 for a multiplier)."""
        if self.ramp_s <= 0.0:
            return self.magnitude
        frac = self.ramp_fraction(t_s)
        if FAULT_BY_NAME[self.type].sizing is Sizing.MULTIPLIER:
            return 1.0 + frac * (self.magnitude - 1.0)
        return frac * self.magnitude

    def active(self, t_s: float) -> bool:
        """True while the fault acts at time ``t_s`` (start inclusive, end exclusive)."""
        return self.start_s <= t_s < self.end_s


@dataclass(frozen=True)
class SensorEffects:
    """What the fault plan does to one agent's sensor frame at one time (healthy: the defaults).

    ``variance_mult`` (inspection sensor), ``nav_bias_m`` (LVLH, m; nav sensor), ``report_gain``,
    ``booked_gain`` and ``count_gain`` (spurious report), ``tx_enabled`` (transmitter loss),
    ``report_valid`` (invalid messages)."""

    variance_mult: float = 1.0
    nav_bias_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    report_gain: float = 1.0
    booked_gain: float = 1.0
    tx_enabled: bool = True
    count_gain: float = 1.0
    report_valid: bool = True


HEALTHY = SensorEffects()


class FaultPlan:
    """Evaluates the scenario's fault list tick by tick.

    Args:
        faults: ``scenario.faults`` (``FaultSpec`` items).
        seed: the sim's fault ``SeedSequence``; each fault gets its own spawned child.
        dt_s: tick length (for impulse scheduling).
    """

    def __init__(
        self, faults: Sequence[FaultSpec], seed: np.random.SeedSequence, dt_s: float
    ) -> None:
        self.dt_s = dt_s
        self.faults = [
            ActiveFault(**{k.name: getattr(f, k.name) for k in fields(f)}) for f in faults
        ]
        children = seed.spawn(max(1, len(self.faults)))
        self.rngs = [np.random.default_rng(c) for c in children[: len(self.faults)]]
        self._effects = [f.effect for f in self.faults]
        self._nav_bias_dir: dict[int, np.ndarray] = {}
        for i, (fault, rng) in enumerate(zip(self.faults, self.rngs, strict=True)):
            if fault.effect is Effect.NAV_BIAS:
                d = rng.normal(size=3)
                self._nav_bias_dir[i] = d / np.linalg.norm(d)
        self._thrust_dir: dict[int, np.ndarray] = {}
        for i, (fault, rng) in enumerate(zip(self.faults, self.rngs, strict=True)):
            if fault.effect is Effect.VELOCITY_IMPULSE and fault.mode == "bias":
                d = rng.normal(size=3)
                self._thrust_dir[i] = d / np.linalg.norm(d)
        self._stuck_boresight: dict[int, np.ndarray] = {}
        self._started: set[int] = set()
        self._faulty_agents = frozenset(f.agent for f in self.faults)

    def _active(self, agent: int, effect: Effect, t_s: float):
        """``(index, fault)`` of ``agent``'s faults acting on ``effect`` at ``t_s``."""
        for i, fault in enumerate(self.faults):
            if fault.agent == agent and self._effects[i] is effect and fault.active(t_s):
                yield i, fault

    def newly_started(self, t_s: float) -> list[ActiveFault]:
        """Faults whose start falls at or before ``t_s`` and were not reported yet."""
        out = []
        for i, fault in enumerate(self.faults):
            if i not in self._started and fault.start_s <= t_s:
                self._started.add(i)
                out.append(fault)
        return out

    def sensor_effects(self, agent: int, t_s: float) -> SensorEffects:
        """The frame's fault effects on ``agent`` at ``t_s``: :meth:`variance_multiplier`,
        :meth:`nav_bias_m`, :meth:`report_gain`, :meth:`booked_gain` and :meth:`tx_enabled`
        in one (an agent the plan never names gets ``HEALTHY`` without a loop)."""
        if agent not in self._faulty_agents:
            return HEALTHY
        x, y, z = self.nav_bias_m(agent, t_s).tolist()
        return SensorEffects(
            variance_mult=self.variance_multiplier(agent, t_s),
            nav_bias_m=(x, y, z),
            report_gain=self.report_gain(agent, t_s),
            booked_gain=self.booked_gain(agent, t_s),
            tx_enabled=self.tx_enabled(agent, t_s),
            count_gain=self.count_gain(agent, t_s),
            report_valid=self.report_valid(agent, t_s),
        )

    def delta_v_lvlh_mps(self, agent: int, t_s: float) -> np.ndarray | None:
        """Impulse to apply to ``agent`` at ``t_s`` (orbit actuator), or None."""
        total = None
        for i, fault in self._active(agent, Effect.VELOCITY_IMPULSE, t_s):
            phase = (t_s - fault.start_s) / ORBIT_IMPULSE_PERIOD_S
            if abs(phase - round(phase)) * ORBIT_IMPULSE_PERIOD_S < 0.5 * self.dt_s:
                if fault.mode == "bias":  # a constant thruster bias: one fixed direction
                    dv = fault.magnitude_at(t_s) * self._thrust_dir[i]
                else:
                    dv = self.rngs[i].normal(scale=fault.magnitude_at(t_s), size=3)
                total = dv if total is None else total + dv
        return total

    def pointing_error(self, agent: int, t_s: float, boresight: np.ndarray) -> np.ndarray:
        """The actual boresight: ``boresight`` perturbed by the pointing-actuator fault, if any."""
        out = boresight
        for i, fault in self._active(agent, Effect.POINTING_ERROR, t_s):
            if fault.mode == "stuck":  # frozen at the attitude of the first faulty tick
                out = self._stuck_boresight.setdefault(i, np.array(out, dtype=float))
                continue
            perp = self.rngs[i].normal(scale=fault.magnitude_at(t_s), size=3)
            perp -= np.dot(perp, out) * out
            tilted = out + np.tan(min(float(np.linalg.norm(perp)), 0.49 * math.pi)) * (
                perp / max(np.linalg.norm(perp), 1e-300)
            )
            out = tilted / np.linalg.norm(tilted)
        return out

    def variance_multiplier(self, agent: int, t_s: float) -> float:
        """Camera variance multiplier (inspection-sensor fault), 1 when healthy."""
        mult = 1.0
        for _, fault in self._active(agent, Effect.CAMERA_VARIANCE, t_s):
            mult *= fault.magnitude_at(t_s)
        return mult

    def nav_bias_m(self, agent: int, t_s: float) -> np.ndarray:
        """(3,) navigation position bias (nav-sensor fault), zero when healthy."""
        bias = np.zeros(3)
        for i, fault in self._active(agent, Effect.NAV_BIAS, t_s):
            bias += fault.magnitude_at(t_s) * self._nav_bias_dir[i]
        return bias

    def report_gain(self, agent: int, t_s: float) -> float:
        """Multiplier on the reported ``H_i`` increments (spurious report, mode ``scaled``)."""
        gain = 1.0
        for _, fault in self._active(agent, Effect.REPORT_GAIN, t_s):
            if fault.mode == "scaled":
                gain *= fault.magnitude_at(t_s)
        return gain

    def booked_gain(self, agent: int, t_s: float) -> float:
        """Multiplier on the information the agent books (spurious report, mode ``consistent``)."""
        gain = 1.0
        for _, fault in self._active(agent, Effect.REPORT_GAIN, t_s):
            if fault.mode == "consistent":
                gain *= fault.magnitude_at(t_s)
        return gain

    def count_gain(self, agent: int, t_s: float) -> float:
        """How many times the agent books each image (spurious report, mode ``counts``)."""
        gain = 1.0
        for _, fault in self._active(agent, Effect.REPORT_GAIN, t_s):
            if fault.mode == "counts":
                gain *= fault.magnitude_at(t_s)
        return gain

    def tx_enabled(self, agent: int, t_s: float) -> bool:
        """False while the agent's transmitter is lost."""
        return not any(True for _ in self._active(agent, Effect.TX_OFF, t_s))

    def report_valid(self, agent: int, t_s: float) -> bool:
        """False while the agent's reports carry a non-finite ``H_i`` (invalid messages)."""
        return not any(True for _ in self._active(agent, Effect.CORRUPT_REPORT, t_s))

    def status(self, agent: int, t_s: float) -> str:
        """``faulty`` if any fault of ``agent`` has started by ``t_s`` (truth label), else ``nominal``."""
        return (
            "faulty"
            if any(f.agent == agent and f.start_s <= t_s for f in self.faults)
            else "nominal"
        )


class SensorKnowledge:
    """Healthy sensor imperfections (truth side): attitude knowledge and camera calibration.

    * attitude knowledge: the measured boresight is the true one tilted by a white 2-axis error
      of ``attitude_noise_rad`` 1-sigma per axis (star-tracker class knowledge);
    * camera calibration: the variance the camera reports is the achieved one times
      ``exp(b_i + e_t)``, ``b_i ~ N(0, s^2)`` drawn once per agent (calibration bias) and
      ``e_t ~ N(0, s^2)`` per image, ``s = sigma_calibration_noise``. The information really
      gained (the truth's ``H``) uses the achieved variance; the agent books the reported one.

    Args:
        seed: the sim's knowledge ``SeedSequence`` (one child per agent).
        n_agents: number of agents.
        attitude_noise_rad: 1-sigma per-axis attitude-knowledge error [rad].
        sigma_calibration_noise: 1-sigma log-scale calibration error [-].
    """

    def __init__(
        self,
        seed: np.random.SeedSequence,
        n_agents: int,
        *,
        attitude_noise_rad: float,
        sigma_calibration_noise: float,
    ) -> None:
        self.attitude_noise_rad = attitude_noise_rad
        self.log_sigma = sigma_calibration_noise
        self.rngs = [np.random.default_rng(c) for c in seed.spawn(n_agents)]
        self.bias = np.array([r.normal(scale=sigma_calibration_noise) for r in self.rngs])

    def measured_boresight(self, agent: int, boresight: np.ndarray) -> np.ndarray | Vec:
        """(3,) the measured boresight: ``boresight`` with the knowledge error (unit vector).

        In floats, the operations of the (3,) arrays (``perp -= (perp . b) b``, ``b + perp``,
        divided by its norm: ``inspection.vectors``), so the same bits.
        """
        if self.attitude_noise_rad <= 0.0:
            return boresight
        p = as_vec(self.rngs[agent].normal(scale=self.attitude_noise_rad, size=3))
        b = as_vec(boresight)
        along = dot_blas(p, b)
        out = (
            b[0] + (p[0] - along * b[0]),
            b[1] + (p[1] - along * b[1]),
            b[2] + (p[2] - along * b[2]),
        )
        length = norm(out)  # small-angle tilt, renormalised
        return (out[0] / length, out[1] / length, out[2] / length)

    def sigma_factor(self, agent: int) -> float:
        """Reported / achieved camera variance of this image, ``exp(b_i + e_t)``."""
        if self.log_sigma <= 0.0:
            return 1.0
        return float(np.exp(self.bias[agent] + self.rngs[agent].normal(scale=self.log_sigma)))


class NavMarkov:
    """Time-correlated navigation error (truth side): a first-order Gauss-Markov process per
    agent and axis, on top of the white ``nav_noise_m``.

    ``x_k = a x_{k-1} + sqrt(1 - a^2) sigma w_k``, ``a = exp(-dt / tau)``, ``w_k ~ N(0, 1)``,
    started in its steady state ``x_0 ~ N(0, sigma^2)``: the stationary 1-sigma is ``sigma`` and
    the autocorrelation ``exp(-|t - t'| / tau)`` (a navigation filter's slowly wandering error,
    which white noise alone does not have). Each agent's process advances once per sensor frame.

    Args:
        seed: its own ``SeedSequence`` (one child per agent).
        n_agents: number of agents.
        sigma_m: steady-state 1-sigma per axis [m] (``sensor.nav_gm_sigma_m``).
        tau_s: correlation time [s] (``sensor.nav_gm_tau_s``).
        dt_s: the time between two frames of one agent [s] (the tick).
    """

    def __init__(
        self,
        seed: np.random.SeedSequence,
        n_agents: int,
        *,
        sigma_m: float,
        tau_s: float,
        dt_s: float,
    ) -> None:
        self.sigma_m = sigma_m
        self.a = math.exp(-dt_s / tau_s)
        self.drive_m = sigma_m * math.sqrt(1.0 - self.a * self.a)
        self.rngs = [np.random.default_rng(c) for c in seed.spawn(n_agents)]
        self.state_m = np.array([r.normal(scale=sigma_m, size=3) for r in self.rngs])

    def step(self, agent: int) -> tuple[float, float, float]:
        """The error of ``agent``'s next frame (LVLH, m); the process advances one tick."""
        x = self.a * self.state_m[agent] + self.rngs[agent].normal(scale=self.drive_m, size=3)
        self.state_m[agent] = x
        x0, x1, x2 = x.tolist()
        return (x0, x1, x2)
