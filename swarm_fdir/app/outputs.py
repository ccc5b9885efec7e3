"""Merge the part files every node wrote into a run's ``events.jsonl`` and ``summary.json``.

Events are merged by ``(t_ns, node rank, order within the node)`` with node rank sim, comms,
agents by id, ground -- deterministic whatever the process scheduling. Machine-dependent values
(wall clock, CPU time, peak memory) appear only in ``summary.json`` fields named ``wall_*``.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import json
import math
import os
import shutil
from pathlib import Path
from typing import IO

from swarm_fdir.jsonfile import json_safe, write_json_atomic
from swarm_fdir.scenario import scenario_to_dict
from swarm_fdir.scenario.faults import Signature, of_signature
from swarm_fdir.wire import keys
from swarm_fdir.wire.shell import BadInput

WALL_FIELDS = ("wall_time_s", "wall_loop_s", "wall_process_cpu_s", "wall_process_max_rss_mb")

MARKER = ".fdir-run"
"""The file that makes a directory a run of ours (``fdir run`` writes it first)."""
OUR_FILES = (
    "events.jsonl",
    "summary.json",
    "recording.rrd",
    ".recording.rrd.tmp",
    ".events.jsonl.tmp",
    "windows.csv",  # the detector windows table (``studies.tables``)
    "windows.parquet",
    ".windows.csv.tmp",
    ".windows.parquet.tmp",
)
OUR_DIRS = ("parts", "report")
SUMMARY_RESERVE_BYTES = 8192
"""``summary.json`` is reserved at this size when a run starts (a placeholder): on a full disk the
final summary is then written over it, as small as needed, and is always valid JSON."""


LOCK = ".fdir-lock"
"""The lock file of a launch on an ``--out`` (``lock_out_dir``: one launch at a time)."""


def lock_out_dir(out: Path) -> IO[str] | None:
    """Take ``out``'s launch lock (an advisory ``flock`` held while the returned file is open;
    it holds the launcher's pid); :class:`BadInput` naming the holder's pid if another launch
    has it. None if ``out`` is not a directory (``prepare_out_dir`` refuses it). Taken before
    ``prepare_out_dir``: a second ``--force`` launch may not delete a running launch's parts."""
    if out.is_symlink() and not out.exists() or (out.exists() and not out.is_dir()):
        return None
    if out.is_dir() and not (out / MARKER).exists() and any(p.name != LOCK for p in out.iterdir()):
        return None  # not empty and not ours: prepare_out_dir refuses it; nothing is written there
    try:
        out.mkdir(parents=True, exist_ok=True)
        # never through a symlink: ``.fdir-lock -> ~/file`` would truncate that file
        fd = os.open(out / LOCK, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_CLOEXEC, 0o644)
        handle = os.fdopen(fd, "r+", encoding="utf-8")
    except OSError as exc:
        if (out / LOCK).is_symlink():
            raise BadInput(
                f"--out {out}: {LOCK} is a symlink, not ours; remove it yourself"
            ) from None
        raise BadInput(f"--out {out}: cannot write there ({exc.strerror or exc})") from None
    try:
        fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        handle.seek(0)
        holder = handle.read().strip() or "unknown"
        handle.close()
        raise BadInput(
            f"--out {out}: another launch (pid {holder}) is running on it; wait for it to end "
            "or give another directory"
        ) from None
    handle.seek(0)
    handle.truncate()
    handle.write(f"{os.getpid()}\n")
    handle.flush()
    return handle


