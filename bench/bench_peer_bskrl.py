"""Peer comparison: our co-simulation against BSK-RL on the same RSO-inspection work.

What is compared
----------------
Both sides simulate 5 inspectors around a 1 m sphere carrying 100 inspection points, in a
500 km circular orbit at 45 deg inclination, for 2 orbits (11 354 s), and we time them.

* **BSK-RL** (``bsk-rl``, Basilisk's RL environments, one process): a
  ``bsk_rl.ConstellationTasking`` environment built like BSK-RL's "RSO inspection" example
  (``RSOSat`` + inspector satellites, ``scene.SphericalRSO(n_points=100, radius=1.0,
  theta_max=30 deg, range_max=250 m, theta_solar_max=60 deg)``, ``data.RSOInspectionReward``)
  with 5 inspectors instead of 1, the inspectors placed on the same drift-free relative orbits as
  ours (HCW initial states) instead of at random, a fixed epoch, ``sim_rate`` = 1 s and 5 s.
  Fixed policy: every inspector does ``ImpulsiveThrustHill`` with zero delta-v and "inspect the
  RSO" for the drift time; the drift is either the whole run (one ``env.step``: the
  simulator's own speed) or the shortest the action allows (2 sim steps: an RL decision every
  2 s / 10 s). Stepping wall time excludes construction and reset, which are given apart.
* **Ours** (``fdir run``, separate processes over Zenoh: sim, comms proxy, 5 agents, ground):
  a generated scenario with ``target.mesh`` = an icosphere STL (subdivisions 3, radius 1 m),
  ``n_pois = 100``, the same 5 passive relative orbits (ranges 60-134 m), ``dt_s`` = 1 s (and
  5 s), 2 orbits, no fault; once with the Rerun recording on, once with ``--no-viz``, once with
  the 5 agents hosted in one process (``--agents-per-process 5``), and in-process.
  "Total" wall time is the whole ``fdir run`` command, start-up included; "loop" is
  ``wall_loop_s`` from ``summary.json`` (the tick loop only).

Real-time factor (RTF) = simulated seconds / wall seconds.

The peer's environment, reproducibly (one command)
--------------------------------------------------
::

    make bench-peer          # = python bench/bench_peer_bskrl.py --peer-env .peer/bskrl

``--peer-env DIR`` creates (once) a separate venv in ``DIR`` -- never the project's -- with the
pinned ``PEER_PINS`` (``bsk`` 2.12.1, ``bsk-rl`` 1.3.8, from PyPI), then writes Basilisk's
support data into ``DIR/lib/supportData`` with ``bench/peer_support_data.py`` run by the
peer's interpreter: offline stand-ins (gravity field, SPICE kernels) whose differences from the
real files, and why they do not change the timing, that module's docstring gives. Basilisk
looks for ``supportData/`` up to six levels above ``Basilisk/utilities/supportDataTools/`` and
otherwise downloads from GitHub and NAIF, which this machine cannot reach. Then both sides run
in the same invocation, one after the other, and the table ends with their ratios.
``--bsk-python PY`` uses an existing interpreter instead (its support data as it finds them).
The peer runs in a subprocess, so the project's venv never needs ``bsk``; if the interpreter
lacks ``bsk_rl`` the peer part is skipped with a message.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import subprocess
import sys
import tempfile
import time
from importlib import metadata
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PEER_PINS = ("bsk==2.12.1", "bsk-rl==1.3.8")
"""The peer's versions (``--peer-env``): those of the figures in ``docs/performance.md``."""

