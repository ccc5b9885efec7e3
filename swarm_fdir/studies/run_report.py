"""``fdir report DIR``: the paper's figure types as PNGs, and an ``index.html`` with the summary.

Inputs are the run's outputs only: ``summary.json`` (resolved scenario, agents, alarms, faults
injected) and ``recording.rrd`` (the time series and truth poses, read with ``sim.viz``). Figures
(matplotlib, Agg backend), one per paper figure type:

* ``cost.png``: real-time cost ``H`` (truth, and as fused on the ground) against the expected
  (nominal) cost ``H_nom`` (paper Fig. 4);
* ``fault_signal.png``: the fault metric ``H_m`` per spacecraft (paper Fig. 5-6), with the truth
  fault start and the alarms;
* ``threshold.png``: the adaptive threshold ``tau_i`` against ``H_m`` for the faulty (or chosen)
  spacecraft (paper Fig. 7);
* ``visible_set.png``: the visible set of POIs for one agent at one time and the
  ``epsilon``-neighbourhood around its target POI (paper Fig. 3).

Decision (the paper builds the neighbourhood around the POI of maximum variance, which the
recording does not hold per POI): the target POI is the visible POI closest to the *actual*
boresight — the pointing policy aims the boresight at the maximum-variance POI, so that is the
POI it tracks. ``fdir.threshold_samples`` directions are sampled uniformly in the cone of
half-angle ``fdir.epsilon_deg`` around the direction to it (seeded by the scenario seed), and the
union of POIs visible under those pointings is the sampled set ``S'_i``.
"""

from __future__ import annotations

import html
import json
import math
from pathlib import Path

import numpy as np

FIGURES = ("cost.png", "fault_signal.png", "threshold.png", "visible_set.png")


class ReportError(ValueError):
    """The directory is not a finished run (the message says what is missing)."""


def load_run(run_dir: Path) -> tuple[dict, Path]:
    """``(summary, recording path)`` of a run directory, or a ReportError naming what is missing."""
    run_dir = Path(run_dir)
    summary_path = run_dir / "summary.json"
    if not run_dir.is_dir():
        raise ReportError(f"{run_dir}: not a directory (give the --out directory of fdir run)")
    if not summary_path.is_file():
        raise ReportError(f"{run_dir}: not a run directory (no summary.json; run fdir run first)")
    try:
        summary = json.loads(summary_path.read_text())
    except json.JSONDecodeError as exc:
        raise ReportError(f"{summary_path}: not valid JSON ({exc.msg})") from None
    if "scenario_resolved" not in summary or "agents" not in summary:
        raise ReportError(f"{summary_path}: not a summary written by fdir run")
    rrd = run_dir / "recording.rrd"
    if not rrd.is_file():
        raise ReportError(
            f"{run_dir}: no recording.rrd (the run was made with --no-viz; re-run without it)"
        )
    return summary, rrd


def choose_agent(summary: dict, agent: int | None) -> int:
    """The agent of the per-agent figures: given, else the first alarmed, else the faulty one."""
    n = len(summary["agents"])
    if agent is not None:
        if not 0 <= agent < n:
            raise ReportError(f"--agent {agent}: must be in 0..{n - 1}")
        return agent
    alarmed = [a["id"] for a in summary["agents"] if a["alarms"]]
    if alarmed:
        return alarmed[0]
    faulty = [f["agent"] for f in summary.get("faults_injected", []) if "agent" in f]
    return faulty[0] if faulty else 0


def choose_time(summary: dict, agent: int, t_s: float | None) -> float:
    """Time of the visible-set figure: given, else the agent's first alarm, else mid-run."""
    if t_s is not None:
        return t_s
    alarms = summary["agents"][agent]["alarms"]
    if alarms:
        return float(alarms[0]["t_s"])
    return 0.5 * float(summary.get("sim_time_s", 0.0))


