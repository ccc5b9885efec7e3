"""Benchmark of the truth propagators: 2 orbits, chief + 5 deputies, 1 s ``advance_to`` calls.

Prints the wall time for each model with and without a relative-state read per tick, and the J2
departure from HCW after 2 and 10 orbits (the reference figures of docs/design.md#dynamics).
"""

from __future__ import annotations

import math
import time

import numpy as np

from swarm_fdir.inspection.orbits import (
    Pro,
    circular_chief_state_eci,
    mean_motion_rad_s,
    orbital_period_s,
    pro_state_lvlh,
)
from swarm_fdir.sim.dynamics import TruthPropagator


def main() -> None:
    """Run and print."""
    n = mean_motion_rad_s(500e3)
    period = orbital_period_s(n)
    chief = circular_chief_state_eci(500e3, math.radians(45))
    pros = [
        Pro(rho_x_m=50, rho_y_m=0, rho_z_m=50, alpha_rad=a, beta_rad=a + math.pi / 2)
        for a in np.arange(5) * 2 * math.pi / 5
    ]
    rel0 = np.array([pro_state_lvlh(p, n, 0.0) for p in pros])
    ticks = int(2 * period)
    for model in ("hcw", "two_body", "j2"):
        tp = TruthPropagator(model, chief, rel0)
        t0 = time.perf_counter()
        for k in range(1, ticks + 1):
            tp.advance_to(float(k))
        adv = time.perf_counter() - t0
        tp = TruthPropagator(model, chief, rel0)
        t0 = time.perf_counter()
        for k in range(1, ticks + 1):
            tp.advance_to(float(k))
            rel = tp.rel_states_lvlh()
        read = time.perf_counter() - t0
        hcw = np.array([pro_state_lvlh(p, n, float(ticks)) for p in pros])
        dep = np.linalg.norm(rel[:, :3] - hcw[:, :3], axis=1)
        print(
            f"{model:8s}: {ticks} ticks advance_to {adv:.3f} s, with reads {read:.3f} s; "
            f"departure from HCW after 2 orbits mean {dep.mean():.3f} m max {dep.max():.3f} m"
        )


if __name__ == "__main__":
    main()