ALTITUDE_KM = 500.0
INCLINATION_DEG = 45.0
R_EARTH_KM = 6378.137  # the project's value (docs/scenario.md)
MU_EARTH_M3_S2 = 3.986004415e14
N_POIS = 100
SPHERE_RADIUS_M = 1.0
ORBITS = 2.0
EPOCH_UTC = "2021 JUN 15 00:00:00.000 (UTC)"
# Passive relative orbits (rho_x, rho_y, rho_z [m], alpha, beta [deg]); ranges 60-134 m.
PROS = (
    (60.0, 0.0, 59.0, 0.0, 90.0),
    (40.0, 0.0, 80.0, 72.0, 72.0),
    (35.0, 0.0, 110.0, 144.0, 144.0),
    (55.0, 0.0, 60.0, 216.0, 216.0),
    (65.0, 0.0, 30.0, 288.0, 288.0),
)


def mean_motion() -> float:
    """Mean motion of the chief's circular orbit [rad/s]."""
    a = (R_EARTH_KM + ALTITUDE_KM) * 1e3
    return math.sqrt(MU_EARTH_M3_S2 / a**3)


def pro_state(pro: tuple[float, ...], n: float, t: float = 0.0) -> list[float]:
    """Hill-frame state (x radial, y along-track, z cross-track) of a PRO at time t."""
    rx, ry, rz, al, be = pro
    th, tb = n * t + math.radians(al), n * t + math.radians(be)
    return [
        rx * math.sin(th),
        ry + 2 * rx * math.cos(th),
        rz * math.sin(tb),
        rx * n * math.cos(th),
        -2 * rx * n * math.sin(th),
        rz * n * math.cos(tb),
    ]


def pro_ranges() -> list[tuple[float, float]]:
    """Min/max range to the target of each PRO over one orbit (sampled every 1/3600)."""
    n = mean_motion()
    out = []
    for pro in PROS:
        r = [
            math.dist((0, 0, 0), pro_state(pro, n, k / 3600 * 2 * math.pi / n)[:3])
            for k in range(3600)
        ]
        out.append((min(r), max(r)))
    return out


# --------------------------------------------------------------------------------------------
# Peer side: runs inside the BSK interpreter (``--peer-worker``); imports bsk_rl only there.
# --------------------------------------------------------------------------------------------


