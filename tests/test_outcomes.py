"""Issue 15 #3-#5: outputs that never touch what is not ours, a resource bound checked before
anything starts, and every child's death or stop a defined outcome (exit code, reason, no
traceback, no orphan)."""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from swarm_fdir.scenario import load_scenario
from tests.e2e_util import (
    ROOT,
    SHORT,
    fdir,
    read_run,
    run_processes,
    start_run,
    variant,
    wait_joined,
)

# ------------------------------------------------------------------------- outputs (#3)


def test_a_directory_that_is_not_ours_is_refused_and_left_untouched(tmp_path) -> None:
    out = tmp_path / "mine"
    (out / "parts").mkdir(parents=True)
    (out / "parts" / "thesis.tex").write_text("precious")
    (out / "summary.json").write_text("my own summary")
    proc = fdir("run", str(SHORT), "--out", str(out), "--in-process", "--no-viz", "--force")
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and "not a run of ours" in proc.stderr, proc.stderr
    assert (out / "parts" / "thesis.tex").read_text() == "precious"
    assert (out / "summary.json").read_text() == "my own summary"
    assert sorted(p.name for p in out.iterdir()) == ["parts", "summary.json"]


def test_a_previous_run_is_overwritten_only_with_force_and_only_our_parts(tmp_path) -> None:
    out = tmp_path / "run"
    first = fdir("run", str(SHORT), "--out", str(out), "--in-process", "--no-viz", "--quiet")
    assert first.returncode == 0, first.stderr[-2000:]
    (out / "report").mkdir()
    (out / "report" / "index.html").write_text("stale report of the first run")
    (out / "notes.txt").write_text("the user's notes beside the run")
    again = fdir("run", str(SHORT), "--out", str(out), "--in-process", "--no-viz")
    assert again.returncode == 2 and "--force" in again.stderr
    assert (out / "report" / "index.html").exists()
    forced = fdir("run", str(SHORT), "--out", str(out), "--in-process", "--no-viz", "--force")
    assert forced.returncode == 0, forced.stderr[-2000:]
    assert not (out / "report").exists()  # a stale report is not left beside new outputs
    assert (out / "notes.txt").read_text() == "the user's notes beside the run"
    _, summary = read_run(out)
    assert summary["complete"]


def test_a_parts_symlink_in_a_previous_run_is_a_one_line_refusal(tmp_path) -> None:
    out = tmp_path / "run"
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    (elsewhere / "keep").write_text("keep")
    out.mkdir()
    (out / ".fdir-run").write_text("{}")
    (out / "parts").symlink_to(elsewhere)
    proc = fdir("run", str(SHORT), "--out", str(out), "--in-process", "--no-viz", "--force")
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert "parts is a symlink" in proc.stderr and proc.stderr.count("\n") == 1
    assert (elsewhere / "keep").read_text() == "keep"


@pytest.fixture
def tiny_disk(tmp_path):
    """A 48 KiB tmpfs (root only): room for the start of a run, not for its outputs."""
    mnt = tmp_path / "disk"
    mnt.mkdir()
    mounted = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", "size=48k", "tmpfs", str(mnt)], capture_output=True
    )
    if mounted.returncode != 0:
        pytest.skip("cannot mount a tmpfs here (needs root)")
    try:
        yield mnt
    finally:
        subprocess.run(["umount", "-l", str(mnt)], check=False)


def test_a_full_disk_ends_with_exit_1_one_line_and_a_valid_summary(tiny_disk) -> None:
    out = tiny_disk / "run"
    proc = fdir("run", str(SHORT), "--out", str(out), "--quiet", "--no-viz")
    assert proc.returncode == 1, proc.stderr[-2000:]
    assert "Traceback" not in proc.stderr
    assert "No space left on device" in proc.stderr.strip().splitlines()[-1]
    summary = json.loads((out / "summary.json").read_text())  # valid JSON, possibly partial
    assert summary["complete"] is False and "No space left" in summary["reason"]
    assert summary["ticks"] == 300  # what it knows is kept
    assert not list(out.glob(".*.tmp"))


# ------------------------------------------------------------------------- resources (#4)


def test_ten_million_pois_are_refused_before_anything_starts(tmp_path) -> None:
    scn = variant(tmp_path, "huge", n_pois=10_000_000)
    out = tmp_path / "huge"
    t0 = time.monotonic()
    proc = fdir("run", str(scn), "--out", str(out), "--no-viz")
    assert proc.returncode == 2, proc.stderr[-2000:]
    line = proc.stderr.strip()
    assert "\n" not in line and line.startswith("fdir: target.n_pois = 10000000")
    assert not out.exists()  # nothing started, nothing written
    assert time.monotonic() - t0 < 60


def test_a_run_whose_epoch_bundle_exceeds_the_message_limit_is_refused(tmp_path) -> None:
    """Measured: 100,000 POIs with 5 agents made a 20 MB receive bundle, rejected as oversized
    by the ground: the lockstep stalled and the run aborted after the barrier timeout."""
    scn = variant(tmp_path, "big", n_pois=100_000)
    proc = fdir("run", str(scn), "--out", str(tmp_path / "big"), "--no-viz")
    assert proc.returncode == 2
    assert "target.n_pois = 100000" in proc.stderr and "16 MiB message limit" in proc.stderr


