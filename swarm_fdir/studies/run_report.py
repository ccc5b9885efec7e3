"""``fdir report DIR``: the paper's figure types as PNGs, and an ``index.html`` with the summary.

Inputs are the run's outputs only: ``summary.json`` (resolved scenario, agents, alarms, faults
injected) and ``recording.rrd`` (the time series and truth poses, read with ``sim.viz``). Figures
(matplotlib, Agg backend), one per paper figure type:

* ``cost.png``: real-time cost ``H`` (truth, and as fused on the ground) against the expected
  (nominal) cost ``H_nom`` (paper Fig. 4);
* ``fault_signal.png``: the story of each decision (``studies.story``): per spacecraft each test
  over its own threshold (the fault metric ``H_m``, paper Fig. 5-6, and the test that fired),
  unarmed periods, persistence, alarms open and cleared, and a comms strip per agent;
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

from swarm_fdir.scenario.faults import FAULT_BY_NAME, label_of
from swarm_fdir.studies.figures import (
    ALARM_RGB,
    DOWN_RGB,
    TRUTH_RGB,
    _mark_alarms,
    _plt,
    _unique_legend,
    agent_rgb,
    alarm_note,
    fault_windows,
    link_down_periods,
)

FIGURES = ("fault_signal.png", "cost.png", "threshold.png", "visible_set.png")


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
            f"{run_dir}: no recording.rrd (the run was made without one: fdir run --no-viz, or "
            "a campaign run without --keep-recordings; fdir rerun CAMPAIGN_DIR KEY re-runs a "
            "campaign row with its recording)"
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
    return [float(w[0]) for w in fault_windows(summary, agent)]


def fault_in_file_units(fault: dict) -> str:
    """One fault as the scenario file writes it (degrees for pointing, not radians)."""
    kind = str(fault.get("type", "?"))
    mag = fault.get("magnitude")
    spec = FAULT_BY_NAME.get(kind)
    if mag is None:
        size = ""
    elif spec is None:  # a type this version does not know: the bare number
        size = f", x{float(mag):.3g}"
    else:
        size = spec.magnitude_text(float(mag))
    dur = fault.get("duration_s")
    until = "to the end" if dur is None or not math.isfinite(float(dur)) else f"for {dur:.0f} s"
    return f"agent-{fault.get('agent')}: {kind}{size}, from {float(fault['start_s']):.0f} s {until}"


def _shade_context(ax, series: dict, summary: dict, agent: int) -> None:
    """Link-down periods (grey) and the truth fault window (orange) behind the data."""
    end = float(summary.get("sim_time_s", 0.0))
    for lo, hi in link_down_periods(series, agent, end):
        ax.axvspan(lo, hi, color=DOWN_RGB, lw=0, zorder=0, label="out of the ground's range")
    for lo, hi, _ in fault_windows(summary, agent):
        ax.axvspan(lo, hi, color=TRUTH_RGB, alpha=0.35, lw=0, zorder=0, label="fault (truth)")


def _interp(series: dict, key: str, t: np.ndarray) -> np.ndarray | None:
    if key not in series:
        return None
    ts, v = series[key]
    return np.interp(t, ts, v)


def plot_cost(series: dict, summary: dict, out: Path) -> None:
    """Real-time vs expected cost (paper Fig. 4), fault and alarm marked, and ``H - H_nom``."""
    plt = _plt()
    fig, (ax, ax2) = plt.subplots(
        2, 1, figsize=(11.5, 6.5), sharex=True, gridspec_kw={"height_ratios": [3, 2]}
    )
    for entity, label, style, colour in (
        ("/metrics/H", "H (truth)", "-", "C0"),
        ("/metrics/H_ground", "H as fused on the ground", "--", "k"),
        ("/metrics/H_nom", "H_nom (expected, nominal swarm)", ":", "0.45"),
    ):
        if entity in series:
            t, v = series[entity]
            ax.plot(t, v, style, color=colour, lw=1.6, label=label)
    faulty = sorted({f["agent"] for f in summary.get("faults_injected", []) if "agent" in f})
    alarmed = [a["id"] for a in summary["agents"] if a["alarms"]]
    for axis in (ax, ax2):
        for agent in faulty:
            for lo, _, kind in fault_windows(summary, agent):
                axis.axvline(
                    lo, color="#e66101", lw=1.5, label=f"fault injected: agent-{agent} ({kind})"
                )
        for agent in alarmed:
            _mark_alarms(axis, summary, agent, annotate=False)
    for agent in alarmed:
        al = summary["agents"][agent]["alarms"][0]
        text = f"ALARM agent-{agent}\n{label_of(al['type'])}"
        alarm_note(ax, text, float(al["t_s"]), y=0.97, dx=5)
    ax.set_yscale("log")
    ax.set_ylabel("information cost H")
    ax.set_title("Real-time vs expected information cost")
    ax.grid(True, which="major", alpha=0.3)
    _unique_legend(ax, [ax], loc="upper left", bbox_to_anchor=(1.01, 1.0), framealpha=0.95)
    # H_ground - H_nom at H_nom's samples (same vintages: what the global check compares); the
    # curves overlap on the log axis. Linear, scaled to the run after its first tenth.
    if "/metrics/H_nom" in series and "/metrics/H_ground" in series:
        t_nom, h_nom = series["/metrics/H_nom"]
        diff = _interp(series, "/metrics/H_ground", t_nom) - h_nom
        ax2.plot(t_nom, diff, "-", color="k", lw=1.4, label="H_ground - H_nom")
        end = float(summary.get("sim_time_s", t_nom[-1]))
        tail = diff[t_nom >= 0.1 * end]
        if tail.size:
            span = max(float(np.nanmax(np.abs(tail))), 1e-12) * 1.2
            ax2.set_ylim(-span, span)
        ax2.axhline(0.0, color="0.3", lw=0.8)
        ax2.fill_between(t_nom, 0, diff, where=diff > 0, color=ALARM_RGB, alpha=0.15, lw=0)
    ax2.set_ylabel("H_ground - H_nom\n(> 0: behind the plan)")
    ax2.set_xlabel("sim time [s]")
    ax2.grid(True, alpha=0.3)
    _unique_legend(ax2, [ax2], loc="upper left", bbox_to_anchor=(1.01, 1.0), framealpha=0.95)
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    plt.close(fig)


def plot_fault_signal(series: dict, summary: dict, out: Path) -> None:
    """The story: per spacecraft the fault metric ``H_m`` and its threshold on one shared scale,
    the truth fault window, the link-down periods, the alarm's evidence and decision times."""
    plt = _plt()
    n = len(summary["agents"])
    fig, axes = plt.subplots(n, 1, figsize=(10, 1.55 * n + 1.6), sharex=True, sharey=True)
    axes = np.atleast_1d(axes)
    top = 0.0
    for i, ax in enumerate(axes):
        base = f"/fdir/metric/agent-{i}"
        _shade_context(ax, series, summary, i)
        if f"{base}/tau" in series:
            t, v = series[f"{base}/tau"]
            ax.step(t, v, where="post", color="0.2", ls="--", lw=1.2, label="threshold tau")
            top = max(top, float(np.nanmax(v)))
        if f"{base}/H_m" in series:
            t, v = series[f"{base}/H_m"]
            ax.plot(t, v, ".-", ms=2.5, lw=0.8, color=agent_rgb(i), label="fault metric H_m")
            top = max(top, float(np.nanmax(v)))
        _plot_band_metric(ax, series, base)
        _mark_alarms(ax, summary, i)
        a = summary["agents"][i]
        ax.set_ylabel(f"agent-{i}", rotation=0, ha="right", va="center", fontweight="bold")
        ax.text(
            1.005,
            0.5,
            f"truth: {a.get('truth')}\nFDIR: {a.get('status')}",
            transform=ax.transAxes,
            va="center",
            fontsize=8,
        )
        ax.grid(True, alpha=0.3)
    axes[0].set_ylim(0.0, top * 1.15 if top > 0 else 1.0)
    axes[-1].set_xlabel("sim time [s] (reports every 60 s; metric at the report's time)")
    fig.suptitle(
        "Fault metric H_m per spacecraft against its threshold tau (one shared y scale)", y=0.995
    )
    _unique_legend(
        fig, axes, loc="upper center", ncol=4, bbox_to_anchor=(0.5, 0.965), frameon=False
    )
    fig.tight_layout(rect=(0.0, 0.0, 0.93, 0.93))
    fig.savefig(out, dpi=120)
    plt.close(fig)


