"""The figure helpers the run report and its story figure share (``studies.run_report``,
``studies.story``): the agents' colours, the truth fault windows, link-down periods, alarm marks
and one legend per figure (matplotlib, Agg backend)."""

from __future__ import annotations

import math
from typing import Any

from swarm_fdir.scenario.faults import label_of


def fault_windows(summary: dict, agent: int) -> list[tuple[float, float, str]]:
    """``(start_s, end_s, type)`` of every truth fault of ``agent`` (end = run end if open)."""
    end_run = float(summary.get("sim_time_s", 0.0))
    out = []
    for f in summary.get("faults_injected", []):
        if f.get("agent") != agent or "start_s" not in f:
            continue
        start = float(f["start_s"])
        dur = f.get("duration_s")
        end = end_run if dur is None or not math.isfinite(float(dur)) else start + float(dur)
        out.append((start, min(end, end_run), str(f.get("type", "fault"))))
    return out


def link_down_periods(series: dict, agent: int, end_s: float) -> list[tuple[float, float]]:
    """``(start_s, end_s)`` while agent ``agent`` is out of the ground's range (recorded steps)."""
    key = f"/links/up/agent-{agent}--ground"
    if key not in series:
        return []
    t, up = series[key]
    periods, down_since = [], None
    for ti, ui in zip(t, up, strict=True):
        if ui < 0.5 and down_since is None:
            down_since = float(ti)
        elif ui >= 0.5 and down_since is not None:
            periods.append((down_since, float(ti)))
            down_since = None
    if down_since is not None:
        periods.append((down_since, end_s))
    return periods


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plt.rcParams.update({"font.size": 10, "axes.titlesize": 11, "legend.fontsize": 9})
    return plt


def agent_rgb(i: int) -> tuple[float, float, float]:
    """Agent ``i``'s colour, the same as in the viewer (never the alarm's red)."""
    from swarm_fdir.wire.viz import agent_color

    r, g, b = (int(c) for c in agent_color(i))
    return (r / 255, g / 255, b / 255)


TRUTH_RGB = "#f4a582"  # the truth fault window (light orange)


DOWN_RGB = "0.85"  # link to the ground down (light grey)


ALARM_RGB = "#d62728"


def _mark_alarms(ax, summary: dict, agent: int, *, annotate: bool = True) -> None:
    """Evidence time (dotted) and decision time (solid, red) of each alarm, with its type."""
    for alarm in summary["agents"][agent]["alarms"]:
        t_dec = float(alarm["t_s"])
        t_ev = alarm.get("evidence_t_s")
        if t_ev is not None:
            ax.axvline(t_ev, color=ALARM_RGB, ls=":", lw=1.5, label="alarm evidence time")
        ax.axvline(t_dec, color=ALARM_RGB, lw=2.0, label="alarm decision time")
        if annotate:
            text = f"ALARM {label_of(alarm['type'])}\ndecided {t_dec:.0f} s"
            if t_ev is not None:
                text += f"\nevidence {float(t_ev):.0f} s (delay {t_dec - float(t_ev):.0f} s)"
            bbox = {"boxstyle": "round", "fc": "white", "ec": ALARM_RGB, "alpha": 0.9}
            alarm_note(ax, text, t_dec, y=0.42, dx=6, fontsize=9, bbox=bbox)


def alarm_note(ax, text: str, t_s: float, *, y: float, dx: float, **style: Any) -> None:
    """``text`` in bold alarm red, ``dx`` points right of time ``t_s`` [s], its top at ``y``
    (a fraction of the axes' height); ``style``: more text properties (size, box)."""
    ax.annotate(
        text,
        xy=(t_s, y),
        xycoords=("data", "axes fraction"),
        xytext=(dx, 0),
        textcoords="offset points",
        va="top",
        color=ALARM_RGB,
        fontweight="bold",
        **style,
    )


def _unique_legend(fig_or_ax, axes, **kw) -> None:
    seen: dict[str, object] = {}
    for ax in axes:
        for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
            seen.setdefault(lab, h)
    fig_or_ax.legend(list(seen.values()), list(seen.keys()), **kw)
