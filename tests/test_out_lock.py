"""Issue 35 #7: one launch per ``--out`` at a time, and a tampered run says so.

Before: two launches with ``--force`` on one ``--out`` both finished "complete" while the second
deleted the first's parts mid-run; message conflicts from a forged frame were counted but
neither the headline nor the top of ``summary.json`` said the run was tampered with.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time

from swarm_fdir.app.cli import main
from swarm_fdir.app.launcher import headline
from swarm_fdir.app.outputs import LOCK, lock_out_dir
from tests.e2e_util import SHORT
from tests.test_hostile import attacked_run, next_tick_race, scenario  # noqa: F401


def test_a_second_launch_on_a_locked_out_is_refused_with_the_first_pid(capsys, tmp_path) -> None:
    out = tmp_path / "out"
    lock = lock_out_dir(out)
    assert lock is not None
    try:
        argv = ["run", "--in-process", "--no-viz", "--quiet", "--force", "--out", str(out)]
        rc = main([*argv, str(SHORT)])
        err = capsys.readouterr().err.strip().splitlines()
        assert rc == 2
        assert err == [
            f"fdir: --out {out}: another launch (pid {os.getpid()}) is running on it; wait for "
            "it to end or give another directory"
        ]
        assert sorted(p.name for p in out.iterdir()) == [LOCK]  # nothing of the first touched
    finally:
        lock.close()
    rc = main([*argv, str(SHORT)])  # released: the next launch runs, and leaves it usable
    capsys.readouterr()
    assert rc == 0 and lock_out_dir(out) is not None


def test_two_real_launches_on_one_out(tmp_path) -> None:
    """A real first launch holds the lock for its whole run; the second, with --force, is
    refused naming the first's pid and the first completes with its outputs intact."""
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "swarm_fdir", "run", "--in-process", "--no-viz", "--quiet"]
    cmd += ["--realtime-factor", "15"]  # 300 s of sim in about 20 s: the second comes mid-run
    cmd += ["--force", "--out", str(out), str(SHORT)]
    first = subprocess.Popen(cmd, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 30
        held = False
        while not held and time.monotonic() < deadline:
            text = (out / LOCK).read_text() if (out / LOCK).exists() else ""
            held = text.strip() == str(first.pid)
            time.sleep(0.05)
        assert held, "the first launch never took the lock"
        second = subprocess.run(cmd, stderr=subprocess.PIPE, text=True, timeout=60)
        # refused naming the first's pid: the lock was held when the second tried (whether the
        # first is still running once the second's start-up is over depends on the machine's
        # load: a loaded CI saw it finish first, which is no failure of the lock)
        assert second.returncode == 2, second.stderr
        assert f"another launch (pid {first.pid})" in second.stderr
        assert first.wait(timeout=60) == 0
    finally:
        if first.poll() is None:
            first.kill()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["complete"] and "tampered" not in summary


def test_a_tampered_run_says_so_first(scenario, tmp_path) -> None:  # noqa: F811
    _, summary = attacked_run(scenario, tmp_path, next_tick_race)
    on_disk = json.loads((tmp_path / "summary.json").read_text())
    assert next(iter(on_disk)) == "tampered"
    assert on_disk["tampered"]["conflicts"] >= 1
    line = headline(summary)
    assert "TAMPERED: " in line and "message conflicts" in line


def test_a_clean_summary_has_no_tampered_key(scenario, tmp_path) -> None:  # noqa: F811
    _, summary = attacked_run(scenario, tmp_path)
    assert "tampered" not in summary and "TAMPERED" not in headline(summary)


def test_a_symlinked_lock_file_is_refused_and_its_target_untouched(capsys, tmp_path) -> None:
    """An attack of our own: ``--out/.fdir-lock`` a symlink to a file of the user's; opening it
    for the pid would truncate that file. Refused, the target unchanged."""
    out = tmp_path / "out"
    out.mkdir()
    precious = tmp_path / "precious.txt"
    precious.write_text("keep me\n")
    (out / LOCK).symlink_to(precious)
    rc = main(["run", "--in-process", "--no-viz", "--quiet", "--out", str(out), str(SHORT)])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and err == [
        f"fdir: --out {out}: {LOCK} is a symlink, not ours; remove it yourself"
    ]
    assert precious.read_text() == "keep me\n"