def peer_worker(step_s: float, decision_s: float | None) -> dict:
    """Build the BSK-RL RSO-inspection env, step it for 2 orbits, return the timings."""
    t_import = time.perf_counter()
    from functools import partial
    from typing import ClassVar

    import numpy as np
    from Basilisk.architecture import bskLogging
    from Basilisk.utilities.orbitalMotion import ClassicElements, elem2rv
    from Basilisk.utilities.RigidBodyKinematics import C2MRP
    from bsk_rl import ConstellationTasking, act, data, obs, sats, scene
    from bsk_rl.obs.relative_observations import rso_imaged_regions
    from bsk_rl.sim import dyn, fsw
    from bsk_rl.utils.orbital import fibonacci_sphere, relative_to_chief

    bskLogging.setDefaultLogLevel(bskLogging.BSK_WARNING)
    import_s = time.perf_counter() - t_import

    def sun_hat_chief(self, other):
        spice = self.simulator.world.gravFactory.spiceObject
        r_sn = np.array(
            spice.planetStateOutMsgs[self.simulator.world.sun_index].read().PositionVector
        )
        r_sb = r_sn - self.dynamics.r_BN_N
        return other.dynamics.HN @ (r_sb / np.linalg.norm(r_sb))

    class RSOSat(sats.Satellite):
        observation_spec: ClassVar[list] = [obs.SatProperties(dict(prop="one", fn=lambda _: 1.0))]
        action_spec: ClassVar[list] = [act.NadirPoint(duration=1e9)]
        dyn_type = (dyn.ConjunctionDynModel, dyn.RSODynModel)
        fsw_type = fsw.FSWModel

    class InspectorSat(sats.Satellite):
        observation_spec: ClassVar[list] = [
            obs.SatProperties(
                dict(prop="dv_available", norm=10),
                dict(prop="inclination", norm=np.pi),
                dict(prop="eccentricity", norm=0.1),
                dict(prop="semi_major_axis", norm=7000),
                dict(prop="ascending_node", norm=2 * np.pi),
                dict(prop="argument_of_periapsis", norm=2 * np.pi),
                dict(prop="true_anomaly", norm=2 * np.pi),
                dict(prop="beta_angle", norm=np.pi),
            ),
            obs.ResourceRewardWeight(),
            obs.RelativeProperties(
                dict(prop="r_DC_Hc", norm=500),
                dict(prop="v_DC_Hc", norm=5),
                dict(
                    prop="rso_imaged_regions",
                    fn=partial(
                        rso_imaged_regions, region_centers=fibonacci_sphere(15), frame="chief_hill"
                    ),
                ),
                dict(prop="sun_hat_Hc", fn=sun_hat_chief),
                chief_name="RSO",
            ),
            obs.Eclipse(),  # norm=None (newer example) fails in bsk-rl 1.3.8
            obs.Time(),
        ]
        action_spec: ClassVar[list] = [
            act.ImpulsiveThrustHill(
                chief_name="RSO",
                max_dv=1.0,
                max_drift_duration=5700.0 * 2,
                fsw_action="action_inspect_rso",
            )
        ]
        dyn_type = (dyn.MaxRangeDynModel, dyn.ConjunctionDynModel, dyn.RSOInspectorDynModel)
        fsw_type = (
            fsw.SteeringFSWModel,
            fsw.MagicOrbitalManeuverFSWModel,
            fsw.RSOInspectorFSWModel,
        )

    inspector_args = dict(
        imageAttErrorRequirement=1.0,
        imageRateErrorRequirement=None,
        instrumentBaudRate=1,
        dataStorageCapacity=1e6,
        batteryStorageCapacity=1e9,
        storedCharge_Init=1e9,
        conjunction_radius=2.0,
        dv_available_init=10.0,
        max_range_radius=1000,
        chief_name="RSO",
        u_max=1.0,
    )
    a_m = (R_EARTH_KM + ALTITUDE_KM) * 1e3
    n = mean_motion()
    duration = ORBITS * 2 * math.pi / n
    oe = ClassicElements()
    oe.a, oe.e, oe.i, oe.Omega, oe.omega, oe.f = a_m, 0.0, math.radians(INCLINATION_DEG), 0, 0, 0
    names = [f"Inspector{i}" for i in range(len(PROS))]

    def sat_args(satellites):
        args = relative_to_chief(
            "RSO", oe, {nm: np.array(pro_state(p, n)) for nm, p in zip(names, PROS, strict=True)}
        )(satellites)
        rso = next(s for s in satellites if s.name == "RSO")
        r_n, v_n = elem2rv(rso.sat_args_generator["mu"], args[rso]["oe"])
        x = r_n / np.linalg.norm(r_n)
        z = np.cross(r_n, v_n)
        z /= np.linalg.norm(z)
        hn = np.array([x, np.cross(z, x), z])
        args[rso]["sigma_init"] = C2MRP(hn)  # nadir pointing, rotating with the orbit
        args[rso]["omega_init"] = hn @ (z * n)
        return args

    t0 = time.perf_counter()
    env = ConstellationTasking(
        satellites=[RSOSat("RSO", sat_args=dict(conjunction_radius=2.0))]
        + [InspectorSat(nm, sat_args=inspector_args, obs_type=dict) for nm in names],
        sat_arg_randomizer=sat_args,
        world_args=dict(utc_init=EPOCH_UTC),
        scenario=scene.SphericalRSO(
            n_points=N_POIS,
            radius=SPHERE_RADIUS_M,
            theta_max=np.radians(30),
            range_max=250,
            theta_solar_max=np.radians(60),
        ),
        rewarder=(
            data.RSOInspectionReward(completion_bonus=1.0, completion_threshold=0.90),
            data.ResourceReward(
                resource_fn=lambda sat: (
                    sat.fsw.dv_available
                    if isinstance(sat.fsw, fsw.MagicOrbitalManeuverFSWModel)
                    else 0.0
                ),
                reward_weight=0.25,
            ),
        ),
        time_limit=duration,
        sim_rate=step_s,
        log_level="WARNING",
    )
    t1 = time.perf_counter()
    env.reset(seed=0)
    t2 = time.perf_counter()
    drift = duration + 2 * step_s if decision_s is None else decision_s
    action = {"RSO": 0, **{nm: np.array([0.0, 0.0, 0.0, drift]) for nm in names}}
    steps = 0
    while env.agents:
        _, _, term, trunc, _ = env.step(action)
        steps += 1
        if all(term.values()) or all(trunc.values()):
            break
    t3 = time.perf_counter()
    sim = env.unwrapped.simulator
    sats_ = {s.name: s for s in env.unwrapped.satellites}
    r_rso = np.array(sats_["RSO"].dynamics.r_BN_N)
    final_ranges = [
        float(np.linalg.norm(np.array(sats_[nm].dynamics.r_BN_N) - r_rso)) for nm in names
    ]
    inspection = env.unwrapped.rewarder.rewarders[0].data
    from Basilisk.utilities.supportDataTools import dataFetcher

    return {
        "sim_s": float(sim.sim_time),
        "import_s": import_s,
        "construct_s": t1 - t0,
        "reset_s": t2 - t1,
        "step_wall_s": t3 - t2,
        "env_steps": steps,
        "points_inspected": int(inspection.num_points_inspected),
        "points_illuminated": int(inspection.num_points_illuminated),
        "inspectors_alive": int(sum(bool(sats_[nm].is_alive()) for nm in names)),
        "final_ranges_m": [round(r, 1) for r in final_ranges],
        "support_data": str(dataFetcher.LOCAL_SUPPORT or dataFetcher.POOCH.abspath),
    }


