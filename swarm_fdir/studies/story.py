"""The story figure (``fault_signal.png``): why the ground decided what it decided, per agent.

Each agent has a row and a comms strip under it. The row draws every test the agent's decisions
rest on as its statistic **over its own threshold** on a log scale, so 1 is the threshold
whatever the test's units and a spike of 1e5 does not flatten the other rows (each row scales to
its own data):

* the metric test, ``H_m / tau`` (docs/fdir.md, "Metric, guard and performance class"); while
  ``tau`` is infinite the test is **not armed** (it cannot fire): that period is hatched and
  labelled, never drawn as a threshold of 0;
* for an alarmed agent, the test that fired (its alarm's type: pointing error over the pointing
  threshold, velocity residual over its threshold, ...; docs/fdir.md, "Identification");
* filled markers where a window exceeded, with its count in the run of exceedances against
  ``fdir.persistence`` (an alarm needs that many in a row: one lonely crossing is drawn, and
  why no alarm followed is visible), and the open alarm as a red band from its decision to its
  clearing (or the end).

The comms strip shows the agent's link to the ground: out of range (grey), each report that
arrived on its first try (green), after retries (orange) or stored and sent when back in range
(purple), late reports (black), and messages the link dropped while in range (red: random or
burst loss; from the recording's per-link counters).

Inputs: the windows table (``studies.tables``), ``summary.json`` and the recording's series.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from swarm_fdir.scenario.faults import FAULTS, label_of
from swarm_fdir.studies import figures
from swarm_fdir.wire.telemetry import SIGNATURE_TESTS, WindowTest

TEST_LABELS: dict[WindowTest, str] = {
    WindowTest.POINTING: "pointing error / its threshold",
    WindowTest.VELOCITY: "velocity residual / its threshold",
    WindowTest.POSITION: "position residual / its threshold",
    WindowTest.SENSOR: "|log sensor ratio| / threshold",
    WindowTest.PSI: "psi ratio / its threshold",
    WindowTest.SHARE: "share check: claim / bound (proven above 1)",
    WindowTest.RANGE: "range floor / claimed range",
}
"""The label of each window test's ratio in the story rows."""


def story_test(test: WindowTest) -> tuple[str, str, str]:
    """``(statistic, threshold, label)`` of ``test``'s row: the windows-table columns whose
    ratio is drawn (the range test fires *below* its floor: floor / claim is above 1 then)."""
    if test is WindowTest.RANGE:
        return test.threshold_key, test.value, TEST_LABELS[test]
    return test.value, test.threshold_key, TEST_LABELS[test]


FIRED_TEST: dict[str, tuple[str, str, str]] = {
    kind.name: story_test(tests[0]) for kind in FAULTS if (tests := SIGNATURE_TESTS[kind.signature])
}
"""The test whose statistic raises an alarm of each type (the first of its signature's tests,
``wire.telemetry.SIGNATURE_TESTS``): (statistic, threshold, label)."""
EXTRA_TESTS: dict[str, tuple[tuple[str, str, str], ...]] = {
    kind.name: tuple(story_test(t) for t in tests[1:])
    for kind in FAULTS
    if len(tests := SIGNATURE_TESTS[kind.signature]) > 1
}
"""The further tests of an alarm type's signature, drawn when their statistic is in the windows
(a spurious report's share check proves one without a window statistic)."""
UNARMED_RGB = "0.6"
STRIP_COLOURS = {
    "first try": "#1a9850",
    "retried": "#fdae61",
    "stored": "#7b3294",
    "late": "k",
    "dropped": "#d62728",
}


def ratio(stat: Any, thr: Any, *, absolute: bool = False) -> float | None:
    """``stat / thr`` (None if either is missing, the threshold is not finite -- not armed --
    or not positive)."""
    if stat is None or thr is None:
        return None
    s, t = float(stat), float(thr)
    if not (math.isfinite(t) and t > 0 and math.isfinite(s)):
        return None
    return (abs(s) if absolute else s) / t