def prepare_out_dir(out: Path, *, force: bool = False) -> None:
    """Make ``out`` ready for a run, touching nothing that is not ours; :class:`BadInput` else.

    An empty or missing directory is used as it is. A previous run of ours (``MARKER``) is
    overwritten only with ``force``: its ``parts/`` and ``report/`` and our output files are
    removed, nothing else. Anything else that is not empty is refused. Then the marker and a
    placeholder ``summary.json`` (``SUMMARY_RESERVE_BYTES``) are written.
    """
    if out.is_symlink() and not out.exists():
        raise BadInput(f"--out {out}: a dangling symlink; give a directory")
    if out.exists() and not out.is_dir():
        raise BadInput(f"--out {out}: not a directory")
    entries = sorted(p.name for p in out.iterdir() if p.name != LOCK) if out.is_dir() else []
    if entries:
        if MARKER not in entries:
            shown = ", ".join(entries[:3]) + (", ..." if len(entries) > 3 else "")
            raise BadInput(
                f"--out {out}: not empty and not a run of ours ({shown}); "
                "give a new or empty directory"
            )
        if not force:
            raise BadInput(f"--out {out}: holds a previous run; add --force to overwrite it")
        for name in (*OUR_DIRS, *OUR_FILES):
            path = out / name
            if path.is_symlink():
                raise BadInput(f"--out {out}: {name} is a symlink, not ours; remove it yourself")
            if name in OUR_DIRS and path.exists() and not path.is_dir():
                raise BadInput(f"--out {out}: {name} is not a directory; remove it yourself")
            if name in OUR_FILES and path.is_dir():
                raise BadInput(f"--out {out}: {name} is a directory; remove it yourself")
        for name in OUR_DIRS:
            if (out / name).is_dir():
                shutil.rmtree(out / name)
        for name in OUR_FILES:
            (out / name).unlink(missing_ok=True)
    try:
        mark_run_dir(out)
        _write_reserved(out / "summary.json", _placeholder())
    except OSError as exc:
        raise BadInput(f"--out {out}: cannot write there ({exc.strerror or exc})") from None


def mark_run_dir(out: Path) -> None:
    """Make ``out`` (created if needed) a run directory of ours (``MARKER``)."""
    out.mkdir(parents=True, exist_ok=True)
    write_json_atomic(out / MARKER, {"fdir": "run directory", "summary": "summary.json"})


def _placeholder() -> dict:
    return {"complete": False, "reason": "the run has not finished (or its launcher died)"}


def _write_reserved(path: Path, obj: dict) -> None:
    """Write ``obj`` as JSON padded with spaces to ``SUMMARY_RESERVE_BYTES`` (atomically)."""
    text = json.dumps(json_safe(obj), sort_keys=True, allow_nan=False)
    tmp = path.with_name(f".{path.name}.tmp")
    try:
        with open(tmp, "w") as fh:
            fh.write(text.ljust(SUMMARY_RESERVE_BYTES - 1) + "\n")
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    finally:
        with contextlib.suppress(OSError):
            tmp.unlink()


def _overwrite_in_place(path: Path, obj: dict) -> None:
    """Write small JSON over the reserved file's blocks (needs no free space), padded."""
    text = json.dumps(json_safe(obj), sort_keys=True, allow_nan=False)
    size = path.stat().st_size if path.exists() else 0
    if len(text) + 1 > size:
        raise OSError(errno.ENOSPC, "no room for the summary")
    with open(path, "r+") as fh:
        fh.write(text.ljust(size - 1) + "\n")
        fh.flush()
        os.fsync(fh.fileno())


def minimal_summary(summary: dict, reason: str) -> dict:
    """The fields of ``summary`` that matter, small (for a full disk)."""
    keep = ("scenario", "seed", "run_id", "mode", "sim_time_s", "ticks", "interrupted", "aborted")
    out = {k: summary.get(k) for k in keep}
    out |= {"complete": False, "reason": reason, "global": summary.get("global", {})}
    out["process_errors"] = {k: str(v)[:200] for k, v in summary.get("process_errors", {}).items()}
    return out


def write_summary(out_dir: Path, summary: dict) -> str | None:
    """Write ``summary.json``: in full, else (disk full) as small as needed over the reserved
    placeholder. Returns None, or the one-line reason the full summary could not be written."""
    try:
        write_json_atomic(out_dir / "summary.json", summary, first="tampered")
        return None
    except OSError as exc:
        reason = f"cannot write {out_dir / 'summary.json'}: {exc.strerror or exc}"
    small = minimal_summary(summary, reason)
    with contextlib.suppress(OSError):
        write_json_atomic(out_dir / "summary.json", small)
        return reason
    for obj in (small, {"complete": False, "reason": reason[:1000]}):
        with contextlib.suppress(OSError):
            _overwrite_in_place(out_dir / "summary.json", obj)
            return reason
    return reason