PEER_PROBE = """
import json, platform, sys
from importlib import metadata
import bsk_rl  # noqa: F401
print(json.dumps({"python": platform.python_version(),
                  "packages": {p: metadata.version(p) for p in ("bsk", "bsk-rl", "gymnasium", "numpy")}}))
"""


def peer_probe(python: str) -> tuple[dict | None, str]:
    """Versions in the peer interpreter, or None and the reason it cannot run BSK-RL."""
    try:
        proc = subprocess.run(
            [python, "-c", PEER_PROBE], capture_output=True, text=True, timeout=300, check=False
        )
    except OSError as exc:
        return None, f"cannot start {python}: {exc}"
    if proc.returncode != 0:
        last = (proc.stderr.strip().splitlines() or ["?"])[-1]
        return None, f"{python} cannot import bsk_rl ({last}); peer part skipped"
    return json.loads(proc.stdout.strip().splitlines()[-1]), ""


def ensure_peer_env(folder: Path) -> str:
    """Create the peer's venv in ``folder`` (once) with ``PEER_PINS`` and its support data.

    Returns the venv's interpreter. Idempotent: an existing venv with the pinned versions is
    reused; the support data are rewritten every time (a few kB, deterministic).
    """
    folder = folder.resolve()
    python = folder / "bin" / "python"
    stamp = folder / ".pins"
    if not python.exists() or not stamp.exists() or stamp.read_text() != "\n".join(PEER_PINS):
        print(f"peer env: creating {folder} with {', '.join(PEER_PINS)} ...", flush=True)
        subprocess.run([sys.executable, "-m", "venv", str(folder)], check=True)
        subprocess.run(
            [str(python), "-m", "pip", "install", "--quiet", "--upgrade", "pip"], check=True
        )
        subprocess.run([str(python), "-m", "pip", "install", "--quiet", *PEER_PINS], check=True)
        stamp.write_text("\n".join(PEER_PINS))
    support = folder / "lib" / "supportData"
    subprocess.run(
        [str(python), str(Path(__file__).with_name("peer_support_data.py")), str(support)],
        check=True,
        stdout=subprocess.DEVNULL,
    )
    print(f"peer env: {python} (support data stand-ins in {support})", flush=True)
    return str(python)