def _plot_band_metric(ax, series: dict, base: str) -> None:
    """``H_m`` from the visibility band's nearest prediction (``ground.viz``'s ``H_m_band``, the
    statistic a window's exceedance is decided on), where the recording has it."""
    if f"{base}/H_m_band" in series:
        t, v = series[f"{base}/H_m_band"]
        ax.plot(
            t, v, "-", lw=0.8, color="steelblue", alpha=0.8, label="H_m from the band (decides)"
        )


def plot_threshold(series: dict, summary: dict, agent: int, out: Path) -> None:
    """Adaptive threshold against the metric for one spacecraft (paper Fig. 7)."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(9, 4.5))
    base = f"/fdir/metric/agent-{agent}"
    _shade_context(ax, series, summary, agent)
    if f"{base}/H_m" in series:
        t, v = series[f"{base}/H_m"]
        ax.plot(t, v, ".-", ms=3, color=agent_rgb(agent), label="H_m (fault metric)")
    _plot_band_metric(ax, series, base)
    if f"{base}/tau" in series:
        t, v = series[f"{base}/tau"]
        ax.step(t, v, where="post", color="0.2", ls="--", label="tau (adaptive threshold)")
    _mark_alarms(ax, summary, agent)
    _unique_legend(ax, [ax], loc="upper left", bbox_to_anchor=(1.01, 1.0), framealpha=0.95)
    ax.set_xlabel("sim time [s]")
    ax.set_ylabel("metric H_m, threshold tau")
    ax.set_title(f"Adaptive threshold vs fault metric, agent-{agent}")
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    plt.close(fig)


def visible_sets(
    scenario, pos_m: np.ndarray, boresight: np.ndarray
) -> tuple[np.ndarray, np.ndarray, int, np.ndarray]:
    """``(visible (M,), sampled union (M,), target POI, sampled directions (S, 3))`` for one camera.

    See the module docstring for the choice of the target POI and the sampled set.
    """
    from swarm_fdir.ground.shadow import random_directions_in_cone
    from swarm_fdir.wire.worldcache import world_for

    world = world_for(scenario)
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


MIN_VISIBLE = 15
"""The visible-set figure moves to the nearest pose where the agent sees at least this many POIs."""


def seeing_index(world, times: np.ndarray, positions, boresights, t_s: float) -> int:
    """Index of the pose nearest ``t_s`` (searching outward, every 12th pose) that sees at least
    ``MIN_VISIBLE`` POIs; the nearest pose when none does."""
    k0 = int(np.argmin(np.abs(times - t_s)))
    order = np.argsort(np.abs(np.arange(len(times)) - k0), kind="stable")[::12]
    best, best_count = k0, -1
    for k in order[:200]:
        fwd = boresights[k] / np.linalg.norm(boresights[k])
        count = int(world.visibility.query(positions[k], fwd).visible[0].sum())
        if count >= MIN_VISIBLE:
            return int(k)
        if count > best_count:
            best, best_count = int(k), count
    return best


def plot_visible_set(summary: dict, rrd: Path, agent: int, t_s: float, out: Path) -> float:
    """Visible set and epsilon-neighbourhood (paper Fig. 3). Returns the time actually used."""
    from matplotlib.ticker import MaxNLocator

    from swarm_fdir.scenario import scenario_from_dict
    from swarm_fdir.sim.viz import read_poses
    from swarm_fdir.wire.worldcache import world_for

    plt = _plt()
    scenario = scenario_from_dict(summary["scenario_resolved"])
    world = world_for(scenario)
    times, positions, boresights = read_poses(rrd, agent)
    k = seeing_index(world, times, positions, boresights, t_s)
    pos, fwd = positions[k], boresights[k] / np.linalg.norm(boresights[k])
    visible, sampled, target, dirs = visible_sets(scenario, pos, fwd)
    pois = world.pois.pos_body_m
    up = np.array([0.0, 0.0, 1.0]) if abs(fwd[2]) < 0.95 else np.array([1.0, 0.0, 0.0])
    right = np.cross(fwd, up)
    right /= np.linalg.norm(right)
    down = np.cross(fwd, right)
    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(13, 5.8), gridspec_kw={"width_ratios": [1, 1]})
    # left: the target as the camera sees it, orthographic (metres, equal axes), far side first
    order = np.argsort(-(pois - pos) @ fwd)
    plane = np.column_stack([pois @ right, pois @ down])
    hidden = order[~visible[order]]
    ax.scatter(*plane[hidden].T, s=4, c="0.78", label="POIs not visible")
    ax.scatter(*plane[visible].T, s=10, c="C0", label=f"visible now ({int(visible.sum())})")
    ax.scatter(*plane[target], s=160, c="C3", marker="*", label="target POI", zorder=5)
    rng_m = float(np.linalg.norm(pos))
    ax.set_title(
        f"agent-{agent} at t = {times[k]:.0f} s, {rng_m:.0f} m from the target: visible set"
    )
    ax.set_aspect("equal")
    ax.invert_yaxis()
    ax.set_xlabel("right of boresight [m] (orthographic, seen from the camera)")
    ax.set_ylabel("below boresight [m]")
    ax.xaxis.set_major_locator(MaxNLocator(8, integer=True))
    ax.yaxis.set_major_locator(MaxNLocator(8, integer=True))
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper left", bbox_to_anchor=(0.0, -0.16), ncol=3, fontsize=8, frameon=False)
    # right: angular view around the boresight (gnomonic projection, degrees)
    rel = pois - pos
    depth = rel @ fwd
    ahead = depth > 0
    xy = np.degrees(np.column_stack([rel @ right, rel @ down]) / np.maximum(depth, 1e-9)[:, None])
    dxy = np.degrees(np.column_stack([dirs @ right, dirs @ down]) / (dirs @ fwd)[:, None])
    ax2.scatter(*xy[ahead & ~visible & ~sampled].T, s=3, c="0.8", label="not visible")
    ax2.scatter(
        *xy[ahead & sampled & ~visible].T, s=8, c="C1", label="visible with sampled pointing (S')"
    )
    ax2.scatter(*xy[ahead & visible].T, s=8, c="C0", label="visible now")
    ax2.scatter(*dxy.T, s=30, c="k", marker="x", label="sampled pointings")
    ax2.scatter(*xy[target], s=120, c="C3", marker="*", label="target POI")
    fov = math.degrees(scenario.sensor.fov_half_angle_rad)
    eps = math.degrees(scenario.fdir.epsilon_rad)
    ax2.add_patch(plt.Circle((0, 0), fov, fill=False, color="C0", ls="-", label="field of view"))
    ax2.add_patch(
        plt.Circle(tuple(xy[target]), eps, fill=False, color="C3", ls="--", label="epsilon")
    )
    reach = float(np.max(np.abs(xy[target]))) + eps + np.degrees(scenario.sensor.fov_half_angle_rad)
    lim = max(fov, reach) + 2.0
    ax2.set_xlim(-lim, lim)
    ax2.set_ylim(lim, -lim)
    ax2.set_aspect("equal")
    ax2.set_xlabel("right of boresight [deg]")
    ax2.set_ylabel("below boresight [deg]")
    ax2.set_title(f"epsilon-neighbourhood ({eps:.1f} deg) around the target POI")
    ax2.legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize=8)
    ax2.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    plt.close(fig)
    return float(times[k])


def _num(value) -> str:
    """A number to 4 significant digits (``-`` when absent)."""
    return "-" if value is None else f"{float(value):.4g}"


def recovery_table(summary: dict) -> str:
    """HTML table of the recovery actions (``[recovery] enabled``; empty string otherwise)."""
    rec = summary.get("recovery")
    if not isinstance(rec, dict):
        return ""
    head = "".join(
        f"<th>{h}</th>"
        for h in ("t [s]", "agent", "type", "policy", "action", "commands", "delivery delay [s]")
    )
    rows = []

    def row(cells: tuple[str, ...]) -> None:
        rows.append("<tr>" + "".join(f"<td>{html.escape(str(c))}</td>" for c in cells) + "</tr>")

    for a in rec.get("actions", []):
        delay = a.get("delivery_delay_s")
        cells = (
            f"{a['t_ns'] / 1e9:.0f}",
            f"agent-{a['agent']}",
            label_of(a["type"]),
            a["policy"],
            a["action"] + ("" if a.get("executed", True) else " (not executed)"),
            ", ".join(str(c) for c in a.get("command_ids", ())) or "-",
            "-"
            if not a.get("command_ids")
            else (f"{delay:.0f}" if delay is not None else "undelivered"),
        )
        row(cells)
    for e in rec.get("escapes", []):  # a passivated agent's own burn (planning.escape)
        what = (
            f"fired {1000 * e['delta_v_mps']:.1f} mm/s at tick {e['fire_tick']}"
            if e["kind"] == "escape_burn"
            else f"not possible: {e['why']}"
        )
        row(
            (
                f"{e['t_ns'] / 1e9:.0f}",
                f"agent-{e['agent']}",
                label_of("orbit_actuator"),
                "escape burn (on board)",
                what,
                "-",
                "-",
            )
        )
    error = rec.get("belief_error")
    belief = (
        f"<p>Ground's belief error |H_ground - H| / H: {_num(error)}</p>"
        if error is not None
        else ""
    )
    body = "".join(rows) or "<tr><td colspan=7>none</td></tr>"
    return f"<h2>Recovery</h2>{belief}<table><tr>{head}</tr>{body}</table>"


def summary_table(summary: dict) -> str:
    """HTML table of the agents' outcome (truth next to what FDIR concluded)."""
    rows = []
    mission = summary.get("mission") or {}
    dv = {m["id"]: m["delta_v_mps"] for m in mission.get("agents", [])}
    for a in summary["agents"]:
        alarms = "; ".join(
            f"{label_of(al['type'])} decided at {al['t_s']:.0f} s"
            + (
                f" (evidence {al['evidence_t_s']:.0f} s)"
                if al.get("evidence_t_s") is not None
                else ""
            )
            for al in a["alarms"]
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
                    _num(a.get("h_i_final")),
                    a.get("reports_sent"),
                    a.get("reports_received"),
                    _num(dv.get(a["id"])),
                )
            )
            + "</tr>"
        )
    head = "".join(
        f"<th>{h}</th>"
        for h in (
            "agent",
            "truth",
            "FDIR status",
            "alarms",
            "H_i final",
            "reports sent",
            "received",
            "delta-v [m/s]",
        )
    )
    return f"<table><tr>{head}</tr>{''.join(rows)}</table>"