def unarmed_periods(rows: Sequence[dict]) -> list[tuple[float, float]]:
    """``(from_s, to_s)`` spans of consecutive windows whose ``tau`` is infinite (the metric
    test not armed), each from the window before (its evidence starts there) to its own."""
    spans: list[tuple[float, float]] = []
    prev_t = 0.0
    start: float | None = None
    for r in rows:
        tau = r.get("tau")
        unarmed = tau is None or not math.isfinite(float(tau))
        if unarmed and start is None:
            start = prev_t
        if not unarmed and start is not None:
            spans.append((start, prev_t))
            start = None
        prev_t = float(r["t_s"])
    if start is not None:
        spans.append((start, prev_t))
    return spans


def exceedance_runs(flags: Sequence[bool]) -> list[int]:
    """For each window, its position in the current run of exceedances (0: not exceeding)."""
    out, run = [], 0
    for f in flags:
        run = run + 1 if f else 0
        out.append(run)
    return out


def delivery_class(delay_s: float | None, status: str, latency_s: float, dt_s: float) -> str:
    """How a report reached the ground: ``first try`` (one tick plus the latency), ``retried``
    (within the report's retry round trips), ``stored`` (sent again on re-entering range, or
    later), or ``late``."""
    if status == "late":
        return "late"
    if delay_s is None:
        return "stored"
    first = latency_s + dt_s + 1e-9
    if delay_s <= first:
        return "first try"
    round_trip = 2.0 * (dt_s + latency_s)
    return "retried" if delay_s <= first + 4 * round_trip else "stored"


def in_range_drops(series: dict, agent: int) -> tuple[np.ndarray, np.ndarray]:
    """``(t_s, count)`` of the agent's messages to the ground dropped while its link was up
    (random or burst loss), from the recording's cumulative per-link counter."""
    key = f"/links/dropped/agent-{agent}_to_ground"
    if key not in series:
        return np.empty(0), np.empty(0)
    t, cum = (np.asarray(a, dtype=float) for a in series[key])
    inc = np.diff(np.concatenate([[0.0], cum]))
    up_key = f"/links/up/agent-{agent}--ground"
    if up_key in series:
        tu, up = (np.asarray(a, dtype=float) for a in series[up_key])
        idx = np.searchsorted(tu, t, side="right") - 1
        link_up = np.where(idx >= 0, up[np.clip(idx, 0, None)] >= 0.5, True)
        inc = np.where(link_up, inc, 0.0)
    keep = inc > 0
    return t[keep], inc[keep]