def run_peer(python: str, step_s: float, decision_s: float | None) -> dict:
    """Run one peer measurement in a subprocess with the BSK interpreter."""
    cmd = [python, str(Path(__file__).resolve()), "--peer-worker", "--step", str(step_s)]
    if decision_s is not None:
        cmd += ["--decision", str(decision_s)]
    load0 = os.getloadavg()[0]
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=3600, check=False)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise RuntimeError(proc.stderr.strip()[-3000:])
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    out.update(process_wall_s=wall, load1_before=load0, load1_after=os.getloadavg()[0])
    return out


# --------------------------------------------------------------------------------------------
# Our side.
# --------------------------------------------------------------------------------------------


def scenario_toml(dt_s: float) -> str:
    """The scenario: the peer's work in our terms (the mesh file is sphere.stl beside it)."""
    pros = "".join(
        f"\n[[agents.pro]]\nrho_x_m = {p[0]}\nrho_y_m = {p[1]}\nrho_z_m = {p[2]}\n"
        f"alpha_deg = {p[3]}\nbeta_deg = {p[4]}\n"
        for p in PROS
    )
    return f"""# 5 agents on drift-free PROs 60-134 m out, 100 POIs on a 1 m icosphere, 2 orbits, no fault.
name = "peer-bskrl-dt{dt_s:g}"
seed = 7

[orbit]
altitude_km = {ALTITUDE_KM}
inclination_deg = {INCLINATION_DEG}
dynamics = "j2"

[target]
mesh = "sphere.stl"
n_pois = {N_POIS}

[sensor]
fov_half_angle_deg = 10.0
max_range_m = 250.0
max_incidence_deg = 30.0        # BSK-RL example: theta_max = 30 deg from the point normal
variance_coeff = 1.0e-4

[time]
dt_s = {dt_s}
duration_orbits = {ORBITS}

[comms]
radius_m = 150.0

[fdir]
report_interval_s = 60.0
consensus_interval_s = 300.0

[agents]
count = {len(PROS)}
{pros}"""


def write_scenario(folder: Path, dt_s: float) -> Path:
    """Write sphere.stl and the scenario TOML into folder; return the TOML path."""
    import trimesh

    mesh = folder / "sphere.stl"
    if not mesh.exists():
        trimesh.creation.icosphere(subdivisions=3, radius=SPHERE_RADIUS_M).export(mesh)
    path = folder / f"peer_bskrl_dt{dt_s:g}.toml"
    path.write_text(scenario_toml(dt_s))
    return path


def fdir_cmd() -> list[str]:
    """The fdir CLI next to this interpreter, else the module."""
    exe = Path(sys.executable).parent / "fdir"
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "swarm_fdir"]


def run_ours(
    scenario: Path, out: Path, viz: bool, in_process: bool = False, agents_per_process: int = 1
) -> dict:
    """Run ``fdir run`` (separate processes, or ``--in-process``; ``agents_per_process`` agents
    hosted by each agent process) and return its summary plus the outer wall time. In-process
    there is no separate tick loop: its wall is the run's."""
    cmd = [*fdir_cmd(), "run", str(scenario), "--out", str(out), "--quiet"]
    if not viz:
        cmd.append("--no-viz")
    if in_process:
        cmd.append("--in-process")
    if agents_per_process != 1:
        cmd += ["--agents-per-process", str(agents_per_process)]
    load0 = os.getloadavg()[0]
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=3600, check=False)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise RuntimeError(proc.stderr.strip()[-3000:])
    summary = json.loads((out / "summary.json").read_text())
    return {
        "sim_s": summary["sim_time_s"],
        "ticks": summary["ticks"],
        "command_wall_s": wall,
        "wall_time_s": summary["wall_time_s"],
        "wall_loop_s": summary["wall_loop_s"] or summary["wall_time_s"],
        "complete": summary["complete"],
        "H_final": summary["global"]["H_final"],
        "alarms": sum(len(a.get("alarms", [])) for a in summary.get("agents", [])),
        "process_cpu_s": summary.get("wall_process_cpu_s", {}),
        "load1_before": load0,
        "load1_after": os.getloadavg()[0],
    }


