"""A campaign's aggregates: ``DIR/report/`` with PNG figures, ``index.html`` and the tables.

Everything is computed from the stored results (``DIR/runs/*/result.json``) with the scoring of
:mod:`swarm_fdir.app.campaign`, so a report can be rebuilt without re-running anything:

* ``headline.md``: per drop probability, the project's detector: detection rate, false alarms per
  orbit, median delay, identification accuracy;
* ``detectors.md``: the same per detector variant at threshold scale 1;
* ``roc.png``: detection rate vs false alarms per orbit over the threshold scales, per rule and
  drop probability (the project's full detector as a single operating point);
* ``detection_vs_drop.png``, ``delays.png`` (distributions), ``confusion_type.png`` and
  ``confusion_agent.png`` (truth vs identified), ``identification_vs_drop.png``;
* ``aggregates.json``: the numbers behind the figures.
"""

from __future__ import annotations

import html
import math
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from swarm_fdir.jsonfile import write_json_atomic
from swarm_fdir.scenario import FAULT_TYPES
from swarm_fdir.studies.campaign import Campaign, stored_results
from swarm_fdir.studies.scoring import aggregate, by_drop, outcome, quality_lines, roc

FIGURES = (
    ("detection_vs_drop.png", "Detection rate and false alarms vs drop probability (scale 1)"),
    ("roc.png", "ROC over the threshold scale (same runs, re-scored offline)"),
    ("delays.png", "Detection delay distributions (project's detector)"),
    ("identification_vs_drop.png", "Identification accuracy vs drop probability"),
    ("confusion_type.png", "Fault type: truth vs identified (project's detector)"),
    ("confusion_agent.png", "Faulty agent: truth vs first alarmed agent"),
)


MARKERS = ("o", "s", "^", "D", "v", "P")
DASHES = ("-", "--", ":", "-.")
BASELINES_HTML = (
    "<p><b>The detector variants.</b> <code>project</code> is the ground's detector as it ran: "
    "the metric test <i>and</i> the residual tests that type the fault (docs/fdir.md). The "
    "others are <b>baselines</b> re-scored offline on the same report windows' metric "
    "<code>H_m</code> only (no residual tests, so they cannot type a fault: '-' in the type "
    "column): <code>paper</code>, the paper's rule as written, <code>H_m &gt; tau_paper</code> "
    "with <code>tau_paper</code> the smallest non-zero deviation among the sampled pointings (a "
    "tiny threshold: it fires on healthy windows, so it reads many false alarms per orbit and, "
    "as an agent's first alarm then comes before the fault, often 0 % detection); "
    "<code>fixed</code>, <code>H_m &gt; 0.2</code>; <code>cusum</code>, a CUSUM of "
    "<code>H_m - 0.1</code> with limit 1 (both with the same persistence). A '-' is nothing to "
    "measure: no fault detected, so no delay. The ROC's <code>project: H test</code> panel is "
    "the metric test alone re-scored over the threshold scales; the star is the full detector "
    "as it ran.</p>"
)


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _fmt(x: float, spec: str) -> str:
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else format(x, spec)


def headline_lines(groups: Mapping[float, Sequence[Mapping[str, Any]]]) -> list[str]:
    """Markdown table: per drop probability, the project's detector's headline figures."""
    lines = [
        "| drop probability | runs | detection rate | false alarms / orbit | median delay "
        "[report intervals] | median delay [s] | identification accuracy |",
        "|---|---|---|---|---|---|---|",
    ]
    for drop, results in groups.items():
        a = aggregate(results)
        lines.append(
            f"| {drop:g} | {a['runs']} | {_fmt(a['detection_rate'], '.0%')} "
            f"({a['detected']}/{a['faulty_runs']}) | {_fmt(a['false_alarms_per_orbit'], '.2f')} | "
            f"{_fmt(a['median_delay_intervals'], '.1f')} | {_fmt(a['median_delay_s'], '.0f')} | "
            f"{_fmt(a['identification_accuracy'], '.0%')} |"
        )
    return lines


