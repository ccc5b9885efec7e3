"""``fdir campaign``: grid and seeds, results table and report, resume, failures, bad files, and
the same results in-process, as processes on one router, and on a Dask cluster (loopback only)."""

from __future__ import annotations

import contextlib
import csv
import json
import math
import os
import tomllib
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from swarm_fdir.app.campaign import execute_run, prefix_groups, run_campaign
from swarm_fdir.scenario import STUDIED_FAULT_TYPES
from swarm_fdir.studies.campaign import CampaignError, load_campaign, to_toml
from swarm_fdir.studies.scoring import first_alarm, roc
from tests.e2e_util import ROOT, fdir

SMOKE = ROOT / "scenarios" / "campaigns" / "smoke.toml"
SHORT = ROOT / "scenarios" / "short.toml"
WALL = {"wall_s", "mode"}


def write_campaign(tmp: Path, name: str, body: str, base: Path = SHORT) -> Path:
    """A campaign file on ``base`` (absolute path) with ``body`` after ``base``."""
    path = tmp / f"{name}.toml"
    path.write_text(f'base = "{base}"\n{body}')
    return path


TWO_RUNS = """seed = 3
seeds = 1
[set]
"target.n_pois" = 100
[axes]
"fault.type" = ["pointing_actuator"]
"fault.agent" = [1]
"fault.start_s" = [120.0]
"comms.drop_probability" = [0.0, 0.2]
"""


def rows(out: Path) -> list[dict]:
    """``runs.parquet`` rows without wall-clock columns."""
    return [
        {k: v for k, v in r.items() if k not in WALL}
        for r in pq.read_table(out / "runs.parquet").to_pylist()
    ]


def results(out: Path) -> dict[str, dict]:
    """Every ``result.json`` by run key, without wall-clock fields."""
    return {
        p.parent.name: {k: v for k, v in json.loads(p.read_text()).items() if k not in WALL}
        for p in sorted((out / "runs").glob("*/result.json"))
    }


# ------------------------------------------------------------------------------- the file


COMMON = """seed = 42
seeds = 3
seeding = "common"
[set]
"target.n_pois" = 100
"time.duration_s" = 180.0
[axes]
"fault.type" = ["none", "pointing_actuator"]
"fault.agent" = [1]
"fault.start_s" = [120.0]
"comms.drop_probability" = [0.0, 0.3]
"""


def test_common_seeding_gives_every_grid_point_the_same_seeds(tmp_path):
    c = load_campaign(write_campaign(tmp_path, "common", COMMON))
    assert c.seeding == "common" and len(c.runs) == 4 * 3
    children = np.random.SeedSequence(42).spawn(3)
    per_index = [int(ch.generate_state(1, dtype=np.uint64)[0]) >> 1 for ch in children]
    assert [r.seed for r in c.runs] == per_index * 4
    assert len({r.key for r in c.runs}) == len(c.runs)  # the points still differ
    # the seeds of grid point 0 under the default seeding: SeedSequence children do not
    # depend on how many are spawned
    default = load_campaign(
        write_campaign(tmp_path, "dflt", COMMON.replace('seeding = "common"\n', ""))
    )
    assert default.seeding == "per_run"
    assert [r.seed for r in default.runs[:3]] == per_index
    assert len({r.seed for r in default.runs}) == len(default.runs)


def _paired_prefixes(tmp_path, text: str) -> tuple[list, list]:
    """Events before the fault (120 s) of the fault-free and the faulty run of seed index 1 at
    30 % drops, and the two runs' whole event lists."""
    from swarm_fdir.scenario import scenario_from_dict
    from tests.e2e_util import run_inprocess

    tmp_path.mkdir()
    c = load_campaign(write_campaign(tmp_path, "pair", text))
    pair = [
        next(
            r
            for r in c.runs
            if r.point["fault.type"] == kind
            and r.seed_index == 1
            and r.point["comms.drop_probability"] == 0.3
        )
        for kind in ("none", "pointing_actuator")
    ]
    runs = [run_inprocess(scenario_from_dict(r.scenario), tmp_path / r.key)[0] for r in pair]
    before = [[e for e in ev if e["t_ns"] < 120 * 10**9] for ev in runs]
    return before, runs


def test_common_seeding_pairs_runs_up_to_the_fault(tmp_path):
    """The fault-free run and the faulty run of one seed index are the same run until the
    fault starts (120 s): their difference is the fault's. With a seed per run they differ
    from the start."""
    before, runs = _paired_prefixes(tmp_path / "common", COMMON)
    assert before[0] and before[0] == before[1]
    assert runs[0] != runs[1]  # and then they part
    before, _ = _paired_prefixes(tmp_path / "per_run", COMMON.replace('"common"', '"per_run"'))
    assert before[0] != before[1]