# --------------------------------------------------------------------------------------------


def version(pkg: str) -> str:
    """Installed version of pkg in this interpreter, or '-'."""
    try:
        return metadata.version(pkg)
    except metadata.PackageNotFoundError:
        return "-"


def machine(peer: dict | None) -> dict:
    """Machine and software description."""
    try:
        uptime = subprocess.run(
            ["uptime"], capture_output=True, text=True, check=False
        ).stdout.strip()
    except OSError:
        uptime = ""
    return {
        "platform": platform.platform(),
        "machine": platform.machine(),
        "processor": platform.processor(),
        "cpu_count": os.cpu_count(),
        "uptime_at_start": uptime,
        "python_ours": platform.python_version(),
        "packages_ours": {
            p: version(p) for p in ("swarm-fdir", "numpy", "trimesh", "eclipse-zenoh", "rerun-sdk")
        },
        "python_peer": peer["python"] if peer else None,
        "packages_peer": peer["packages"] if peer else None,
    }


def main() -> None:
    """Run both sides and print the table."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--bsk-python", default=None, help="interpreter of a venv with bsk + bsk-rl")
    ap.add_argument(
        "--peer-env",
        type=Path,
        default=None,
        help="create (once) the peer's pinned venv and support data in this folder and use it",
    )
    ap.add_argument("--json", type=Path, default=None, help="write the figures to this file")
    ap.add_argument("--skip-ours", action="store_true", help="peer only")
    ap.add_argument(
        "--no-fine-decisions", action="store_true", help="skip the 2-step-decision peer runs"
    )
    ap.add_argument("--peer-worker", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--step", type=float, default=1.0, help=argparse.SUPPRESS)
    ap.add_argument("--decision", type=float, default=None, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.peer_worker:
        print(json.dumps(peer_worker(args.step, args.decision)))
        return

    peer, why = (None, "no --bsk-python or --peer-env given")
    if args.peer_env is not None:
        args.bsk_python = ensure_peer_env(args.peer_env)
    if args.bsk_python:
        peer, why = peer_probe(args.bsk_python)
    info = machine(peer)
    print(f"machine: {info['platform']}, {info['cpu_count']} CPUs; {info['uptime_at_start']}")
    print(f"ours: python {info['python_ours']}, {info['packages_ours']}")
    print(
        f"peer: python {info['python_peer']}, {info['packages_peer']}"
        if peer
        else f"peer: skipped: {why}"
    )
    ranges = pro_ranges()
    print(
        "PRO ranges to the target [m]: "
        + ", ".join(f"{lo:.0f}-{hi:.0f}" for lo, hi in ranges)
        + f" (all {min(r[0] for r in ranges):.1f}-{max(r[1] for r in ranges):.1f})"
    )

    rows: list[dict] = []
    if peer:
        runs = [(1.0, None), (5.0, None)]
        if not args.no_fine_decisions:
            runs += [(1.0, 2.0), (5.0, 10.0)]
        for step, decision in runs:
            conf = "1 action / run" if decision is None else f"decision every {decision:g} s"
            print(f"BSK-RL, sim_rate {step:g} s, {conf} ...", flush=True)
            try:
                r = run_peer(args.bsk_python, step, decision)
            except RuntimeError as exc:
                print(f"peer run failed:\n{exc}")
                break
            rows.append(
                dict(
                    tool="BSK-RL",
                    config=f"1 process, {conf}",
                    step_s=step,
                    sim_s=r["sim_s"],
                    wall_s=r["step_wall_s"],
                    rtf=r["sim_s"] / r["step_wall_s"],
                    total_wall_s=r["process_wall_s"],
                    rtf_total=r["sim_s"] / r["process_wall_s"],
                    detail=r,
                )
            )
    if not args.skip_ours:
        with tempfile.TemporaryDirectory(prefix="bench_peer_") as tmp:
            # (dt, recording, in-process, agents per process)
            cases = ((1.0, True, False, 1), (1.0, False, False, 1), (5.0, False, False, 1))
            cases += ((1.0, False, False, 5), (5.0, False, False, 5))
            cases += ((1.0, False, True, 1), (5.0, False, True, 1))
            for dt, viz, inproc, hosted in cases:
                scen = write_scenario(Path(tmp), dt)
                mode = (
                    "1 process (--in-process)"
                    if inproc
                    else ("8 processes" if hosted == 1 else "4 processes (5 agents in 1)")
                )
                conf = f"{mode}, {'recording' if viz else '--no-viz'}"
                print(f"ours, dt {dt:g} s, {conf} ...", flush=True)
                name = f"out_dt{dt:g}_{'viz' if viz else 'noviz'}_{'ip' if inproc else 'procs'}"
                r = run_ours(
                    scen, Path(tmp) / f"{name}_k{hosted}", viz, inproc, agents_per_process=hosted
                )
                rows.append(
                    dict(
                        tool="ours",
                        config=conf,
                        step_s=dt,
                        sim_s=r["sim_s"],
                        wall_s=r["wall_loop_s"],
                        rtf=r["sim_s"] / r["wall_loop_s"],
                        total_wall_s=r["command_wall_s"],
                        rtf_total=r["sim_s"] / r["command_wall_s"],
                        detail=r,
                    )
                )
            info["scenario_toml_dt1"] = scenario_toml(1.0)

    print()
    print("wall = stepping only (BSK-RL: env.step loop; ours: tick loop, summary wall_loop_s);")
    print("total = the whole process/command incl. imports, construction, start-up.")
    hdr = f"{'tool':7s} {'configuration':40s} {'step':>5s} {'sim s':>7s} {'wall s':>7s} {'RTF':>6s} {'total s':>8s} {'RTF tot':>7s}"
    print(hdr)
    print("-" * len(hdr))
    for r in rows:
        print(
            f"{r['tool']:7s} {r['config']:40s} {r['step_s']:4g}s {r['sim_s']:7.0f} {r['wall_s']:7.1f} "
            f"{r['rtf']:6.0f} {r['total_wall_s']:8.1f} {r['rtf_total']:7.0f}"
        )
    for r in rows:
        d = r["detail"]
        if r["tool"] == "BSK-RL":
            print(
                f"BSK-RL {r['step_s']:g}s {r['config']}: construct {d['construct_s']:.2f} s, reset "
                f"{d['reset_s']:.2f} s, {d['env_steps']} env steps, {d['points_inspected']}/{N_POIS} "
                f"points inspected ({d['points_illuminated']} illuminated), final ranges "
                f"{d['final_ranges_m']} m, load {d['load1_before']:.1f}->{d['load1_after']:.1f}"
            )
        else:
            print(
                f"ours {r['step_s']:g}s {r['config']}: summary wall_time_s {d['wall_time_s']:.1f} s, "
                f"H_final {d['H_final']:.2f}, {d['alarms']} alarms, load "
                f"{d['load1_before']:.1f}->{d['load1_after']:.1f}"
            )
    peer_rtf = {
        r["step_s"]: r["rtf"] for r in rows if r["tool"] == "BSK-RL" and "1 action" in r["config"]
    }
    for r in rows:
        if r["tool"] == "ours" and r["step_s"] in peer_rtf:
            print(
                f"ratio ours/BSK-RL at {r['step_s']:g} s steps, {r['config']}: "
                f"{r['rtf'] / peer_rtf[r['step_s']]:.2f}x the peer's real-time factor"
            )
    if args.json:
        args.json.write_text(json.dumps({"machine": info, "rows": rows}, indent=2))
        print(f"figures written to {args.json}")


if __name__ == "__main__":
    main()
