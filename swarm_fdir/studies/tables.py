"""A run's detector windows as a table: ``windows.csv`` (and ``windows.parquet``) in the run.

One row per report the ground received from an agent: the window the detector evaluated on it
(docs/fdir.md: the metric ``H_m`` against ``tau``, then each identification test's statistic
against its own threshold), when the report was made and when it arrived, and whether it was in
order (``delivered``: it closed a window) or ``late`` (older than the newest held: stored, no
window, docs/fdir.md "Lost, late and duplicated reports"). A threshold of ``inf`` is a test not
armed yet (it cannot fire); an empty ``H_m`` a window with no information expected.

Sources: the ground's part summary (``parts/ground.summary.json``: ``detector.trace`` and
``detector.window_features``) and ``events.jsonl`` (``report_received``, ``report_late``).
Read it with pandas: ``pandas.read_parquet(DIR / "windows.parquet")`` or ``read_csv``
(``examples/load_run.py``).
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Iterable
from pathlib import Path
from typing import Any

TESTS = (
    ("H_m", "tau"),
    ("pos_dev_m", "pos_thr_m"),
    ("vel_dev_mps", "vel_thr_mps"),
    ("sensor_log_ratio", "sensor_log_thr"),
    ("pointing_err_rad", "pointing_thr_rad"),
    ("psi_ratio", "psi_thr"),
    ("range_claim_m", "range_floor_m"),
    ("share_claim", "share_bound"),
)
"""Each test's (statistic, threshold) columns; the range test fires *below* its floor, the
share check (docs/fdir.md, "Identification") above its bound, proven in one window."""
COLUMNS = (
    "t_s",
    "agent",
    "seq",
    "status",
    "received_t_s",
    "delay_s",
    *(name for pair in TESTS for name in pair),
    "band_metric",
    "tau_paper",
    "dH",
    "dH_pred",
    "performance",
    "candidates",
)
"""The table's columns, in order (``t_s``: the report's time, the window's evidence time)."""
TABLE_NAME = "windows"


def _num(value: Any) -> float | None:
    """A number of a trace or feature (``"inf"`` strings, ``None`` kept as None)."""
    if value is None:
        return None
    try:
        return float(value)
    except (TypeError, ValueError):
        return None


def _sensor_log(features: dict[str, Any]) -> float | None:
    """``log`` of the sensor ratio, the statistic the sensor test compares (None if not valid)."""
    ratio = _num(features.get("sensor_ratio"))
    if not features.get("sensor_valid") or ratio is None or ratio <= 0:
        return None
    return math.log(ratio)


def _reports(events: Iterable[dict]) -> dict[tuple[int, int], dict]:
    """``(agent, report_t_ns) -> the first report_received / report_late event``."""
    out: dict[tuple[int, int], dict] = {}
    for ev in events:
        if ev.get("kind") in ("report_received", "report_late") and "report_t_ns" in ev:
            out.setdefault((int(ev["agent"]), int(ev["report_t_ns"])), ev)
    return out