def _fault_starts(summary: dict, agent: int) -> list[float]:
    return [
        float(f["start_s"])
        for f in summary.get("faults_injected", [])
        if f.get("agent") == agent and "start_s" in f
    ]


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_cost(series: dict, out: Path) -> None:
    """Real-time vs expected cost (paper Fig. 4)."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(8, 4.5))
    for entity, label, style in (
        ("/metrics/H", "H (truth)", "-"),
        ("/metrics/H_ground", "H as fused on the ground", "--"),
        ("/metrics/H_nom", "H_nom (expected, nominal swarm)", ":"),
    ):
        if entity in series:
            t, v = series[entity]
            ax.plot(t / 3600.0, v, style, label=label)
    ax.set_yscale("log")
    ax.set_xlabel("time [h]")
    ax.set_ylabel("information cost H")
    ax.set_title("Real-time vs expected information cost")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)


def _mark_truth_and_alarms(ax, summary: dict, agent: int) -> None:
    for start in _fault_starts(summary, agent):
        ax.axvline(start / 3600.0, color="k", ls="--", lw=1, label="fault injected (truth)")
    for alarm in summary["agents"][agent]["alarms"]:
        ax.axvline(alarm["t_s"] / 3600.0, color="r", lw=1, label=f"alarm: {alarm['type']}")


def plot_fault_signal(series: dict, summary: dict, out: Path) -> None:
    """The fault metric per spacecraft (paper Figs. 5-6)."""
    plt = _plt()
    n = len(summary["agents"])
    fig, axes = plt.subplots(n, 1, figsize=(8, 1.6 * n + 1), sharex=True, squeeze=False)
    for i, ax in enumerate(axes[:, 0]):
        key = f"/fdir/metric/agent-{i}/H_m"
        if key in series:
            t, v = series[key]
            ax.plot(t / 3600.0, v, ".-", ms=3, lw=0.8, color=f"C{i}")
        _mark_truth_and_alarms(ax, summary, i)
        ax.set_ylabel(f"H_m agent-{i}")
        ax.grid(True, alpha=0.3)
    axes[-1, 0].set_xlabel("time [h]")
    axes[0, 0].set_title("Fault signal H_m per spacecraft (dashed: fault injected, red: alarm)")
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)


def plot_threshold(series: dict, summary: dict, agent: int, out: Path) -> None:
    """Adaptive threshold against the metric for one spacecraft (paper Fig. 7)."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(8, 4.5))
    base = f"/fdir/metric/agent-{agent}"
    if f"{base}/H_m" in series:
        t, v = series[f"{base}/H_m"]
        ax.plot(t / 3600.0, v, ".-", label="H_m (fault metric)")
    if f"{base}/tau" in series:
        t, v = series[f"{base}/tau"]
        ax.step(t / 3600.0, v, where="post", label="tau (adaptive threshold)")
    _mark_truth_and_alarms(ax, summary, agent)
    handles, labels = ax.get_legend_handles_labels()
    unique = dict(zip(labels, handles, strict=True))
    ax.legend(unique.values(), unique.keys())
    ax.set_xlabel("time [h]")
    ax.set_ylabel("metric")
    ax.set_title(f"Adaptive threshold vs fault metric, agent-{agent}")
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)


def visible_sets(
    scenario, pos_m: np.ndarray, boresight: np.ndarray
) -> tuple[np.ndarray, np.ndarray, int, np.ndarray]:
    """``(visible (M,), sampled union (M,), target POI, sampled directions (S, 3))`` for one camera.

    See the module docstring for the choice of the target POI and the sampled set.
    """
    from swarm_fdir.ground.shadow import random_directions_in_cone
    from swarm_fdir.inspection.world import build_world

    world = build_world(scenario)
    vis = world.visibility
    visible = vis.query(pos_m, boresight).visible[0]
    rel = world.pois.pos_body_m - pos_m
    unit = rel / np.linalg.norm(rel, axis=1, keepdims=True)
    off_axis = np.arccos(np.clip(unit @ boresight, -1.0, 1.0))
    pool = np.flatnonzero(visible) if visible.any() else np.arange(len(off_axis))
    target = int(pool[np.argmin(off_axis[pool])])
    rng = np.random.default_rng(scenario.seed)
    count = max(scenario.fdir.threshold_samples, 1)
    dirs = random_directions_in_cone(rng, unit[target][None, :], scenario.fdir.epsilon_rad, count)[
        0
    ]
    sampled = vis.query(np.repeat(pos_m[None, :], count, axis=0), dirs).visible.any(axis=0)
    return visible, np.asarray(sampled), target, dirs


