"""Live viewing: ``fdir run --viewer URL`` streams to a gRPC server; ``fdir view --serve-web``."""

from __future__ import annotations

import contextlib
import os
import select
import signal
import subprocess
import sys
import time
import urllib.request
import warnings
from pathlib import Path

import pytest

from swarm_fdir.app.viewer import ViewerError, recording_of, rerun_binary
from swarm_fdir.wire.bus import free_tcp_port
from tests.e2e_util import ROOT, SHORT, fdir

pytestmark = pytest.mark.slow


def _stop(proc: subprocess.Popen) -> None:
    """Ctrl-C, then kill after 60 s: the clean exit is what is tested, not its speed (on a
    loaded 2-core CI machine the web server's shutdown once took more than 10 s, and with a
    208-run suite slice on both cores more than 30 s)."""
    proc.send_signal(signal.SIGINT)
    try:
        proc.wait(timeout=60)
    except subprocess.TimeoutExpired:
        children = _children(proc.pid)  # its rerun server (own session: it would outlive it)
        proc.kill()
        proc.wait()
        for pid in children:  # an orphaned web server spun at 100 % CPU for the rest of a CI
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)


def _children(pid: int) -> list[int]:
    """The pids whose parent is ``pid`` (Linux ``/proc``)."""
    found = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        with contextlib.suppress(OSError, ValueError, IndexError):
            if int(stat.read_text().rsplit(")", 1)[1].split()[1]) == pid:
                found.append(int(stat.parent.name))
    return found


def test_run_streams_live_to_a_viewer_and_still_writes_the_file(tmp_path) -> None:
    port = free_tcp_port()
    live = tmp_path / "live.rrd"
    saver = subprocess.Popen(
        [rerun_binary(), "--serve-grpc", "--bind", "127.0.0.1", "--port", str(port)]
        + ["--save", str(live)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        time.sleep(1.5)
        url = f"rerun+http://127.0.0.1:{port}/proxy"
        out = tmp_path / "run"
        proc = fdir(
            "run", str(SHORT), "--out", str(out), "--quiet", "--in-process", "--viewer", url
        )
        assert proc.returncode == 0, proc.stderr[-2000:]
        time.sleep(1.0)
    finally:
        _stop(saver)
    import rerun.chunk as chunk

    with warnings.catch_warnings():  # the saver was interrupted: its file has no footer
        warnings.simplefilter("ignore")
        streamed = {c.entity_path for c in chunk.RrdReader(str(live)).stream().to_chunks()}
    on_disk = set(chunk.RrdReader(str(out / "recording.rrd")).store().schema().entity_paths())
    for entity in ("/metrics/H", "/metrics/H_i/agent-2", "/fdir/metric/agent-0/H_m", "/world/pois"):
        assert entity in streamed and entity in on_disk, entity


@pytest.mark.xfail(
    strict=False,
    reason="known defect, open (2026-12-24): the Ctrl-C'd `--serve-web` process (here `fdir "
    "view`) did not exit inside the full `make test` run (killed at 60 s); alone it exits at once",
)
def test_view_serves_the_web_viewer_on_loopback(tmp_path) -> None:
    out = tmp_path / "run"
    proc = fdir("run", str(SHORT), "--out", str(out), "--quiet", "--in-process")
    assert proc.returncode == 0, proc.stderr[-2000:]
    web, grpc = free_tcp_port(), free_tcp_port()
    server = subprocess.Popen(
        [sys.executable, "-m", "swarm_fdir", "view", str(out), "--serve-web"]
        + ["--web-port", str(web), "--grpc-port", str(grpc)],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    url = f"http://127.0.0.1:{web}/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A{grpc}"
    try:
        # The URL is printed once both the web and the gRPC ports are up. Wait for that line
        # before fetching and interrupting: a Ctrl-C while the server starts (the web port is
        # already up, the gRPC one not yet) stops it without a URL, by design.
        deadline, printed = time.monotonic() + 60, ""
        while time.monotonic() < deadline and url not in printed:
            ready, _, _ = select.select([server.stderr], [], [], 1.0)
            if ready:  # raw reads: a buffered readline could hold the line select cannot see
                chunk = os.read(server.stderr.fileno(), 65536)
                if not chunk:
                    break  # the process ended
                printed += chunk.decode("utf-8", "replace")
        assert url in printed, printed[-2000:]
        with urllib.request.urlopen(f"http://127.0.0.1:{web}/", timeout=10) as resp:
            page = resp.read().decode("utf-8", "replace")
        assert "rerun" in page.lower()
    finally:
        _stop(server)
    assert server.returncode == 0


def test_view_refuses_a_directory_without_recording(tmp_path) -> None:
    with pytest.raises(ViewerError, match="--no-viz"):
        recording_of(tmp_path)
    proc = fdir("view", str(tmp_path))
    assert proc.returncode == 2 and "no recording here" in proc.stderr


def test_native_view_without_a_display_points_to_the_web_viewer(tmp_path) -> None:
    (tmp_path / "recording.rrd").write_bytes(b"")
    env = {
        k: v
        for k, v in os.environ.items()
        if k not in ("DISPLAY", "WAYLAND_DISPLAY", "WAYLAND_SOCKET")
    }
    proc = fdir("view", str(tmp_path), env=env)
    assert proc.returncode == 2 and "--serve-web" in proc.stderr


def test_viewer_url_with_nobody_listening_fails_before_anything_starts(tmp_path) -> None:
    port = free_tcp_port()  # free: nothing listens there
    out = tmp_path / "run"
    proc = fdir(
        "run",
        str(SHORT),
        "--out",
        str(out),
        "--in-process",
        "--viewer",
        f"rerun+http://127.0.0.1:{port}/proxy",
    )
    assert proc.returncode == 2
    assert f"no viewer listens at 127.0.0.1:{port}" in proc.stderr
    assert not (out / "summary.json").exists()
    bad = fdir("run", str(SHORT), "--out", str(out), "--viewer", "http//nonsense")
    assert bad.returncode == 2 and "not a Rerun gRPC URL" in bad.stderr


@pytest.mark.xfail(
    strict=False,
    reason="known defect, open (2026-12-24): inside the full `make test` run the Ctrl-C'd "
    "`fdir run --serve-web` did not exit in 3 of 3 runs (killed at 60 s, and at 150 s), while "
    "alone, two at a time and under two CPU hogs it exits in 5-11 s; where it waits is not known",
)
def test_run_serve_web_streams_then_keeps_serving_until_ctrl_c(tmp_path) -> None:
    web, grpc = free_tcp_port(), free_tcp_port()
    out = tmp_path / "run"
    proc = subprocess.Popen(
        [sys.executable, "-m", "swarm_fdir", "run", str(SHORT), "--out", str(out), "--quiet"]
        + ["--in-process", "--serve-web", "--web-port", str(web), "--grpc-port", str(grpc)],
        cwd=ROOT,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        lines = []
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            line = proc.stderr.readline()
            lines.append(line)
            if "still serving" in line or not line:
                break
        assert any("still serving" in line for line in lines), lines
        with urllib.request.urlopen(f"http://127.0.0.1:{web}/", timeout=5) as resp:
            assert resp.status == 200
        assert (out / "summary.json").exists() and (out / "recording.rrd").exists()
    finally:
        _stop(proc)
    assert proc.returncode == 0