def write_windows_table(out_dir: Path) -> str | None:
    """Write the run's detector windows table (``windows.csv``, ``windows.parquet``:
    ``studies.tables``) from its parts and events; None, or why it could not be written (a run
    whose ground left no part summary has no table; that is not an error of the run)."""
    from swarm_fdir.studies.tables import write_windows

    if not (out_dir / "parts" / f"{keys.GROUND}.summary.json").is_file():
        return None
    try:
        write_windows(out_dir)
    except (OSError, ValueError) as exc:
        return f"cannot write the windows table in {out_dir}: {exc}"
    return None


def node_order(n_agents: int) -> list[str]:
    """Canonical node order."""
    return [keys.SIM, keys.COMMS, *[keys.agent_node(i) for i in range(n_agents)], keys.GROUND]


def merge_events(out_dir: Path, n_agents: int) -> list[dict]:
    """Read every part's events and write the merged, sorted ``events.jsonl``."""
    rows = []
    for rank, node in enumerate(node_order(n_agents)):
        path = out_dir / "parts" / f"{node}.events.jsonl"
        if not path.exists():
            continue
        for index, line in enumerate(path.read_text().splitlines()):
            if line.strip():
                try:
                    rows.append((json.loads(line), rank, index))
                except json.JSONDecodeError:
                    continue  # a process killed mid-line leaves a partial last line
    rows.sort(key=lambda r: (r[0]["t_ns"], r[1], r[2]))
    events = [r[0] for r in rows]
    tmp = out_dir / ".events.jsonl.tmp"
    try:
        with open(tmp, "w") as fh:
            for ev in events:
                fh.write(json.dumps(ev, sort_keys=True, allow_nan=False) + "\n")
        tmp.replace(out_dir / "events.jsonl")
    finally:
        with contextlib.suppress(OSError):
            tmp.unlink()  # only left if the write failed (a full disk): never half a file
    return events


def agent_status(alarms: list[dict], *, lost: bool, recovered: bool) -> str:
    """An agent's ``status`` in ``summary.json``: ``lost`` (the sim lost it), ``faulty`` (an
    alarm still open), ``recovered`` (every alarm cleared, one after the ground's correction,
    e.g. a navigation bias uplinked and the telemetry healthy again) or ``nominal``."""
    if lost:
        return "lost"
    if any("cleared_t_s" not in a for a in alarms):
        return "faulty"
    return "recovered" if recovered else "nominal"


def _part(out_dir: Path, node: str) -> dict | None:
    path = out_dir / "parts" / f"{node}.summary.json"
    try:
        part = json.loads(path.read_text()) if path.exists() else None
    except (OSError, ValueError):
        return None  # unreadable: reported as missing
    return part if isinstance(part, dict) else None