def avoidance_fact(summary: dict) -> str | None:
    """The report's collision-avoidance fact (``recovery.avoidance``: detours flown, declined,
    their fuel), or None when none was flown or declined."""
    avoidance = (summary.get("recovery") or {}).get("avoidance") or {}
    if not (sum(avoidance.get("detours") or []) or avoidance.get("declined")):
        return None
    return (
        f"{sum(avoidance.get('adopted') or [])} / {avoidance.get('declined', 0)} "
        f"({_num(avoidance.get('delta_v_total_mps'))} m/s)"
    )


def write_index(summary: dict, out_dir: Path, agent: int, t_used: float) -> Path:
    """``index.html``: the summary table, the comm totals and every figure."""
    c = summary.get("comms", {})
    g = summary.get("global", {})
    faults = summary.get("faults_injected", [])
    facts = {
        "scenario": summary.get("scenario"),
        "seed": summary.get("seed"),
        "sim time [s]": f"{float(summary.get('sim_time_s', 0.0)):.0f}",
        "wall time [s]": f"{float(summary.get('wall_time_s', 0.0)):.1f}",
        "complete": summary.get("complete"),
        "H final (truth)": _num(g.get("H_final")),
        "H final (as fused on the ground)": _num(g.get("H_ground_final")),
        "H_nom final": _num(g.get("H_nom_final")),
        "messages sent / delivered": f"{c.get('sent')} / {c.get('delivered')}",
        "dropped range / random / burst": (
            f"{c.get('dropped_range')} / {c.get('dropped_random')} / {c.get('dropped_burst')}"
        ),
        "faults injected (truth)": "; ".join(fault_in_file_units(f) for f in faults) or "none",
    }
    m = summary.get("mission") or {}
    if m:
        facts["PROs"] = m.get("pros")
        facts["mission complete at [s]"] = m.get("time_to_complete_s") or "never"
        facts["complete for the ground at [s]"] = m.get("time_to_complete_ground_s") or "never"
        facts["delta-v total [m/s]"] = _num(m.get("delta_v_total_mps"))
        facts["min separation / min target distance [m]"] = (
            f"{_num(m.get('min_separation_m'))} / {_num(m.get('min_target_distance_m'))}"
        )
        facts["safe-set violations (truth)"] = m.get("safe_set_violations")
        if "safe_set_violations_after_alarm" in m:  # what recovery could act on
            facts["of which after an alarm on an agent in them"] = m.get(
                "safe_set_violations_after_alarm"
            )
    detours = avoidance_fact(summary)
    if detours is not None:
        facts["collision-avoidance detours flown / declined"] = detours
    if "poi_check" in summary:
        pc = summary["poi_check"]
        facts["POIs no camera position can see"] = (
            f"{pc.get('unseeable')} of {pc.get('checked')} ({pc.get('policy')})"
        )
    fact_rows = "".join(
        f"<tr><th>{html.escape(k)}</th><td>{html.escape(str(v))}</td></tr>"
        for k, v in facts.items()
    )
    captions = {
        "fault_signal.png": (
            "The story: per spacecraft each test over its own threshold (log scale, 1 = the "
            "threshold): the metric H_m / tau (hatched while tau is infinite: not armed), and "
            "for an alarmed agent the test that fired; filled dots exceed, k/n counts them "
            "against the persistence; orange = fault (truth), red bar = alarm open, dotted red "
            "= the alarm's evidence time, solid red = the ground's decision. Under each row its "
            "link to the ground: grey = out of range, each report first try / retried / stored "
            "(sent when back in range) / late, red x = messages dropped while in range"
        ),
        "cost.png": "Real-time vs expected information cost, and H - H_nom",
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
<h2>Agents: truth and FDIR</h2>{summary_table(summary)}{recovery_table(summary)}
<p>H_i is each observer's cumulative first-order decrease of the cost (paper eq. "decomposed_cost",
in the cost's units, weights frozen at each consensus epoch): a progress score, not a share of H.</p>
<h2>Figures</h2>{figs}
</body></html>
"""
    index = out_dir / "index.html"
    tmp = out_dir / ".index.html.tmp"
    tmp.write_text(page)
    tmp.replace(index)
    return index


def run_windows(run_dir: Path) -> list[dict]:
    """The run's detector windows (``studies.tables``), or ``[]`` if its parts do not hold
    them (a run made before the ground recorded each window's tests)."""
    from swarm_fdir.studies.tables import read_run_windows

    try:
        rows = read_run_windows(run_dir)
    except ValueError:
        return []
    return rows if any(r.get("performance") is not None for r in rows) else []


def write_report(run_dir: Path, *, agent: int | None = None, t_s: float | None = None) -> Path:
    """Write every figure and ``index.html`` into ``run_dir/report/``; returns the index path."""
    from swarm_fdir.sim.viz import read_scalars

    summary, rrd = load_run(run_dir)
    agent = choose_agent(summary, agent)
    t_s = choose_time(summary, agent, t_s)
    out = Path(run_dir) / "report"
    out.mkdir(exist_ok=True)
    series = read_scalars(rrd)
    plot_cost(series, summary, out / "cost.png")
    windows = run_windows(Path(run_dir))
    if windows:  # the story of each decision (studies.story); the metric alone without the table
        from swarm_fdir.studies.story import plot_story

        plot_story(series, summary, windows, out / "fault_signal.png")
    else:
        plot_fault_signal(series, summary, out / "fault_signal.png")
    plot_threshold(series, summary, agent, out / "threshold.png")
    t_used = plot_visible_set(summary, rrd, agent, t_s, out / "visible_set.png")
    return write_index(summary, out, agent, t_used)