def plot_visible_set(summary: dict, rrd: Path, agent: int, t_s: float, out: Path) -> float:
    """Visible set and epsilon-neighbourhood (paper Fig. 3). Returns the time actually used."""
    from swarm_fdir.scenario import scenario_from_dict
    from swarm_fdir.sim.viz import read_poses

    plt = _plt()
    scenario = scenario_from_dict(summary["scenario_resolved"])
    times, positions, boresights = read_poses(rrd, agent)
    k = int(np.argmin(np.abs(times - t_s)))
    pos, fwd = positions[k], boresights[k] / np.linalg.norm(boresights[k])
    visible, sampled, target, dirs = visible_sets(scenario, pos, fwd)
    from swarm_fdir.inspection.world import build_world

    pois = build_world(scenario).pois.pos_body_m
    fig = plt.figure(figsize=(12, 5.5))
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    ax.scatter(*pois[~visible].T, s=2, c="0.75", label="POIs")
    ax.scatter(*pois[visible].T, s=6, c="C0", label=f"visible ({int(visible.sum())})")
    ax.scatter(*pois[target], s=60, c="C3", marker="*", label="target POI")
    ax.set_title(f"agent-{agent} at t = {times[k]:.0f} s: visible set")
    ax.set_xlabel("x LVLH [m]")
    ax.set_ylabel("y LVLH [m]")
    ax.set_zlabel("z LVLH [m]")
    ax.set_box_aspect(np.maximum(np.ptp(pois, axis=0), 1e-3))
    ax.legend(loc="upper left", fontsize=8)
    # right: angular view around the boresight (gnomonic projection, degrees)
    up = np.array([0.0, 0.0, 1.0]) if abs(fwd[2]) < 0.95 else np.array([1.0, 0.0, 0.0])
    right = np.cross(fwd, up)
    right /= np.linalg.norm(right)
    down = np.cross(fwd, right)
    rel = pois - pos
    depth = rel @ fwd
    ahead = depth > 0
    xy = np.degrees(np.column_stack([rel @ right, rel @ down]) / np.maximum(depth, 1e-9)[:, None])
    dxy = np.degrees(np.column_stack([dirs @ right, dirs @ down]) / (dirs @ fwd)[:, None])
    ax2 = fig.add_subplot(1, 2, 2)
    ax2.scatter(*xy[ahead & ~visible & ~sampled].T, s=3, c="0.8", label="not visible")
    ax2.scatter(
        *xy[ahead & sampled & ~visible].T, s=8, c="C1", label="visible with sampled pointing (S')"
    )
    ax2.scatter(*xy[ahead & visible].T, s=8, c="C0", label="visible now")
    ax2.scatter(*dxy.T, s=30, c="k", marker="x", label="sampled pointings")
    ax2.scatter(*xy[target], s=90, c="C3", marker="*", label="target POI")
    fov = math.degrees(scenario.sensor.fov_half_angle_rad)
    eps = math.degrees(scenario.fdir.epsilon_rad)
    ax2.add_patch(plt.Circle((0, 0), fov, fill=False, color="C0", ls="-", label="field of view"))
    ax2.add_patch(
        plt.Circle(tuple(xy[target]), eps, fill=False, color="C3", ls="--", label="epsilon")
    )
    lim = fov + eps + 5
    ax2.set_xlim(-lim, lim)
    ax2.set_ylim(lim, -lim)
    ax2.set_aspect("equal")
    ax2.set_xlabel("right of boresight [deg]")
    ax2.set_ylabel("below boresight [deg]")
    ax2.set_title(f"epsilon-neighbourhood ({eps:.1f} deg) around the target POI")
    ax2.legend(loc="lower left", fontsize=7)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return float(times[k])