def test_the_estimate_covers_the_measured_peak_memory() -> None:
    """Measured peak RSS (MB) of the short scenario's processes at 20,000 and 100,000 POIs."""
    from swarm_fdir.wire.footprint import estimate, largest_message_bytes

    measured = {
        20_000: {"sim": 169, "agent": 169, "comms": 169, "ground": 181},
        100_000: {"sim": 171, "agent": 201, "comms": 235, "ground": 334},
    }
    base = load_scenario(SHORT)
    for m, peaks in measured.items():
        s = dataclasses.replace(base, target=dataclasses.replace(base.target, n_pois=m))
        fp = estimate(s)
        for node, mb in peaks.items():
            assert fp.of(node if node != "agent" else "agent-0") >= mb * 2**20, (m, node)
        assert fp.of("ground") < 4 * peaks["ground"] * 2**20  # and not absurdly above
    assert largest_message_bytes(base) < 2**20


# ------------------------------------------------------------------------- the launcher (#5)


def _finish(proc: subprocess.Popen, timeout: float) -> tuple[str, float]:
    t0 = time.monotonic()
    try:
        _, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        _, err = proc.communicate()
        raise AssertionError(f"fdir run still running after {timeout} s: {err[-2000:]}") from None
    return err, time.monotonic() - t0


def test_a_sigstopped_sim_ends_the_run_with_a_reason_not_a_hang(tmp_path) -> None:
    out = tmp_path / "stopped_sim"
    proc = start_run(out, "--no-viz", "--barrier-timeout", "2")
    try:
        sim = wait_joined(out, "sim")
        wait_joined(out, "ground")
        time.sleep(1.5)
        os.kill(sim, signal.SIGSTOP)
        err, took = _finish(proc, timeout=120)  # the silence limit: 2 s + 15 s, then stop all
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 1, err[-2000:]
    assert "Traceback" not in err
    assert took < 60, took
    assert not run_processes(out), "orphans left"
    _, summary = read_run(out)
    assert not summary["complete"] and "SIGSTOP" in summary["reason"], summary["reason"]
    assert "SIGSTOP" in err.strip().splitlines()[-1]


def test_a_sigkilled_sim_is_a_defined_outcome_without_traceback(tmp_path) -> None:
    out = tmp_path / "killed_sim"
    proc = start_run(out, "--no-viz")
    try:
        sim = wait_joined(out, "sim")
        wait_joined(out, "ground")
        time.sleep(2.0)
        os.kill(sim, signal.SIGKILL)
        err, _ = _finish(proc, timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 1, err[-2000:]
    assert "Traceback" not in err, err[-3000:]
    _, summary = read_run(out)
    assert not summary["complete"] and summary["ticks"] > 0  # how far the others got
    assert "SIGKILL" in summary["reason"], summary["reason"]
    assert "H n/a" in err and "INCOMPLETE" in err  # the headline, without the sim's part


def _children_serving(rrd: Path) -> list[int]:
    pids = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        with contextlib.suppress(OSError):
            args = Path(f"/proc/{entry}/cmdline").read_bytes().split(b"\0")
            stat = Path(f"/proc/{entry}/stat").read_text().rsplit(")", 1)[1].split()[0]
            if stat != "Z" and b"--serve-web" in args and str(rrd).encode() in args:
                pids.append(int(entry))
    return pids


def test_sigterm_to_fdir_view_stops_its_viewer_child(tmp_path) -> None:
    from swarm_fdir.wire.bus import free_tcp_port

    out = tmp_path / "run"
    made = fdir("run", str(SHORT), "--out", str(out), "--in-process", "--quiet")
    assert made.returncode == 0, made.stderr[-2000:]
    rrd = out / "recording.rrd"
    web, grpc = free_tcp_port(), free_tcp_port()
    cmd = [sys.executable, "-m", "swarm_fdir", "view", str(out), "--serve-web"]
    cmd += ["--web-port", str(web), "--grpc-port", str(grpc)]
    view = subprocess.Popen(cmd, cwd=ROOT, stderr=subprocess.PIPE, text=True)
    try:
        assert view.stderr is not None
        line = view.stderr.readline()
        assert "serving" in line, line
        assert _children_serving(rrd)
        view.send_signal(signal.SIGTERM)
        view.wait(timeout=30)
    finally:
        if view.poll() is None:
            view.kill()
    deadline = time.monotonic() + 10
    while _children_serving(rrd) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert not _children_serving(rrd), "fdir view left its rerun child running"


def test_the_memory_check_names_n_pois_and_the_estimate(monkeypatch) -> None:
    """The memory side of the check (the message limit passes: 5 agents, 50,000 POIs), against a
    machine with 1 GiB available (the whole run), then 256 MiB (the ground alone)."""
    from swarm_fdir.wire import shell
    from swarm_fdir.wire.shell import BadInput, check_resources

    base = load_scenario(SHORT)
    s = dataclasses.replace(base, target=dataclasses.replace(base.target, n_pois=50_000))
    monkeypatch.setattr(shell, "available_memory_bytes", lambda: 2**30)
    with pytest.raises(BadInput, match=r"^target.n_pois = 50000: the run \(8 processes\) needs"):
        check_resources(s)
    monkeypatch.setattr(shell, "available_memory_bytes", lambda: 2**28)
    with pytest.raises(BadInput, match=r"ground needs .* GiB available; use fewer POIs or agents$"):
        check_resources(s, nodes=["ground"])
    monkeypatch.setattr(shell, "available_memory_bytes", lambda: 64 * 2**30)
    check_resources(s)  # fits