def confusion(results: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Truth vs identified: fault type (first alarm on the faulty agent) and agent.

    Type rows are the true types (``none`` for fault-free runs); columns are the identified type,
    ``unknown``, or ``no alarm`` (none on the faulty agent at or after the start; for
    ``none`` rows: the type of the earliest false alarm, if any). Agent rows are the true faulty agent (``none``); columns the agent of the
    earliest first alarm at or after the fault start (``no alarm``).
    """
    types = ["none", *FAULT_TYPES]
    cols = [*FAULT_TYPES, "unknown", "no alarm"]
    type_m = {t: dict.fromkeys(cols, 0) for t in types}
    agents: set[int] = set()
    agent_pairs: dict[tuple[str, str], int] = {}
    for r in results:
        if r.get("status") != "ok":
            continue
        o = outcome(r)
        fault = r["faults"][0] if r["faults"] else None
        truth = fault["type"] if fault else "none"
        if fault is None:
            alarms = [a for al in r["alarms"].values() for a in al]
            col = min(alarms, key=lambda a: a["t_s"])["type"] if alarms else "no alarm"
        else:
            col = o.identified if o.detected else "no alarm"
        type_m[truth][col if col in cols else "unknown"] += 1
        n = len(r["alarms"])
        agents.update(range(n))
        key = (
            str(fault["agent"]) if fault else "none",
            "no alarm" if o.first_agent is None else str(o.first_agent),
        )
        agent_pairs[key] = agent_pairs.get(key, 0) + 1
    agent_rows = ["none", *[str(a) for a in sorted(agents)]]
    agent_cols = [*[str(a) for a in sorted(agents)], "no alarm"]
    agent_m = {r: {c: agent_pairs.get((r, c), 0) for c in agent_cols} for r in agent_rows}
    return {"type": type_m, "type_columns": cols, "agent": agent_m, "agent_columns": agent_cols}


def _heatmap(
    plt,
    matrix: Mapping[str, Mapping[str, int]],
    cols: Sequence[str],
    title: str,
    xlabel: str,
    ylabel: str,
    path: Path,
) -> None:
    rows = [r for r in matrix if sum(matrix[r].values()) > 0] or list(matrix)
    # the columns that hold a count, and the truths present (their diagonal), in order
    cols = [c for c in cols if c in rows or any(matrix[r][c] for r in rows)] or list(cols)
    data = [[matrix[r][c] for c in cols] for r in rows]
    fig, ax = plt.subplots(figsize=(1.2 + 0.9 * len(cols), 1.2 + 0.5 * len(rows)))
    ax.imshow(data, cmap="Blues", aspect="auto")
    ax.set_xticks(range(len(cols)), cols, rotation=35, ha="right")
    ax.set_yticks(range(len(rows)), rows)
    for i, row in enumerate(data):
        for j, v in enumerate(row):
            if v:
                dark = v > 0.5 * max(max(r) for r in data)
                color = "white" if dark else "black"
                ax.text(j, i, str(v), ha="center", va="center", fontsize=9, color=color)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    _save(plt, fig, path)


def _figures(
    plt, campaign: Campaign, groups: Mapping[float, Sequence], results: Sequence, d: Path
) -> dict[str, Any]:
    """Write every figure of ``FIGURES`` to ``d``; returns the aggregates they plot."""
    agg: dict[str, Any] = {"per_drop": _detection_figure(plt, campaign, groups, d)}
    agg["roc"] = _roc_figure(plt, campaign, groups, d)
    _delays_figure(plt, groups, results, d)
    _identification_figure(plt, groups, d)
    agg["confusion"] = _confusion_figures(plt, results, d)
    return agg


def _detection_figure(
    plt, campaign: Campaign, groups: Mapping[float, Sequence], d: Path
) -> dict[str, Any]:
    """``detection_vs_drop.png``: detection rate and false alarms per detector and drop value.

    Returns each detector's aggregates per drop value (without the delay lists).
    """
    drops = list(groups)
    per_drop: dict[str, Any] = {}
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 4))
    one = len(drops) == 1  # one drop value: bars per detector, not lone dots on a one-value axis
    for k, name in enumerate(campaign.detectors):
        rows = [aggregate(groups[x], None if name == "project" else name) for x in drops]
        per_drop[name] = {
            str(x): {k: v for k, v in a.items() if k != "delays_intervals"}
            for x, a in zip(drops, rows, strict=True)
        }
        if one:
            for ax, value in (
                (ax1, rows[0]["detection_rate"]),
                (ax2, rows[0]["false_alarms_per_orbit"]),
            ):
                ax.bar(k, value, color=f"C{k}")
                ax.annotate(f"{value:.2f}", (k, value), ha="center", va="bottom", fontsize=8)
        else:  # each detector its own marker, dash and a small offset: equal curves stay visible
            style = {"marker": MARKERS[k % len(MARKERS)], "ls": DASHES[k % len(DASHES)]}
            shift = (k - (len(campaign.detectors) - 1) / 2) * 0.006 * (max(drops) - min(drops))
            xs = [x + shift for x in drops]
            ax1.plot(xs, [a["detection_rate"] for a in rows], label=name, ms=6, **style)
            ax2.plot(xs, [a["false_alarms_per_orbit"] for a in rows], label=name, ms=6, **style)
    if one:
        names = list(campaign.detectors)
        for ax in (ax1, ax2):
            ax.set_xticks(range(len(names)), names, rotation=30, ha="right")
            ax.set_xlabel(f"detector (drop probability {drops[0]:g})")
        ax1.set(ylabel="detection rate", ylim=(0, 1.12))
        ax2.set(ylabel="false alarms per orbit")
        ax2.set_ylim(0, max(1.0, ax2.get_ylim()[1] * 1.08))
    else:
        ax1.set(xlabel="drop probability", ylabel="detection rate", ylim=(-0.05, 1.05))
        ax2.set(xlabel="drop probability", ylabel="false alarms per orbit")
        ax1.legend(fontsize=8, loc="lower left")
        ax2.legend(fontsize=8, loc="upper left")
        ax2.set_ylim(bottom=0)
    for ax in (ax1, ax2):
        ax.grid(True, alpha=0.3)
    _save(plt, fig, d / "detection_vs_drop.png")
    return per_drop


def _roc_figure(
    plt, campaign: Campaign, groups: Mapping[float, Sequence], d: Path
) -> dict[str, Any]:
    """``roc.png``: one panel per rule (the project's first), a curve per drop value.

    Returns each rule's ROC points per drop value.
    """
    drops = list(groups)
    roc_rules = ["project", *(r for r in campaign.detectors if r != "project")]
    curves: dict[str, Any] = {}
    ncols = min(3, len(roc_rules))  # a grid that fits the page (the page scales images to fit)
    nrows = math.ceil(len(roc_rules) / ncols)
    fig, axes = plt.subplots(
        nrows, ncols, figsize=(3.6 * ncols, 3.3 * nrows), squeeze=False, sharey=True
    )
    several = len(campaign.threshold_scales) > 1
    for ax, rule in zip(axes.flat, roc_rules, strict=False):
        curves[rule] = {}
        for j, x in enumerate(drops):
            pts = roc(groups[x], rule, campaign.threshold_scales)
            curves[rule][str(x)] = pts
            # coinciding curves stay visible: each drop its marker, the first drawn widest
            ms = max(3.0, 9.0 - 1.5 * j)
            ax.plot(
                [p[1] for p in pts],
                [p[2] for p in pts],
                marker=MARKERS[j % len(MARKERS)],
                ls="-" if several else "none",
                lw=max(0.8, 3.0 - 0.5 * j),
                ms=ms,
                mfc="none",
                alpha=0.85,
                label=f"drop {x:g}",
            )
            if rule == "project":
                a = aggregate(groups[x])
                ax.plot([a["false_alarms_per_orbit"]], [a["detection_rate"]], "k*", ms=10)
        ax.set_title("project: H test" if rule == "project" else rule)
        xs = [p[1] for x in drops for p in curves[rule][str(x)]]
        hi = max([1.0, *[1.1 * v for v in xs if v == v]])  # a one-value axis still has a scale
        ax.set_xlim(-0.04 * hi, hi)
        ax.set(xlabel="false alarms per orbit", ylim=(-0.05, 1.05))
        ax.grid(True, alpha=0.3)
    for ax in axes.flat[len(roc_rules) :]:
        ax.set_visible(False)
    for row in axes:
        row[0].set_ylabel("detection rate")
    title = "* full detector" if several else "one threshold scale: operating points"
    axes[0][0].legend(fontsize=7, title=title, title_fontsize=7)
    _save(plt, fig, d / "roc.png")
    return curves


def _delays_figure(plt, groups: Mapping[float, Sequence], results: Sequence, d: Path) -> None:
    """``delays.png``: detection delays per drop value and per fault type."""
    drops = list(groups)
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 4))
    delays = [aggregate(groups[x])["delays_intervals"] for x in drops]
    if any(delays):
        ax1.boxplot([v or [math.nan] for v in delays], tick_labels=[f"{x:g}" for x in drops])
        _points(ax1, delays)
    ax1.set(xlabel="drop probability", ylabel="delay [report intervals]")
    by_type: dict[str, list[Any]] = {t: [] for t in FAULT_TYPES}
    for r in results:
        o = outcome(r) if r.get("status") == "ok" else None
        if o is not None and o.detected:
            by_type[r["faults"][0]["type"]].append(o.delay_s / r["report_interval_s"])
    present = [t for t in FAULT_TYPES if by_type[t]]
    if present:
        ax2.boxplot(
            [by_type[t] for t in present], tick_labels=[t.replace("_", "\n") for t in present]
        )
        _points(ax2, [by_type[t] for t in present])
    ax2.set(ylabel="delay [report intervals]")
    ax2.tick_params(axis="x", labelsize=7)
    for ax in (ax1, ax2):  # from 0: a spread of 0.2 intervals is not drawn as the whole axis
        top = max([1.0, *(v for vals in [*delays, *by_type.values()] for v in vals or [])])
        ax.set_ylim(0, top * 1.15)
        ax.grid(True, axis="y", alpha=0.3)
    fig.suptitle("Detection delays (each dot a detected fault; boxes: quartiles)", fontsize=10)
    _save(plt, fig, d / "delays.png")


def _points(ax, values: Sequence[Sequence[float] | None]) -> None:
    """Every value of each box as a dot (a box of two runs says little by itself)."""
    for k, vals in enumerate(values, start=1):
        if vals:
            n = len(vals)
            spread = [k + (0.3 * (j / (n - 1) - 0.5) if n > 1 else 0.0) for j in range(n)]
            ax.plot(spread, list(vals), ".", color="C1", ms=5, alpha=0.8, zorder=3)


def _identification_figure(plt, groups: Mapping[float, Sequence], d: Path) -> None:
    """``identification_vs_drop.png``: correct type among detected, overall and per fault type."""
    drops = list(groups)
    fig, ax = plt.subplots(figsize=(7, 4))
    series = {"all types": [aggregate(groups[x])["identification_accuracy"] for x in drops]}
    for t in FAULT_TYPES:
        acc = [
            aggregate([r for r in groups[x] if r["faults"] and r["faults"][0]["type"] == t])[
                "identification_accuracy"
            ]
            for x in drops
        ]
        if any(not math.isnan(a) for a in acc):
            series[t] = acc
    if len(drops) == 1:  # one drop value: bars per fault type
        names = list(series)
        ax.bar(range(len(names)), [v[0] for v in series.values()], color="0.4")
        ax.set_xticks(range(len(names)), names, rotation=30, ha="right")
        ax.set(xlabel=f"fault type (drop probability {drops[0]:g})")
    else:
        for name, acc in series.items():
            ax.plot(drops, acc, "ko-" if name == "all types" else ".--", label=name)
        ax.set(xlabel="drop probability")
        ax.legend(fontsize=7, loc="lower left")
    ax.set(ylabel="correct type among detected", ylim=(0, 1.05))
    ax.grid(True, alpha=0.3)
    _save(plt, fig, d / "identification_vs_drop.png")


def _confusion_figures(plt, results: Sequence, d: Path) -> dict[str, Any]:
    """``confusion_type.png`` and ``confusion_agent.png``; returns :func:`confusion`'s tables."""
    conf = confusion(results)
    _heatmap(
        plt,
        conf["type"],
        conf["type_columns"],
        "fault type",
        "identified",
        "truth",
        d / "confusion_type.png",
    )
    _heatmap(
        plt,
        conf["agent"],
        conf["agent_columns"],
        "faulty agent",
        "first alarm on agent",
        "truth",
        d / "confusion_agent.png",
    )
    return conf


def _save(plt, fig, path: Path) -> None:
    """Lay out ``fig``, write it to ``path`` (110 dpi) and close it."""
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _html_table(md: Sequence[str]) -> str:
    rows = [
        [c.strip() for c in line.strip("|").split("|")]
        for line in md
        if not line.startswith("|---")
    ]
    head = "".join(f"<th>{html.escape(c)}</th>" for c in rows[0])
    body = "".join(
        "<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in r) + "</tr>" for r in rows[1:]
    )
    return f"<table><tr>{head}</tr>{body}</table>"


def belief_error(r: Mapping[str, Any]) -> float | None:
    """``|H_ground - H| / H`` at the end of a run (the ground's belief error), or ``None``."""
    h, g = r.get("H_final"), r.get("H_ground_final")
    if not isinstance(h, float) or not isinstance(g, float) or h <= 0:
        return None
    return abs(g - h) / h


def belief_optimism(r: Mapping[str, Any]) -> float | None:
    """``max(0, (H - H_ground) / H)`` at the end: how much further along the ground believes the
    inspection is than it is (``app.outputs.belief_figures``), or ``None``."""
    h, g = r.get("H_final"), r.get("H_ground_final")
    if not isinstance(h, float) or not isinstance(g, float) or h <= 0:
        return None
    return max(0.0, (h - g) / h)


def fault_free_ground(
    results: Sequence[Mapping[str, Any]],
) -> dict[tuple[object, float], float]:
    """The fault-free runs' final ``H_ground`` by (seed, drop): with ``seeding = "common"`` and
    ``fault.type = "none"`` among the values, every faulty run's twin (recovery on and off give
    the same fault-free run, tested, so either one serves)."""
    out: dict[tuple[object, float], float] = {}
    for r in results:
        g = r.get("H_ground_final")
        if r.get("status") == "ok" and not r.get("faults") and isinstance(g, float) and g > 0:
            out.setdefault((r.get("seed"), float(r.get("drop_probability") or 0.0)), g)
    return out


def belief_vs_fault_free(
    r: Mapping[str, Any], free: Mapping[tuple[object, float], float]
) -> float | None:
    """``|H_ground - H_ground(no fault)| / H_ground(no fault)``: the ground's final belief against
    its own fault-free twin (same seed and drop), the fault's and the recovery's effect alone
    (the fault-free ground's lag behind the truth cancels; docs/fdir.md, "The ground's
    belief"), or ``None`` without a twin."""
    g = r.get("H_ground_final")
    g0 = free.get((r.get("seed"), float(r.get("drop_probability") or 0.0)))
    if not isinstance(g, float) or g0 is None:
        return None
    return abs(g - g0) / g0


def _time_to_complete(r: Mapping[str, Any], key: str = "time_to_complete_s") -> float | None:
    """The mission block's ``key`` (the truth's ``time_to_complete_s`` or the ground's
    ``time_to_complete_ground_s``), ``None`` if never or absent."""
    mission = r.get("mission")
    t = mission.get(key) if isinstance(mission, Mapping) else None
    return float(t) if isinstance(t, int | float) else None


def _mode(r: Mapping[str, Any]) -> str:
    """The first fault's mode (``scaled`` / ``consistent`` for a liar; ``""``: none known)."""
    modes = r.get("fault_modes") or []
    return str(modes[0]) if modes else ""


def recovery_pairs(
    results: Sequence[Mapping[str, Any]],
) -> dict[tuple[str, float], list[tuple[Mapping[str, Any], Mapping[str, Any]]]]:
    """Runs paired by everything but ``recovery.enabled`` (same seed, fault, drop: a campaign
    with ``seeding = "common"`` sweeping it), grouped by (fault type, drop): ``(off, on)``."""
    by_key: dict[str, dict[bool, Mapping[str, Any]]] = {}
    for r in results:
        if r.get("status") != "ok" or "recovery_enabled" not in r:
            continue
        fault = r["faults"][0] if r.get("faults") else {}
        key = repr((r.get("seed"), r.get("drop_probability"), sorted(fault.items()), _mode(r)))
        by_key.setdefault(key, {})[bool(r["recovery_enabled"])] = r
    out: dict[tuple[str, float], list[tuple[Mapping[str, Any], Mapping[str, Any]]]] = {}
    for pair in by_key.values():
        if True in pair and False in pair:
            off, on = pair[False], pair[True]
            fault = off["faults"][0]["type"] if off.get("faults") else "none"
            fault += f" ({_mode(off)})" if _mode(off) not in ("", "scaled") else ""
            out.setdefault((fault, float(off["drop_probability"])), []).append((off, on))
    return dict(sorted(out.items()))


def _median(xs: Sequence[float]) -> float:
    ys = sorted(xs)
    n = len(ys)
    return math.nan if n == 0 else (ys[n // 2] if n % 2 else 0.5 * (ys[n // 2 - 1] + ys[n // 2]))


def recovery_lines(results: Sequence[Mapping[str, Any]]) -> list[str]:
    """Markdown table of the paired differences, recovery off vs on, per fault type and drop:
    the medians, off and on, of the belief error against the truth, of the ground's optimism
    (:func:`belief_optimism`) and of the belief against the fault-free twin
    (:func:`belief_vs_fault_free`; "-" without ``fault.type = "none"`` runs), and the median of
    the paired ``T_off - T_on`` of ``time_to_complete_s`` and of ``time_to_complete_ground_s``
    (the ground's map at the level: what was delivered) when the runs have a mission block.
    Empty without pairs."""
    pairs = recovery_pairs(results)
    if not pairs:
        return []
    free = fault_free_ground(results)
    lines = [
        "| fault | drop | pairs | belief error off | on | optimism off | on "
        "| vs fault-free ground off | on | T_off - T_on [s] | ground's T_off - T_on [s] |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]

    def medians(figure: Callable[[Mapping[str, Any]], float | None], side: int) -> str:
        return _fmt(_median([e for p in runs if (e := figure(p[side])) is not None]), ".2%")

    def paired(key: str) -> str:
        dt = [
            a - b
            for o, n in runs
            if (a := _time_to_complete(o, key)) is not None
            and (b := _time_to_complete(n, key)) is not None
        ]
        return _fmt(_median(dt), ".0f")

    for (fault, drop), runs in pairs.items():
        cells = [
            medians(f, side)
            for f in (belief_error, belief_optimism, lambda r: belief_vs_fault_free(r, free))
            for side in (0, 1)
        ]
        lines.append(
            f"| {fault} | {drop:g} | {len(runs)} | {' | '.join(cells)} "
            f"| {paired('time_to_complete_s')} | {paired('time_to_complete_ground_s')} |"
        )
    return lines


def write_report(out: Path, campaign: Campaign) -> Path:
    """Write ``DIR/report/`` from the stored results; returns the path of ``index.html``."""
    d = Path(out) / "report"
    d.mkdir(parents=True, exist_ok=True)
    results = stored_results(Path(out), campaign)
    groups = by_drop(results)
    failed = [r for r in results if r.get("status") != "ok"]
    headline = headline_lines(groups)
    detectors = quality_lines(groups, campaign.detectors)
    recovery = recovery_lines(results)
    if recovery:
        (d / "recovery.md").write_text("\n".join(recovery) + "\n")
    (d / "headline.md").write_text("\n".join(headline) + "\n")
    (d / "detectors.md").write_text("\n".join(detectors) + "\n")
    agg = _figures(_pyplot(), campaign, groups, results, d) if groups else {}
    write_json_atomic(d / "aggregates.json", {"headline": headline, "detectors": detectors, **agg})
    wall = sum(r.get("wall_s") or 0.0 for r in results)
    parts = [
        f"<!doctype html><meta charset='utf-8'><title>campaign {html.escape(campaign.name)}</title>",
        "<style>body{font-family:sans-serif;max-width:1100px;margin:auto}img{max-width:100%}"
        "table{border-collapse:collapse}td,th{border:1px solid #bbb;padding:2px 6px}</style>",
        f"<h1>Campaign {html.escape(campaign.name)}</h1>",
        f"<p>{len(campaign.runs)} runs ({len(results) - len(failed)} ok, {len(failed)} failed, "
        f"{len(campaign.runs) - len(results)} missing); base {html.escape(str(campaign.base))}; "
        f"campaign seed {campaign.seed}, {campaign.seeds} seeds per grid point; "
        f"{wall:.0f} s of run wall time.</p>",
        "<h2>Headline (the project's detector)</h2>",
        _html_table(headline),
        "<p>Detection: the faulty agent's first alarm at or after the fault start. False alarm: a "
        "healthy agent's first alarm, or the faulty agent's before the start (at most one per "
        "agent and run). Delays in report intervals. Identification: the detected alarm's type "
        "is the injected one.</p>",
        "<h2>Detector variants (threshold scale 1)</h2>",
        _html_table(detectors),
        BASELINES_HTML,
    ]
    if recovery:
        parts += [
            "<h2>Recovery: paired runs, off vs on (same seeds)</h2>",
            _html_table(recovery),
            "<p>Belief error: |H_ground - H| / H at the end; optimism: max(0, (H - H_ground) / H); "
            "vs fault-free ground: |H_ground - H_ground(no fault)| / H_ground(no fault), the "
            "fault-free run of the same seed and drop (medians). T: the mission's "
            "time_to_complete_s (the truth's) and time_to_complete_ground_s (the ground's map "
            "at the level), the medians of the paired differences.</p>",
        ]
    if groups:
        for name, caption in FIGURES:
            parts.append(f"<h2>{html.escape(caption)}</h2><img src='{name}' alt='{name}'>")
    if failed:
        parts.append("<h2>Failed runs</h2><ul>")
        parts += [
            f"<li>{html.escape(r['key'])}: {html.escape(str(r.get('error')))}</li>" for r in failed
        ]
        parts.append("</ul>")
    (d / "index.html").write_text("\n".join(parts) + "\n")
    return d / "index.html"