def test_a_bad_seeding_is_refused_naming_the_key(tmp_path):
    with pytest.raises(CampaignError, match=r'seeding = .random.: must be "per_run"'):
        load_campaign(write_campaign(tmp_path, "bad", COMMON.replace('"common"', '"random"')))


def test_grid_order_and_seeds_from_seed_sequence(tmp_path):
    body = """seed = 42
seeds = 3
[axes]
"fault.type" = ["none", "nav_sensor"]
"fault.agent" = [1, 3]
"fault.start_s" = [60.0]
"comms.drop_probability" = [0.0, 0.3]
"""
    c = load_campaign(write_campaign(tmp_path, "grid", body))
    # none x {0, 0.3} once (fault.agent ignored), nav_sensor x 2 agents x 2 drops; 3 seeds each
    assert len(c.runs) == (2 + 4) * 3
    children = np.random.SeedSequence(42).spawn(len(c.runs))
    expected = [int(ch.generate_state(1, dtype=np.uint64)[0]) >> 1 for ch in children]
    assert [r.seed for r in c.runs] == expected
    assert [r.scenario["seed"] for r in c.runs] == expected
    assert [r.index for r in c.runs] == list(range(len(c.runs)))
    assert [r.seed_index for r in c.runs[:4]] == [0, 1, 2, 0]
    points = [
        (r.point["fault.type"], r.point["fault.agent"], r.point["comms.drop_probability"])
        for r in c.runs[::3]
    ]
    assert points == [
        ("none", None, 0.0),
        ("none", None, 0.3),
        ("nav_sensor", 1, 0.0),
        ("nav_sensor", 1, 0.3),
        ("nav_sensor", 3, 0.0),
        ("nav_sensor", 3, 0.3),
    ]
    assert c.runs[0].scenario.get("faults") == []
    fault = c.runs[-1].scenario["faults"][0]
    assert (fault["agent"], fault["type"], fault["start_s"]) == (3, "nav_sensor", 60.0)
    assert c.runs[-1].scenario["comms"]["drop_probability"] == 0.3
    assert len({r.key for r in c.runs}) == len(c.runs)
    # the same file gives the same runs
    assert [r.key for r in load_campaign(tmp_path / "grid.toml").runs] == [r.key for r in c.runs]


def test_shipped_campaigns_load():
    sweep = load_campaign(ROOT / "scenarios" / "campaigns" / "drop_sweep.toml")
    assert len(sweep.runs) == 7 * 5 * 10
    # common random numbers (issue 38): seed index s is one seed at every grid point
    assert sweep.seeding == "common" and len({r.seed for r in sweep.runs}) == 10
    assert len({r.key for r in sweep.runs}) == len(sweep.runs)
    by_index: dict[int, set[int]] = {}
    for i, r in enumerate(sweep.runs):
        by_index.setdefault(i % 10, set()).add(r.seed)
    assert all(len(seeds) == 1 for seeds in by_index.values())
    types = {r.point["fault.type"] for r in sweep.runs}
    assert types == {"none", *STUDIED_FAULT_TYPES}
    quick = load_campaign(ROOT / "scenarios" / "campaigns" / "drop_sweep_quick.toml")
    assert len(quick.runs) == 7 * 5 * 2
    assert len(load_campaign(SMOKE, seeds=2).runs) == 8


def test_toml_of_a_run_reads_back(tmp_path):
    body = 'seed = 1\nseeds = 1\n[axes]\n"comms.radius_m" = [150.0, inf]\n'
    c = load_campaign(write_campaign(tmp_path, "radius", body))  # checks every run's TOML
    assert c.runs[1].scenario["comms"]["radius_m"] == "inf"
    assert "radius_m = inf" in c.runs[1].toml
    doc = {"a": 1, "t": {"x": [1.0, 2.5, math.inf], "s": 'q"'}, "f": [{"k": 1}, {"k": 2}]}
    assert tomllib.loads(to_toml(doc)) == doc