def summary_table(summary: dict) -> str:
    """HTML table of the agents' outcome (truth next to what FDIR concluded)."""
    rows = []
    for a in summary["agents"]:
        alarms = "; ".join(
            f"{al['type']} at {al['t_s']:.0f} s ({al.get('performance', '')})" for al in a["alarms"]
        )
        rows.append(
            "<tr>"
            + "".join(
                f"<td>{html.escape(str(x))}</td>"
                for x in (
                    f"agent-{a['id']}",
                    a.get("truth"),
                    a.get("status"),
                    alarms or "none",
                    a.get("reports_sent"),
                    a.get("reports_received"),
                )
            )
            + "</tr>"
        )
    head = "".join(
        f"<th>{h}</th>"
        for h in ("agent", "truth", "FDIR status", "alarms", "reports sent", "received")
    )
    return f"<table><tr>{head}</tr>{''.join(rows)}</table>"


def write_index(summary: dict, out_dir: Path, agent: int, t_used: float) -> Path:
    """``index.html``: the summary table, the comm totals and every figure."""
    c = summary.get("comms", {})
    g = summary.get("global", {})
    facts = {
        "scenario": summary.get("scenario"),
        "seed": summary.get("seed"),
        "sim time [s]": summary.get("sim_time_s"),
        "wall time [s]": round(float(summary.get("wall_time_s", 0.0)), 1),
        "complete": summary.get("complete"),
        "H final (truth)": g.get("H_final"),
        "H_nom final": g.get("H_nom_final"),
        "messages sent / delivered": f"{c.get('sent')} / {c.get('delivered')}",
        "dropped range / random / burst": (
            f"{c.get('dropped_range')} / {c.get('dropped_random')} / {c.get('dropped_burst')}"
        ),
        "faults injected (truth)": json.dumps(summary.get("faults_injected", [])),
    }
    fact_rows = "".join(
        f"<tr><th>{html.escape(k)}</th><td>{html.escape(str(v))}</td></tr>"
        for k, v in facts.items()
    )
    captions = {
        "cost.png": "Real-time vs expected information cost",
        "fault_signal.png": "Fault signal H_m per spacecraft",
        "threshold.png": f"Adaptive threshold vs metric, agent-{agent}",
        "visible_set.png": f"Visible set and epsilon-neighbourhood, agent-{agent} at {t_used:.0f} s",
    }
    figs = "".join(
        f'<figure><img src="{name}" alt="{html.escape(cap)}"><figcaption>{html.escape(cap)}'
        "</figcaption></figure>"
        for name, cap in captions.items()
    )
    page = f"""<!doctype html>
<html><head><meta charset="utf-8"><title>swarm-fdir report: {html.escape(str(summary.get("scenario")))}</title>
<style>body{{font-family:sans-serif;max-width:1200px;margin:2em auto}}table{{border-collapse:collapse;margin:1em 0}}
td,th{{border:1px solid #ccc;padding:4px 8px;text-align:left}}img{{max-width:100%}}figure{{margin:2em 0}}</style>
</head><body><h1>swarm-fdir run report</h1>
<table>{fact_rows}</table>
<h2>Agents: truth and FDIR</h2>{summary_table(summary)}
<h2>Figures</h2>{figs}
</body></html>
"""
    index = out_dir / "index.html"
    tmp = out_dir / ".index.html.tmp"
    tmp.write_text(page)
    tmp.replace(index)
    return index


def write_report(run_dir: Path, *, agent: int | None = None, t_s: float | None = None) -> Path:
    """Write every figure and ``index.html`` into ``run_dir/report/``; returns the index path."""
    from swarm_fdir.sim.viz import read_scalars

    summary, rrd = load_run(run_dir)
    agent = choose_agent(summary, agent)
    t_s = choose_time(summary, agent, t_s)
    out = Path(run_dir) / "report"
    out.mkdir(exist_ok=True)
    series = read_scalars(rrd)
    plot_cost(series, out / "cost.png")
    plot_fault_signal(series, summary, out / "fault_signal.png")
    plot_threshold(series, summary, agent, out / "threshold.png")
    t_used = plot_visible_set(summary, rrd, agent, t_s, out / "visible_set.png")
    return write_index(summary, out, agent, t_used)