def window_rows(detector: dict, events: Iterable[dict]) -> list[dict[str, Any]]:
    """The table's rows from the ground's ``detector`` part summary and the run's events,
    sorted by (report time, agent)."""
    reports = _reports(events)
    rows = []
    windowed: set[tuple[int, int]] = set()
    for agent_key, trace in (detector.get("trace") or {}).items():
        agent = int(agent_key)
        features = (detector.get("window_features") or {}).get(agent_key) or []
        for k, entry in enumerate(trace):
            t_s, metric, tau = float(entry[0]), _num(entry[1]), _num(entry[2])
            f = features[k] if k < len(features) else {}
            t_ns = round(t_s * 1e9)
            ev = reports.get((agent, t_ns), {})
            windowed.add((agent, t_ns))
            row = _row(t_s, agent, ev, "delivered")
            row |= {"H_m": metric, "tau": tau, "tau_paper": _num(entry[4])}
            row |= {
                "pos_dev_m": _num(f.get("pos_dev_m")),
                "pos_thr_m": _num(f.get("pos_thr_m")),
                "vel_dev_mps": _num(f.get("vel_dev_mps")),
                "vel_thr_mps": _num(f.get("vel_thr_mps")),
                "sensor_log_ratio": _sensor_log(f),
                "sensor_log_thr": _num(f.get("sensor_log_thr")),
                "pointing_err_rad": _num(f.get("pointing_err_rad")),
                "pointing_thr_rad": _num(f.get("pointing_thr_rad")),
                "psi_ratio": _num(f.get("psi_ratio")) if f.get("psi_valid") else None,
                "psi_thr": _num(f.get("psi_thr")),
                "range_claim_m": _num(f.get("range_claim_m")),
                "range_floor_m": _num(f.get("range_floor_m")),
                "share_claim": _num(f.get("share_claim")),
                "share_bound": _num(f.get("share_bound")),
                "band_metric": _num(f.get("band_metric")),
                "dH": _num(f.get("dH")),
                "dH_pred": _num(f.get("dH_pred")),
                "performance": f.get("performance"),
                "candidates": ";".join(f.get("candidates") or ()),
            }
            rows.append(row)
    for (agent, t_ns), ev in reports.items():
        if (agent, t_ns) not in windowed:  # late (or the first report: no window before it)
            status = "late" if ev.get("kind") == "report_late" else "no_window"
            rows.append(_row(t_ns / 1e9, agent, ev, status))
    rows.sort(key=lambda r: (r["t_s"], r["agent"], r["status"]))
    return rows


def _row(t_s: float, agent: int, ev: dict, status: str) -> dict[str, Any]:
    """A row with every column, the report's arrival filled in from its event."""
    row: dict[str, Any] = dict.fromkeys(COLUMNS)
    received = _num(ev.get("t_s"))
    row |= {"t_s": t_s, "agent": agent, "seq": ev.get("seq"), "status": status}
    row |= {"received_t_s": received, "delay_s": None if received is None else received - t_s}
    return row


def read_run_windows(run_dir: Path) -> list[dict[str, Any]]:
    """The rows of a run directory (``parts/ground.summary.json`` and ``events.jsonl``);
    ``ValueError`` naming the file when one is missing or unreadable."""
    run_dir = Path(run_dir)
    ground = run_dir / "parts" / "ground.summary.json"
    events_path = run_dir / "events.jsonl"
    try:
        detector = json.loads(ground.read_text()).get("detector") or {}
        events = [json.loads(line) for line in events_path.read_text().splitlines() if line]
    except (OSError, ValueError) as exc:
        raise ValueError(f"{run_dir}: cannot read the run's windows ({exc})") from None
    return window_rows(detector, events)


def write_windows(run_dir: Path, rows: list[dict[str, Any]] | None = None) -> list[Path]:
    """Write ``windows.csv`` (and ``windows.parquet`` with pyarrow) into ``run_dir``; the paths.

    CSV cells: empty for None, ``inf`` for an unarmed threshold."""
    run_dir = Path(run_dir)
    rows = read_run_windows(run_dir) if rows is None else rows
    csv_path = run_dir / f"{TABLE_NAME}.csv"
    tmp = csv_path.with_name(f".{csv_path.name}.tmp")
    with open(tmp, "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(COLUMNS))
        writer.writeheader()
        for row in rows:
            writer.writerow({k: "" if v is None else v for k, v in row.items()})
    tmp.replace(csv_path)
    written = [csv_path]
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:  # pragma: no cover - pyarrow is a dependency
        return written
    table = pa.Table.from_pylist(rows, schema=_schema(pa))
    pq_path = run_dir / f"{TABLE_NAME}.parquet"
    pq.write_table(table, pq_path.with_name(f".{pq_path.name}.tmp"))
    pq_path.with_name(f".{pq_path.name}.tmp").replace(pq_path)
    return [*written, pq_path]


def _schema(pa: Any) -> Any:
    """The parquet schema: numbers as float64 (nulls kept), ids as int64, text as strings."""
    text = {"status", "performance", "candidates"}
    ints = {"agent", "seq"}
    return pa.schema(
        [
            (c, pa.string() if c in text else pa.int64() if c in ints else pa.float64())
            for c in COLUMNS
        ]
    )