def _plot_row(
    ax, rows: list[dict], alarms: list[dict], persistence: int, end_s: float
) -> dict[str, Any]:
    """One agent's tests over their thresholds, the unarmed spans, exceedances, open alarms;
    returns what was drawn (``unarmed`` spans, each test's ``ratios`` and ``exceeding`` count)."""
    drawn: dict[str, Any] = {"unarmed": unarmed_periods(rows), "tests": {}}
    for lo, hi in unarmed_periods(rows):
        ax.axvspan(
            lo,
            hi,
            facecolor="none",
            edgecolor=UNARMED_RGB,
            hatch="///",
            lw=0,
            zorder=0,
            label="metric test not armed (tau infinite)",
        )
    for alarm in alarms:  # a bar along the top: the truth window's shading stays readable
        lo = float(alarm["t_s"])
        hi = float(alarm.get("cleared_t_s") or end_s)
        ax.hlines(
            0.97,
            lo,
            hi,
            color=figures.ALARM_RGB,
            lw=5,
            transform=ax.get_xaxis_transform(),
            label="alarm open",
        )
        if alarm.get("cleared_t_s") is not None:
            ax.axvline(hi, color="#1a9850", lw=1.5, label="alarm cleared")
    t = np.array([float(r["t_s"]) for r in rows])
    tests = [("H_m", "tau", "H_m / tau (metric test)", "0.25", False)]
    for kind in dict.fromkeys(str(a.get("type")) for a in alarms):
        if kind in FIRED_TEST:
            stat, thr, label = FIRED_TEST[kind]
            absolute = stat == WindowTest.SENSOR.value  # |log ratio|
            tests.append((stat, thr, label, figures.ALARM_RGB, absolute))
        for (stat, thr, label), colour in zip(
            EXTRA_TESTS.get(kind, ()), ("#7b3294", "#1b7837"), strict=False
        ):
            tests.append((stat, thr, label, colour, False))
    values: list[float] = []
    drawn_stats: set[str] = set()
    for stat, thr, label, colour, absolute in tests:
        if stat in drawn_stats:  # a test two of the alarms' types rest on: drawn once
            continue
        drawn_stats.add(stat)
        r = np.array(
            [
                np.nan
                if (x := ratio(row.get(stat), row.get(thr), absolute=absolute)) is None
                else x
                for row in rows
            ]
        )
        if not np.isfinite(r).any():
            continue
        shown = np.where(r > 0, r, np.nan)
        ax.plot(t, shown, ".-", ms=3, lw=0.9, color=colour, label=label)
        over = np.nan_to_num(r, nan=0.0) > 1.0
        if stat == "H_m":  # the metric exceeds only outside the visibility band as well
            band = np.array([ratio(row.get("band_metric"), row.get("tau")) or 0.0 for row in rows])
            over &= band > 1.0
        elif stat in {s for s, _, _ in FIRED_TEST.values()}:
            over &= np.array([stat_type_in(row, stat) for row in rows])
        runs = exceedance_runs(list(over))
        ax.plot(t[over], shown[over], "o", ms=6, color=colour, mfc=colour, mec="k", mew=0.6)
        counted = stat == "H_m" or stat in {s for s, _, _ in FIRED_TEST.values()}
        for ti, vi, k in zip(t[over], shown[over], np.array(runs)[over], strict=True):
            if counted and k < persistence:  # a proven share check needs no second window
                ax.annotate(
                    f"{k}/{persistence}",
                    (ti, vi),
                    xytext=(3, 4),
                    textcoords="offset points",
                    fontsize=7,
                    color=colour,
                )
        values += [float(v) for v in shown[np.isfinite(shown)]]
        drawn["tests"][label] = {"ratios": shown, "exceeding": int(over.sum())}
    ax.axhline(1.0, color="k", lw=1.0, ls="--", label="threshold (ratio 1)")
    ax.set_yscale("log")
    if values:
        lo, hi = min(values), max(values)
        ax.set_ylim(max(min(lo, 0.5) / 2.0, 1e-6), max(hi, 2.0) * 8.0)  # room for the bar
    return drawn


def stat_type_in(row: dict, stat: str) -> bool:
    """The window confirmed the type whose statistic ``stat`` is (its ``candidates``)."""
    kinds = [k for k, (s, _, _) in FIRED_TEST.items() if s == stat]
    return any(k in str(row.get("candidates") or "") for k in kinds)