@pytest.mark.parametrize(
    ("body", "needle"),
    [
        (
            'seed = 1\nseeds = 1\n[axes]\n"comms.drop_prob" = [0.1]\n',
            "comms.drop_prob: unknown key",
        ),
        (
            'seed = 1\nseeds = 1\n[axes]\n"comms.drop_probability" = [0.1, 1.5]\n',
            'axes."comms.drop_probability"',
        ),
        (
            'seed = 1\nseeds = 1\n[axes]\n"sensr.fov" = [1.0]\n',
            'axes."sensr.fov": not a scenario key',
        ),
        ("seed = 1\nseeds = 0\n", "seeds = 0: must be an integer in 1..100000"),
        ("seed = 1\nseeds = 1\nsweep = 3\n", "sweep: unknown key"),
        ('seed = 1\nseeds = 1\n[axes]\n"fault.type" = ["nav_sensor"]\n', "fault.agent: missing"),
    ],
)
def test_bad_campaign_exits_2_before_any_run(tmp_path, body, needle):
    path = write_campaign(tmp_path, "bad", body)
    proc = fdir("campaign", str(path), "--out", str(tmp_path / "out"), timeout=60)
    assert proc.returncode == 2, proc.stderr
    assert needle in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "out").exists()


def test_bad_base_path_names_the_key(tmp_path):
    path = write_campaign(tmp_path, "nobase", "seed = 1\nseeds = 1\n", base=tmp_path / "nope.toml")
    proc = fdir("campaign", str(path), "--out", str(tmp_path / "out"), timeout=60)
    assert proc.returncode == 2
    assert "base = " in proc.stderr and "relative to the campaign file or absolute" in proc.stderr


@pytest.mark.parametrize(
    ("options", "needle"),
    [
        (["--workers", "0"], "--workers 0: must be at least 1"),
        (["--cluster", "tcp://127.0.0.1:1", "--mode", "processes"], "--cluster: runs on a cluster"),
        (["--cluster", "127.0.0.1:1"], "give a Dask scheduler address"),
        (["--agents-per-process", "2"], "--agents-per-process 2: in-process runs have no agent"),
        (["--agents-per-process", "0", "--mode", "processes"], "give a whole number >= 1"),
    ],
)
def test_bad_options_exit_2(tmp_path, options, needle):
    proc = fdir("campaign", str(SMOKE), "--out", str(tmp_path / "out"), *options, timeout=60)
    assert proc.returncode == 2 and needle in proc.stderr, proc.stderr
    assert not (tmp_path / "out").exists()


# ------------------------------------------------------------------------------- running


@pytest.fixture(scope="module")
def smoke(tmp_path_factory):
    """The smoke campaign (4 runs) through the CLI, in-process on 2 workers, then again."""
    out = tmp_path_factory.mktemp("smoke")
    first = fdir("campaign", str(SMOKE), "--out", str(out), "--workers", "2", timeout=300)
    mtimes = {p: p.stat().st_mtime_ns for p in (out / "runs").glob("*/result.json")}
    table = rows(out)
    second = fdir("campaign", str(SMOKE), "--out", str(out), "--no-report", timeout=300)
    return out, first, second, mtimes, table


def test_campaign_writes_results_and_report(smoke):
    out, first, _, _, _ = smoke
    assert first.returncode == 0, first.stderr
    assert "ETA" in first.stderr
    table = pq.read_table(out / "runs.parquet").to_pylist()
    assert len(table) == 4
    with open(out / "runs.csv") as fh:
        assert len(list(csv.DictReader(fh))) == 4
    for col in (
        "comms.drop_probability",
        "fault.type",
        "seed",
        "detection_t_s",
        "identified_type",
        "false_alarms",
        "msgs_dropped_range",
        "msgs_dropped_random",
        "msgs_dropped_burst",
        "wall_s",
        "status",
        "error",
        "paper_false_alarms",
        "cusum_detected",
    ):
        assert col in table[0], col
    assert [r["status"] for r in table] == ["ok"] * 4
    faulty = [r for r in table if r["fault.type"] == "pointing_actuator"]
    assert all(r["detected"] and r["identified_type"] == "pointing_actuator" for r in faulty)
    assert all(r["detection_t_s"] > 120.0 for r in faulty)
    lossy = [r for r in table if r["comms.drop_probability"] == 0.2]
    assert all(r["msgs_dropped_random"] > 0 for r in lossy)
    assert all(r["msgs_dropped_random"] == 0 for r in table if r not in lossy)
    report = out / "report"
    for name in (
        "index.html",
        "headline.md",
        "roc.png",
        "delays.png",
        "confusion_type.png",
        "confusion_agent.png",
        "identification_vs_drop.png",
        "detection_vs_drop.png",
    ):
        assert (report / name).stat().st_size > 0, name
    assert "<img src='roc.png'" in (report / "index.html").read_text()
    agg = json.loads((report / "aggregates.json").read_text())
    assert len(agg["roc"]["fixed"]["0.0"]) == 11  # one point per default threshold scale


