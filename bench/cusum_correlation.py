"""False-alarm rate of the task-aware CUSUM (``ground.sequential.Cusum``) under correlated windows.

The CUSUM's limit was argued for independent windows (average run length above 3e5 windows);
healthy windows are correlated (the shadow's error persists over a few windows). This measures
the rate directly: per simulated agent-orbit of ``--windows`` report windows, the healthy
window residual is a stationary AR(1) series ``z_k = rho z_(k-1) + sqrt(1 - rho^2) e_k``
(``N(0, 1)`` marginals: each window's p-value is exactly uniform, the worst case the ensemble's
dead zone only improves), its p-value ``2 Phi(-|z|)`` and its direction ``sign(z)`` go into the
two one-sided CUSUMs, and an agent-orbit counts a false alarm when a side crosses the limit.
Beside it, the single-window test of the ensemble (``p < p_test``) with the alarm machine's
``persistence`` (consecutive exceedances). Optionally (``--measure-short SEEDS``) the lag-1
autocorrelation of the healthy ensemble residuals ``ens_r`` of ``scenarios/short.toml`` runs in
task evidence, to say which ``rho`` applies.

Usage: ``python bench/cusum_correlation.py [--orbits 20000] [--windows 95]
[--rho 0,0.3,0.5,0.7,0.9] [--measure-short 7,11,12 --duration-s 900]``.
"""

from __future__ import annotations

import argparse
import math
import sys

import numpy as np
from scipy.special import ndtr

from swarm_fdir.ground.sequential import DRIFT, LIMIT


def false_alarm_rates(
    rho: float,
    orbits: int,
    windows: int,
    p_test: float,
    persistence: int,
    seed: int,
    ensemble: tuple[float, float, float, float] | None = None,
) -> tuple[float, float]:
    """(CUSUM, single-window with persistence) false alarms per agent-orbit.

    ``ensemble = (s, c, sigma_u, scale)``: instead of uniform p-values, the ensemble's
    (``ground.ensemble.window_p_value``, normal predictive): ``r = b + sigma_u z_k`` with a
    per-orbit calibration bias ``b ~ N(0, s^2)``, ``p = 2 Phi(-max(0, |r| - c) / scale)``.
    """
    rng = np.random.default_rng(seed)
    z = rng.normal(size=orbits)
    bias = rng.normal(size=orbits) * (ensemble[0] if ensemble else 0.0)
    s_up, s_down = np.zeros(orbits), np.zeros(orbits)
    cusum_fired = np.zeros(orbits, dtype=bool)
    run = np.zeros(orbits, dtype=int)
    single_fired = np.zeros(orbits, dtype=bool)
    drive = math.sqrt(1.0 - rho * rho)
    for _ in range(windows):
        z = rho * z + drive * rng.normal(size=orbits)
        if ensemble is None:
            p = 2.0 * ndtr(-np.abs(z))
        else:
            _, c, sigma_u, scale = ensemble
            r = bias + sigma_u * z
            p = 2.0 * ndtr(-np.maximum(0.0, np.abs(r) - c) / scale)
        surprise = -np.log(np.maximum(p, 1e-300))
        up = z > 0 if ensemble is None else bias + ensemble[2] * z > 0
        s_up = np.maximum(0.0, s_up + np.where(up, surprise, 0.0) - DRIFT)
        s_down = np.maximum(0.0, s_down + np.where(up, 0.0, surprise) - DRIFT)
        cusum_fired |= (s_up > LIMIT) | (s_down > LIMIT)
        run = np.where(p < p_test, run + 1, 0)
        single_fired |= run >= persistence
    return float(cusum_fired.mean()), float(single_fired.mean())


def measure_short(seeds: list[int], duration_s: float) -> None:
    """Lag-1 autocorrelation of the healthy anchored windows' ``ens_r`` on short.toml."""
    import dataclasses
    import tempfile
    from pathlib import Path

    from swarm_fdir.app.harness import run_in_process
    from swarm_fdir.scenario import load_scenario

    short = Path(__file__).resolve().parent.parent / "scenarios" / "short.toml"
    pairs: list[tuple[float, float]] = []
    values: list[float] = []
    for seed in seeds:
        s = load_scenario(short, overrides={"fdir.evidence": "task", "time.duration_s": duration_s})
        s = dataclasses.replace(s, seed=seed, faults=())
        with tempfile.TemporaryDirectory() as tmp:
            det = run_in_process(s, Path(tmp)).cores["ground"].detector  # type: ignore[attr-defined]
        for st in det.state:
            r = [
                w.features["ens_r"]
                for w in st.windows
                if w.features.get("anchored") and "ens_r" in w.features
            ]
            values += r
            pairs += list(zip(r[:-1], r[1:], strict=True))
        alarms = sum(len(st.alarms) for st in det.state)
        print(f"short seed {seed}: {alarms} alarms", flush=True)
    a = np.array(pairs)
    rho = float(np.corrcoef(a[:, 0], a[:, 1])[0, 1]) if len(a) > 2 else float("nan")
    v = np.abs(np.array(values))
    print(
        f"healthy anchored windows: {len(values)}, |ens_r| median {np.median(v):.3f}, "
        f"max {v.max():.3f}; lag-1 autocorrelation of ens_r between consecutive anchored "
        f"windows: {rho:.2f} ({len(a)} pairs)"
    )


def main() -> int:
    """Print the false-alarm rates per agent-orbit for each correlation."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--orbits", type=int, default=20000)
    ap.add_argument("--windows", type=int, default=95)
    ap.add_argument("--rho", default="0,0.3,0.5,0.7,0.9")
    ap.add_argument("--p-test", type=float, default=1e-3 / 6)
    ap.add_argument("--persistence", type=int, default=2)
    ap.add_argument("--seed", type=int, default=36)
    ap.add_argument(
        "--ensemble",
        default="",
        help="s,c,sigma_u,scale: the ensemble's p-values with a calibration bias and dead zone",
    )
    ap.add_argument("--measure-short", default="", help="comma-separated seeds of short.toml")
    ap.add_argument("--duration-s", type=float, default=900.0)
    args = ap.parse_args()
    print(
        f"{args.orbits} agent-orbits of {args.windows} windows; CUSUM drift {DRIFT}, limit {LIMIT}"
    )
    print("rho   CUSUM FA/agent-orbit   single-window x persistence FA/agent-orbit")
    for i, rho in enumerate(float(x) for x in args.rho.split(",")):
        ens = tuple(float(x) for x in args.ensemble.split(",")) if args.ensemble else None
        c, s = false_alarm_rates(
            rho,
            args.orbits,
            args.windows,
            args.p_test,
            args.persistence,
            args.seed + i,
            ens,  # type: ignore[arg-type]
        )
        print(f"{rho:4.2f}  {c:.2e}                {s:.2e}", flush=True)
    if args.measure_short:
        measure_short([int(x) for x in args.measure_short.split(",")], args.duration_s)
    return 0


if __name__ == "__main__":
    sys.exit(main())
