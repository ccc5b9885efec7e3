"""Merge the part files every node wrote into a run's ``events.jsonl`` and ``summary.json``.

Events are merged by ``(t_ns, node rank, order within the node)`` with node rank sim, comms,
agents by id, ground -- deterministic whatever the process scheduling. Machine-dependent values
(wall clock, CPU time, peak memory) appear only in ``summary.json`` fields named ``wall_*``.
"""

from __future__ import annotations

import json
from pathlib import Path

from swarm_fdir.comms import keys
from swarm_fdir.comms.runtime import json_safe, write_json_atomic
from swarm_fdir.scenario import scenario_to_dict

WALL_FIELDS = ("wall_time_s", "wall_loop_s", "wall_process_cpu_s", "wall_process_max_rss_mb")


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
    with open(tmp, "w") as fh:
        for ev in events:
            fh.write(json.dumps(ev, sort_keys=True, allow_nan=False) + "\n")
    tmp.replace(out_dir / "events.jsonl")
    return events


def _part(out_dir: Path, node: str) -> dict | None:
    path = out_dir / "parts" / f"{node}.summary.json"
    return json.loads(path.read_text()) if path.exists() else None


def build_summary(
    out_dir: Path,
    scenario,
    run_id: str,
    *,
    wall_time_s: float,
    mode: str,
    process_errors: dict[str, str] | None = None,
    interrupted: bool = False,
) -> dict:
    """Compose ``summary.json`` from the part summaries (missing parts are reported, not fatal)."""
    n = scenario.agents.count
    sim = _part(out_dir, keys.SIM) or {}
    comms = _part(out_dir, keys.COMMS) or {}
    ground = _part(out_dir, keys.GROUND) or {}
    detector = ground.get("detector", {})
    alarms_by_agent = detector.get("alarms", {})
    agents = []
    for i in range(n):
        part = _part(out_dir, keys.agent_node(i)) or {}
        g: dict = next((a for a in ground.get("agents", []) if a["agent"] == i), {})
        alarms = alarms_by_agent.get(str(i), [])
        lost = str(i) in sim.get("lost", {})
        agents.append(
            {
                "id": i,
                "status": "lost" if lost else ("faulty" if alarms else "nominal"),
                "truth": sim.get("status", {}).get(str(i)),
                "reports_sent": part.get("reports_sent", 0),
                "reports_received": g.get("reports_received", 0),
                "report_duplicates": g.get("duplicates", 0),
                "report_gaps": g.get("gaps", 0),
                "report_late": g.get("late", 0),
                "h_i_final": part.get("h_i"),
                "alarms": alarms,
            }
        )
    totals = comms.get("totals", {})
    summary = {
        "scenario": scenario.name,
        "scenario_resolved": scenario_to_dict(scenario),
        "seed": scenario.seed,
        "run_id": run_id,
        "mode": mode,
        "sim_time_s": sim.get("sim_time_s", 0.0),
        "ticks": sim.get("ticks", 0),
        "wall_time_s": wall_time_s,
        "wall_loop_s": sim.get("loop_wall_s"),  # the sim's stepping loop (processes mode only)
        "complete": bool(sim) and not sim.get("aborted") and not interrupted,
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
        "rejected": {
            node: pt.get("rejected", {})
            for node in node_order(n)
            if (pt := _part(out_dir, node)) is not None
        },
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
    write_json_atomic(out_dir / "summary.json", summary)
    return json_safe(summary)


def comparable(summary: dict) -> dict:
    """A summary without wall-clock and run-identity fields (for determinism comparisons)."""
    return {k: v for k, v in summary.items() if k not in (*WALL_FIELDS, "run_id", "mode")}