def test_rerun_does_no_work(smoke):
    out, _, second, mtimes, table = smoke
    assert second.returncode == 0, second.stderr
    assert "4 runs, 0 to run" in second.stderr
    assert {p: p.stat().st_mtime_ns for p in mtimes} == mtimes
    assert rows(out) == table


def test_failed_run_is_recorded_and_retried(tmp_path):
    campaign = load_campaign(write_campaign(tmp_path, "two", TWO_RUNS))
    bad_key = campaign.runs[0].key

    def flaky(job):
        if job["key"] == bad_key:
            raise RuntimeError("injected failure")
        return execute_run(job)

    out = tmp_path / "out"
    first = run_campaign(campaign, out, runner=flaky)
    assert [r["status"] for r in first] == ["failed", "ok"]
    assert "injected failure" in first[0]["error"]
    table = pq.read_table(out / "runs.parquet").to_pylist()
    assert [r["status"] for r in table] == ["failed", "ok"] and table[1]["detected"]
    calls = []

    def counting(job):
        calls.append(job["key"])
        return execute_run(job)

    again = run_campaign(campaign, out, runner=counting)
    assert calls == [bad_key]  # the finished run is skipped, the failed one retried
    assert [r["status"] for r in again] == ["ok", "ok"]


def test_offline_rules_and_threshold_scale():
    w = [(float(t), m, 0.5, 1.0, 0.05) for t, m in enumerate([0.1, 0.3, 0.3, 0.1, 0.9, 0.9])]
    assert first_alarm(w, "fixed", 2) == 2.0
    assert first_alarm(w, "fixed", 2, scale=2.0) == 5.0
    assert first_alarm(w, "fixed", 2, scale=5.0) is None
    assert first_alarm(w, "project", 2) == 5.0
    assert first_alarm(w, "paper", 2) == 1.0
    assert first_alarm(w, "cusum", 2) == 4.0  # S: 0, .2, .4, .4, 1.2 > 1 at t = 4
    unanchored = [(t, m, tau, 0.0, tp) for t, m, tau, _, tp in w]
    assert first_alarm(unanchored, "fixed", 1) is None
    assert (
        first_alarm([(0.0, None, 0.5, 1.0, 0.1), (1.0, math.inf, 0.5, 1.0, 0.1)], "fixed", 1) == 1.0
    )
    result = {
        "status": "ok",
        "faults": [{"agent": 0, "type": "nav_sensor", "start_s": 1.5, "magnitude": 10.0}],
        "alarms": {"0": [], "1": []},
        "trace": {"0": [list(x) for x in w], "1": [[0.0, 0.25, 0.5, 1.0, 0.05]] * 3},
        "persistence": 2,
        "orbits": 1.0,
        "report_interval_s": 1.0,
    }
    curve = roc([result], "fixed", [1.0, 2.0, 5.0])
    # scale 1: agent 0 alarms at t=2 (>= start: detected), agent 1 false-alarms; scale 2: no false
    assert curve == [(1.0, 1.0, 1.0), (2.0, 0.0, 1.0), (5.0, 0.0, 0.0)]


@pytest.mark.slow
@pytest.mark.gate
def test_in_process_equals_processes(tmp_path):
    path = write_campaign(tmp_path, "one", TWO_RUNS.replace("[0.0, 0.2]", "[0.2]"))
    a = fdir("campaign", str(path), "--out", str(tmp_path / "a"), "--no-report", timeout=120)
    b = fdir(
        "campaign",
        str(path),
        "--out",
        str(tmp_path / "b"),
        "--no-report",
        "--mode",
        "processes",
        timeout=300,
    )
    # and with the agents hosted 3 per process (``fdir run --agents-per-process``)
    c = fdir(
        "campaign",
        str(path),
        "--out",
        str(tmp_path / "c"),
        "--no-report",
        "--mode",
        "processes",
        "--agents-per-process",
        "3",
        timeout=300,
    )
    assert a.returncode == 0 and b.returncode == 0 and c.returncode == 0, (a.stderr, b.stderr)
    assert rows(tmp_path / "a") == rows(tmp_path / "b") == rows(tmp_path / "c")
    assert results(tmp_path / "a") == results(tmp_path / "b") == results(tmp_path / "c")
    (log,) = (tmp_path / "c" / "runs").glob("*/run/parts/logs")  # 2 agent hosts, not 5 agents
    assert sorted(p.name for p in log.glob("agents-*.log")) == ["agents-0-2.log", "agents-3-4.log"]
    row = rows(tmp_path / "b")[0]
    assert row["detected"] and row["msgs_dropped_random"] > 0
    assert "Traceback" not in b.stderr  # the router runs in a thread of the campaign process