def build_summary(
    out_dir: Path,
    scenario,
    run_id: str,
    *,
    wall_time_s: float,
    mode: str,
    process_errors: dict[str, str] | None = None,
    interrupted: bool = False,
    write: bool = True,
) -> dict:
    """Compose ``summary.json`` from the part summaries (missing parts are reported, not fatal)."""
    n = scenario.agents.count
    sim = _part(out_dir, keys.SIM) or {}
    comms = _part(out_dir, keys.COMMS) or {}
    ground = _part(out_dir, keys.GROUND) or {}
    detector = ground.get("detector", {})
    alarms_by_agent = detector.get("alarms", {})
    recovered = {  # the ground's "recovered" actions: an alarm cleared after its correction
        a.get("agent")
        for a in (ground.get("recovery") or {}).get("actions") or []
        if isinstance(a, dict) and a.get("action") == "recovered"
    }
    agents = []
    for i in range(n):
        part = _part(out_dir, keys.agent_node(i)) or {}
        g: dict = next((a for a in ground.get("agents", []) if a["agent"] == i), {})
        alarms = alarms_by_agent.get(str(i), [])
        lost = str(i) in sim.get("lost", {})
        agents.append(
            {
                "id": i,
                # an alarm that cleared sets the status back ("recovered" when it cleared after
                # the ground's correction); "ever_flagged" keeps the history
                "status": agent_status(alarms, lost=lost, recovered=i in recovered),
                "ever_flagged": bool(alarms),
                "truth": sim.get("status", {}).get(str(i)),
                "reports_sent": part.get("reports_sent", 0),
                "reports_received": g.get("reports_received", 0),
                "report_duplicates": g.get("duplicates", 0),
                "report_gaps": g.get("gaps", 0),
                "report_late": g.get("late", 0),
                "h_i_final": part.get("h_i"),
                # the ground's count of its refused messages (absent: none, as in a clean run)
                **({"refused_messages": g["refused_messages"]} if "refused_messages" in g else {}),
                "alarms": alarms,
            }
        )
    totals = comms.get("totals", {})
    parts = {node: pt for node in node_order(n) if (pt := _part(out_dir, node)) is not None}
    ticks = sim.get("ticks")
    if ticks is None:  # the sim died before writing its part: how far the others got
        ticks = max((pt.get("ticks", 0) for pt in parts.values()), default=0)
    complete = bool(sim) and not sim.get("aborted") and not interrupted
    complete = complete and "outputs" not in (process_errors or {})  # e.g. a full disk
    summary = {
        "scenario": scenario.name,
        "scenario_resolved": scenario_to_dict(scenario),
        "seed": scenario.seed,
        "run_id": run_id,
        "mode": mode,
        "sim_time_s": sim.get("sim_time_s", min(ticks, scenario.time.n_ticks) * scenario.time.dt_s),
        "ticks": ticks,
        "wall_time_s": wall_time_s,
        "wall_loop_s": sim.get("loop_wall_s"),  # the sim's stepping loop (processes mode only)
        "complete": complete,
        "reason": None if complete else _reason(sim, interrupted, process_errors or {}),
        "interrupted": interrupted,
        "aborted": sim.get("aborted"),
        "faults_injected": sim.get("faults_injected", []),
        "poi_check": sim.get("poi_check"),  # POIs no camera position can see (target mesh)
        "agents": agents,
        "comms": {
            name: totals.get(name, 0)
            for name in (
                "sent",
                "delivered",
                "dropped_range",
                "dropped_random",
                "dropped_burst",
                "in_flight",
            )
        },
        "comms_per_link": comms.get("per_link", {}),
        "global": {
            "H_final": sim.get("H_final"),
            "H_ground_final": ground.get("h_ground_final"),
            "H_nom_final": detector.get("H_nom_final"),
            "alarm_t_s": detector.get("global_alarm_t_s"),
        },
        "mission": mission_block(sim, ground, scenario),
        "rejected": {
            node: pt.get("rejected", {})
            for node in node_order(n)
            if (pt := _part(out_dir, node)) is not None
        },
        **_rejected_from(out_dir, n),
        "process_errors": process_errors or {},
        "wall_process_cpu_s": {
            node: pt["cpu_s"]
            for node in node_order(n)
            if (pt := _part(out_dir, node)) is not None and "cpu_s" in pt
        },
        "wall_process_max_rss_mb": {
            node: pt["max_rss_mb"]
            for node in node_order(n)
            if (pt := _part(out_dir, node)) is not None and "max_rss_mb" in pt
        },
    }
    if "recovery" in ground:  # [recovery] enabled: the actions and their delivery delays
        summary["recovery"] = {
            **ground["recovery"],
            "belief_error": summary["mission"]["belief_error"],
        }
        escapes = [  # the passivated agents' own escape burns (their parts; none: no key)
            row
            for i in range(n)
            for row in (_part(out_dir, keys.agent_node(i)) or {}).get("escapes", [])
            if isinstance(row, dict)
        ]
        if escapes:
            summary["recovery"]["escapes"] = sorted(escapes, key=lambda r: (r["t_ns"], r["agent"]))
    refusals = out_dir / "parts" / "router.refusals.json"
    if refusals.exists():  # a secured run's router: refused connections, access-control denials
        with contextlib.suppress(OSError, ValueError):
            summary["refused"] = json.loads(refusals.read_text())
    explained = explained_refusals(summary.get("rejected_from") or {}, agents)
    if explained:
        summary["refused_explained"] = explained
    tampered = tampering(summary["rejected"], summary.get("refused"), explained)
    if tampered:  # first in the file: a run that was attacked says so before its results
        summary = {"tampered": tampered, **summary}
    if write:
        reason = write_summary(out_dir, summary)
        if reason is not None:
            summary["complete"] = False
            summary["write_error"] = reason
    return json_safe(summary)