def _plot_strip(ax, series: dict, summary: dict, rows: list[dict], agent: int) -> None:
    """The agent's link to the ground: out of range, each report's delivery, in-range drops."""
    end = float(summary.get("sim_time_s", 0.0))
    for lo, hi in figures.link_down_periods(series, agent, end):
        ax.axvspan(
            lo, hi, color=figures.DOWN_RGB, lw=0, zorder=0, label="out of the ground's range"
        )
    scen = summary.get("scenario_resolved") or {}
    latency = float((scen.get("comms") or {}).get("latency_s", 0.0))
    dt = float((scen.get("time") or {}).get("dt_s", 1.0))
    marks: dict[str, list[float]] = {}
    for r in rows:
        cls = delivery_class(r.get("delay_s"), str(r.get("status")), latency, dt)
        marks.setdefault(cls, []).append(float(r["t_s"]))
    for cls, ts in marks.items():
        ax.plot(
            ts,
            [0.65] * len(ts),
            "|",
            ms=7,
            mew=1.5,
            color=STRIP_COLOURS[cls],
            label=f"report: {cls}",
        )
    td, count = in_range_drops(series, agent)
    if td.size:
        ax.plot(
            td,
            [0.25] * td.size,
            "x",
            ms=4,
            color=STRIP_COLOURS["dropped"],
            label="dropped in range",
        )
    ax.set_ylim(0, 1)
    ax.set_yticks([])
    n_drop = int(count.sum()) if td.size else 0
    ax.text(
        1.005,
        0.5,
        f"{len(rows)} reports\n{n_drop} in-range drops",
        transform=ax.transAxes,
        fontsize=7,
        va="center",
    )


def plot_story(
    series: dict, summary: dict, windows: Sequence[dict], out: Path
) -> list[dict[str, Any]]:
    """Write the story figure (see the module docstring) to ``out``; returns what each agent's
    row drew (``_plot_row``: unarmed spans, each test's ratios and exceedances)."""
    plt = figures._plt()
    agents = summary["agents"]
    n = len(agents)
    persistence = int(
        ((summary.get("scenario_resolved") or {}).get("fdir") or {}).get("persistence", 1)
    )
    end = float(summary.get("sim_time_s", 0.0))
    ratios = [3, 1] * n
    fig, axes = plt.subplots(
        2 * n, 1, figsize=(11, 2.1 * n + 1.8), sharex=True, gridspec_kw={"height_ratios": ratios}
    )
    axes = np.atleast_1d(axes)
    drawn: list[dict[str, Any]] = []
    for i, agent in enumerate(agents):
        ax, strip = axes[2 * i], axes[2 * i + 1]
        rows = sorted((r for r in windows if r["agent"] == i), key=lambda r: r["t_s"])
        delivered = [r for r in rows if r.get("status") == "delivered"]
        for lo, hi, _ in figures.fault_windows(summary, i):
            ax.axvspan(
                lo, hi, color=figures.TRUTH_RGB, alpha=0.3, lw=0, zorder=0, label="fault (truth)"
            )
        drawn.append(_plot_row(ax, delivered, agent.get("alarms") or [], persistence, end))
        figures._mark_alarms(ax, summary, i, annotate=False)
        for alarm in agent.get("alarms") or []:
            text = f"ALARM {label_of(alarm['type'])} at {float(alarm['t_s']):.0f} s"
            figures.alarm_note(ax, text, float(alarm["t_s"]), y=0.88, dx=4, fontsize=8)
        ax.set_ylabel(
            f"agent-{i}",
            rotation=0,
            ha="right",
            va="center",
            fontweight="bold",
            color=figures.agent_rgb(i),
        )
        ax.text(
            1.005,
            0.5,
            f"truth: {agent.get('truth')}\nFDIR: {agent.get('status')}",
            transform=ax.transAxes,
            va="center",
            fontsize=8,
        )
        ax.grid(True, which="major", alpha=0.3)
        _plot_strip(strip, series, summary, rows, i)
    axes[-1].set_xlabel("sim time [s] (each window at its report's time)")
    axes[-1].set_xlim(0.0, end if end > 0 else None)
    fig.suptitle(
        "Why the ground decided: each test's statistic over its own threshold (log scale, "
        f"1 = threshold;\nan alarm needs {persistence} exceeding windows in a row), and under "
        "each agent its link to the ground",
        y=0.998,
        fontsize=10,
    )
    figures._unique_legend(
        fig,
        axes,
        loc="upper center",
        ncol=4,
        bbox_to_anchor=(0.5, 0.975),
        frameon=False,
        fontsize=8,
    )
    fig.tight_layout(rect=(0.0, 0.0, 0.91, 0.92))
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return drawn