@pytest.mark.slow
def test_dask_cluster_equals_local(tmp_path):
    distributed = pytest.importorskip("distributed")
    campaign = load_campaign(write_campaign(tmp_path, "two", TWO_RUNS))
    run_campaign(campaign, tmp_path / "local")
    with distributed.LocalCluster(
        n_workers=1,
        threads_per_worker=1,
        processes=True,
        host="127.0.0.1",
        dashboard_address=None,
    ) as cluster:
        assert cluster.scheduler_address.startswith("tcp://127.0.0.1:")
        run_campaign(campaign, tmp_path / "dask", cluster=cluster.scheduler_address)
    assert rows(tmp_path / "local") == rows(tmp_path / "dask")
    assert results(tmp_path / "local") == results(tmp_path / "dask")


SLOW_CAMPAIGN_SCRIPT = """
import os, sys, time
from pathlib import Path


def slow(job):
    Path(sys.argv[2], f"{os.getpid()}.pid").write_text(job["key"])
    time.sleep(300)
    return {}


if __name__ == "__main__":
    from swarm_fdir.app.campaign import run_campaign
    from swarm_fdir.studies.campaign import load_campaign

    run_campaign(load_campaign(Path(sys.argv[1])), Path(sys.argv[3]), workers=2, runner=slow)
"""


def _alive(pid: int) -> bool:
    """Whether ``pid`` runs (a zombie counts as gone)."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (FileNotFoundError, IndexError):
        return False
    return state != "Z"


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs Linux /proc")
@pytest.mark.parametrize("how", ["SIGTERM", "SIGKILL"])
def test_a_killed_campaign_leaves_no_worker_running(tmp_path, how):
    """SIGTERM unwinds the campaign like Ctrl-C and terminates the pool's workers; SIGKILL
    gives it no chance, and the workers' parent-death signal ends them: either way no run
    keeps a core busy after the campaign is gone (before: both workers ran on as orphans)."""
    import signal
    import subprocess
    import sys
    import time

    script = tmp_path / "slow_campaign.py"
    script.write_text(SLOW_CAMPAIGN_SCRIPT)
    pids = tmp_path / "pids"
    pids.mkdir()
    campaign = write_campaign(tmp_path, "two", TWO_RUNS)
    proc = subprocess.Popen(
        [sys.executable, str(script), str(campaign), str(pids), str(tmp_path / "out")],
        cwd=ROOT,
    )
    try:
        deadline = time.monotonic() + 60
        while len(list(pids.iterdir())) < 2 and time.monotonic() < deadline:
            time.sleep(0.1)
        workers = [int(p.stem) for p in pids.iterdir()]
        assert len(workers) == 2 and all(_alive(w) for w in workers)
        proc.send_signal(getattr(signal, how))
        proc.wait(timeout=30)
        deadline = time.monotonic() + 15
        while any(_alive(w) for w in workers) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not [w for w in workers if _alive(w)]
    finally:
        proc.kill()
        for p in pids.iterdir():
            with contextlib.suppress(ProcessLookupError, ValueError):
                os.kill(int(p.stem), signal.SIGKILL)


SHARED = COMMON.replace(
    '"fault.type" = ["none", "pointing_actuator"]',
    '"fault.type" = ["none", "pointing_actuator", "spurious_report", "nav_sensor"]',
).replace("seeds = 3", "seeds = 2")


def test_shared_prefixes_give_the_results_of_runs_from_tick_0(tmp_path):
    """With common seeding the runs of one seed index and drop probability differ only in
    their fault: a campaign runs their first 120 s once and forks (``execute_group``); every
    run's result equals the run's own from tick 0 (``--no-shared-prefix``), with 2 workers."""
    c = load_campaign(write_campaign(tmp_path, "shared", SHARED))
    groups = prefix_groups(c.runs)
    assert len(c.runs) == 4 * 2 * 2 and len(groups) == 2 * 2 and all(len(g) == 4 for g in groups)
    shared = run_campaign(c, tmp_path / "shared", workers=2)
    alone = run_campaign(c, tmp_path / "alone", workers=2, share_prefix=False)
    skip = WALL | {"shared_prefix_ticks", "shared_prefix_s"}
    assert [{k: v for k, v in r.items() if k not in skip} for r in shared] == [
        {k: v for k, v in r.items() if k not in skip} for r in alone
    ]
    assert all(r["status"] == "ok" and r["shared_prefix_ticks"] == 120 for r in shared)
    assert not any("shared_prefix_ticks" in r for r in alone)
    assert any(r["alarms"] for r in shared)  # the faults were found: the forks ran on