def _rejected_from(out_dir: Path, n: int) -> dict:
    """``{"rejected_from": {node: {sender: {reason: count}}}}`` of the nodes that refused a
    message whose sender they know (``CoreOutputs.reject_from``); empty in a clean run, so its
    summary has no such key."""
    per_node = {
        node: pt["rejected_from"]
        for node in node_order(n)
        if (pt := _part(out_dir, node)) is not None and pt.get("rejected_from")
    }
    return {"rejected_from": per_node} if per_node else {}


def explained_refusals(rejected_from: dict[str, dict[str, dict[str, int]]], agents: list) -> dict:
    """The refusals the ground's own verdict explains: every message refused from an agent that
    the ground identified with the fault whose signature is refused messages (the registry's
    ``Signature.REFUSED``: ``invalid_messages``, a corrupted onboard computer) --
    ``{sender: {"type": ..., "refused_messages": n}}``. Only the FDIR's identification counts,
    never the truth's list of faults; a sender is whoever the refusing node saw send (in plain
    mode the name a message claims: an attacker who forges that agent's messages is then
    counted as it, which the ground's alarm on it already says)."""
    refused_type = of_signature(Signature.REFUSED).name
    identified = {
        f"agent-{a['id']}": refused_type
        for a in agents
        if any(al.get("type") == refused_type for al in a.get("alarms") or [])
    }
    out: dict = {}
    for counts in rejected_from.values():
        for sender, reasons in counts.items():
            if sender in identified:
                row = out.setdefault(sender, {"type": identified[sender], "refused_messages": 0})
                row["refused_messages"] += sum(reasons.values())
    return dict(sorted(out.items()))


def tampering(
    rejected: dict[str, dict[str, int]], refused: dict | None, explained: dict | None = None
) -> dict:
    """What says a run was tampered with (empty: nothing): messages our own nodes never send --
    conflicting copies of a slot (a forgery that may have been used), every other refusal by
    reason, and a secured router's refusals. A clean run refuses nothing. Refusals the ground's
    identification explains (``explained``: :func:`explained_refusals`) are a fault's, not an
    attack's: a run whose every refusal is explained, with no conflict and no router refusal,
    is not tampered with; otherwise the verdict says how many were explained."""
    by_reason: dict[str, int] = {}
    for counts in rejected.values():
        for reason, n in counts.items():
            by_reason[reason] = by_reason.get(reason, 0) + n
    n_explained = sum(row["refused_messages"] for row in (explained or {}).values())
    out: dict = {}
    if by_reason and sum(by_reason.values()) > n_explained:
        out["conflicts"] = by_reason.get("conflict", 0)
        out["refused_messages"] = sum(by_reason.values())
        out["by_reason"] = dict(sorted(by_reason.items()))
        if n_explained:
            out["explained_by_fdir"] = n_explained
    denied = (refused or {}).get("acl_denied") or {}
    tls = (refused or {}).get("tls_refused") or 0
    if denied or tls:
        out["router_refusals"] = {"denied_peers": sorted(denied), "tls_refused": tls}
    return out


def belief_figures(h_truth: object, h_ground: object) -> tuple[float | None, float | None]:
    """The ground's final belief against the truth: ``(belief_error, belief_optimism)``.

    ``belief_error = |H_ground - H| / H`` (issue 34's figure, both signs) and ``belief_optimism =
    max(0, (H - H_ground) / H)``: how much further along the ground believes the inspection is
    than it is, the error an FDIR system must keep small (docs/fdir.md, "The ground's belief").
    A fault-free ground lags the truth (its map holds only the shares delivered: ``H_ground >=``
    the agents' own complete map), so its error is mostly pessimism and its optimism is zero but
    for the cameras' calibration error (an agent books ``dt / sigma_reported``, a few per cent
    off the truth's ``dt / sigma``, either sign). ``(None, None)`` without both figures."""
    if not (isinstance(h_truth, float | int) and isinstance(h_ground, float | int)) or h_truth <= 0:
        return None, None
    return abs(h_ground - h_truth) / h_truth, max(0.0, (h_truth - h_ground) / h_truth)


