"""What the shadow's aim band and switch band cost per tick (issue 36).

The ground's shadow swarm (``ground.shadow.ShadowSwarm.step``) on ``scenarios/short.toml`` with
the 0.5 m Gauss-Markov navigation error, in three forms:

* **plain**: no estimate, no fan -- the shadow of every run without the Gauss-Markov error;
* **estimate** (``"full"`` evidence): every agent aimed from an estimate (``aim_from``), so each
  tick forms the aim fan (9 boresights per agent holding a target) and the switch band;
* **prior** (``"task"`` evidence): the fan from the prior (``spread_aim_from_prior`` at the
  Rayleigh quantile of the default per-test false-alarm probability), no switch band.

Printed per form and POI count: CPU microseconds per tick (thread CPU time, the minimum over
``--repeat`` runs of ``--ticks`` ticks after a warm-up of 10), and the ratio to plain. The
shadows are stepped alone (no detector, no reports), so the figure is the model's own cost.

Usage: ``python bench/bench_shadow_bands.py [--pois 300 3000] [--ticks 200] [--repeat 3]``.
"""

from __future__ import annotations

import argparse
import platform
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from swarm_fdir.ground.shadow import ShadowSwarm  # noqa: E402
from swarm_fdir.ground.thresholds import per_test_probability, rayleigh_quantile  # noqa: E402
from swarm_fdir.scenario import load_scenario  # noqa: E402
from swarm_fdir.wire.worldcache import world_for  # noqa: E402

FORMS = ("plain", "estimate", "prior")


def shadow(form: str, n_pois: int) -> ShadowSwarm:
    """A shadow of ``short.toml`` with ``n_pois`` POIs in ``form`` (module doc), warmed up."""
    s = load_scenario(
        ROOT / "scenarios" / "short.toml",
        overrides={"target.n_pois": n_pois, "sensor.nav_gm_sigma_m": 0.5},
    )
    sh = ShadowSwarm(world_for(s), s, np.random.default_rng(0), samples=0)
    if form == "estimate":
        for i in range(s.agents.count):
            sh.aim_from(i, np.array([0.3, -0.2, 0.1]), 0.05)
    elif form == "prior":
        sh.spread_aim_from_prior(
            rayleigh_quantile(per_test_probability(s.fdir.false_alarm_probability))
        )
    for _ in range(10):
        sh.step()
    return sh


def us_per_tick(form: str, n_pois: int, ticks: int, repeat: int) -> float:
    """Minimum over ``repeat`` fresh shadows of the thread CPU time per tick [us]."""
    best = float("inf")
    for _ in range(repeat):
        sh = shadow(form, n_pois)
        t0 = time.thread_time()
        for _ in range(ticks):
            sh.step()
        best = min(best, (time.thread_time() - t0) / ticks * 1e6)
    return best


def main() -> int:
    """Print the table (module doc)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pois", type=int, nargs="+", default=[300, 3000])
    ap.add_argument("--ticks", type=int, default=200)
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args()
    print(f"# {platform.processor() or platform.machine()}, python {platform.python_version()}")
    print("| POIs | form | us per tick | vs plain |")
    print("|---|---|---|---|")
    for m in a.pois:
        plain = None
        for form in FORMS:
            us = us_per_tick(form, m, a.ticks, a.repeat)
            plain = plain or us
            print(f"| {m} | {form} | {us:.0f} | {us / plain:.2f}x |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