def violations_after_alarm(mission: dict, ground: dict) -> int:
    """The truth's safe-set violations that started once the ground had raised an alarm on one
    of the agents in it: what recovery could act on (a fault that drives its agent into the
    keep-out before it is detected is the detection's delay, not a recovery's failure; the
    total stays ``safe_set_violations``)."""
    alarms = (ground.get("detector") or {}).get("alarms") or {}
    first = {
        int(agent): min(float(a.get("t_s", math.inf)) for a in rows)
        for agent, rows in alarms.items()
        if rows
    }
    return sum(
        1
        for t_s, _, agents in mission.get("violation_starts") or []
        if any(first.get(int(a), math.inf) <= float(t_s) for a in agents)
    )


def mission_block(sim: dict, ground: dict, scenario) -> dict:
    """The summary's ``mission`` block (docs/planning.md, "Outputs"): the true and believed
    final H, the belief error and optimism (:func:`belief_figures`), the completion time, fuel,
    the safe set in the truth."""
    m = sim.get("mission") or {}
    h_truth, h_ground = sim.get("H_final"), ground.get("h_ground_final")
    belief, optimism = belief_figures(h_truth, h_ground)
    dv = m.get("delta_v_mps") or [0.0] * scenario.agents.count
    return {
        "pros": scenario.planning.pros,
        "time_to_complete_s": m.get("time_to_complete_s"),
        # the ground's map at the level (ground.core.GroundCompletion): what was delivered
        "time_to_complete_ground_s": ground.get("time_to_complete_ground_s"),
        "completion_h": m.get("completion_h"),
        "h_final_truth": h_truth,
        "h_final_ground": h_ground,
        "belief_error": belief,
        "belief_optimism": optimism,
        "delta_v_total_mps": m.get("delta_v_total_mps", 0.0),
        "min_separation_m": m.get("min_separation_m"),
        "min_target_distance_m": m.get("min_target_distance_m"),
        "keep_out_m": m.get("keep_out_m"),
        "separation_bound_m": m.get("separation_bound_m"),
        "safe_set_violations": m.get("safe_set_violations", 0),
        **(
            {"safe_set_violations_after_alarm": violations_after_alarm(m, ground)}
            if "violation_starts" in m
            else {}
        ),
        "agents": [{"id": i, "delta_v_mps": v} for i, v in enumerate(dv)],
        "commands": ground.get("commands"),
        # ``[planning] station_keeping_s``: the corrections and their fuel (per agent, total)
        **({"station_keeping": ground["station_keeping"]} if "station_keeping" in ground else {}),
    }


def _reason(sim: dict, interrupted: bool, errors: dict[str, str]) -> str:
    """One line: why a run is not complete."""
    if interrupted:
        return "interrupted"
    if "launcher" in errors:  # the launcher ended the run (a stopped or hung sim)
        return errors["launcher"]
    if sim.get("aborted"):
        return f"aborted: {sim['aborted']}"
    if keys.SIM in errors:
        return f"sim: {errors[keys.SIM]}"
    if errors:
        node, text = sorted(errors.items())[0]
        return f"{node}: {text}"
    return "the sim left no summary (it died)"


def comparable(summary: dict) -> dict:
    """A summary without wall-clock and run-identity fields (for determinism comparisons)."""
    # refused: the router's; tampered: a verdict on the inputs (from ``rejected``), not a result
    skip = (*WALL_FIELDS, "run_id", "mode", "refused", "tampered")
    return {k: v for k, v in summary.items() if k not in skip}


INPUT_VERDICTS = ("rejected", "rejected_from", "refused_explained")
"""Summary fields that count the inputs a run refused, not what it computed: a run attacked
with messages its nodes refuse has the clean run's results but these."""


def comparable_results(summary: dict) -> dict:
    """:func:`comparable` without the refused inputs (:data:`INPUT_VERDICTS`): what an attacked
    or lossy-transport run must share with the clean one."""
    return {k: v for k, v in comparable(summary).items() if k not in INPUT_VERDICTS}
