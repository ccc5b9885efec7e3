"""Live viewing: ``fdir run --viewer URL`` streams to a gRPC server; ``fdir view --serve-web``."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import threading
import time
import urllib.request
import warnings
from pathlib import Path

import pytest

from swarm_fdir.app.viewer import ViewerError, recording_of, rerun_binary
from swarm_fdir.wire.bus import free_tcp_port
from tests.e2e_util import ROOT, SHORT, fdir

pytestmark = pytest.mark.slow


def _default_sigint() -> None:
    """A child's SIGINT back to its default action (``preexec_fn``): see :class:`_Served`."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


class _Served:
    """A ``python -X faulthandler -m swarm_fdir ...`` child whose stderr is read continuously.

    Read by a thread, not by the test between steps: a child that writes to a pipe nobody
    drains blocks once the pipe's 64 KiB are full (the SDK's and the server's warnings after
    Ctrl-C would do it), which is a hang of the test, not of the product. ``-X faulthandler``
    lets :meth:`stop` ask a child that does not exit for every thread's stack (SIGABRT), so a
    hang names where it waits."""

    def __init__(self, args: list[str]) -> None:
        self.proc = subprocess.Popen(
            [sys.executable, "-X", "faulthandler", "-m", "swarm_fdir", *args],
            cwd=ROOT,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
            # SIGINT's default action even when the test session was started with SIGINT
            # ignored (a background job: `make test &`, nohup), which a child inherits: Python
            # then installs no KeyboardInterrupt handler and Ctrl-C is ignored by design. This
            # was the "known defect" of 2026-12-24: every full `make test` that hung here had
            # been started in the background; the product exits in under a second
            preexec_fn=_default_sigint,
        )
        self.text = ""
        self._lock = threading.Lock()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.proc.stderr is not None
        for line in self.proc.stderr:
            with self._lock:
                self.text += line

    def wait_for(self, needle: str, timeout_s: float) -> bool:
        """Whether ``needle`` appeared on stderr within ``timeout_s`` (False once it exited)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            with self._lock:
                if needle in self.text:
                    return True
            if self.proc.poll() is not None:
                self._reader.join(5.0)
                return needle in self.text
            time.sleep(0.1)
        return False

    def stop(self) -> str:
        """Ctrl-C, then up to 60 s to exit (the clean exit is what is tested, not its speed: on a
        loaded 2-core CI machine the web server's shutdown once took more than 10 s). A child
        still running then dumps its threads' stacks (SIGABRT) and is killed with its rerun
        server; the dump is returned for the assertion message, "" after a clean exit."""
        self.proc.send_signal(signal.SIGINT)
        try:
            self.proc.wait(timeout=60)
        except subprocess.TimeoutExpired:
            children = _children(self.proc.pid)  # its rerun server (own session)
            self.proc.send_signal(signal.SIGABRT)  # faulthandler: every thread's stack
            with contextlib.suppress(subprocess.TimeoutExpired):
                self.proc.wait(timeout=10)
            self.proc.kill()
            self.proc.wait()
            for pid in children:  # an orphaned web server spun at 100 % CPU for a whole CI
                with contextlib.suppress(ProcessLookupError):
                    os.kill(pid, signal.SIGKILL)
            self._reader.join(5.0)
            return "did not exit within 60 s of Ctrl-C; its stacks:\n" + self.text[-6000:]
        self._reader.join(5.0)
        return ""


def _stop(proc: subprocess.Popen) -> None:
    """Ctrl-C, then kill after 60 s (a rerun server started by the test itself)."""
    proc.send_signal(signal.SIGINT)
    try:
        proc.wait(timeout=60)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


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
        preexec_fn=_default_sigint,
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


def test_view_serves_the_web_viewer_on_loopback(tmp_path) -> None:
    out = tmp_path / "run"
    proc = fdir("run", str(SHORT), "--out", str(out), "--quiet", "--in-process")
    assert proc.returncode == 0, proc.stderr[-2000:]
    web, grpc = free_tcp_port(), free_tcp_port()
    server = _Served(
        ["view", str(out), "--serve-web", "--web-port", str(web), "--grpc-port", str(grpc)]
    )
    url = f"http://127.0.0.1:{web}/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A{grpc}"
    hang = ""
    try:
        # The URL is printed once both the web and the gRPC ports are up. Wait for that line
        # before fetching and interrupting: a Ctrl-C while the server starts (the web port is
        # already up, the gRPC one not yet) stops it without a URL, by design.
        assert server.wait_for(url, 60), server.text[-2000:]
        with urllib.request.urlopen(f"http://127.0.0.1:{web}/", timeout=10) as resp:
            page = resp.read().decode("utf-8", "replace")
        assert "rerun" in page.lower()
    finally:
        hang = server.stop()
    assert not hang, hang
    assert server.proc.returncode == 0, server.text[-2000:]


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


def test_run_serve_web_streams_then_keeps_serving_until_ctrl_c(tmp_path) -> None:
    web, grpc = free_tcp_port(), free_tcp_port()
    out = tmp_path / "run"
    proc = _Served(
        ["run", str(SHORT), "--out", str(out), "--quiet", "--in-process", "--serve-web"]
        + ["--web-port", str(web), "--grpc-port", str(grpc)]
    )
    hang = ""
    try:
        assert proc.wait_for("still serving", 120), proc.text[-2000:]
        with urllib.request.urlopen(f"http://127.0.0.1:{web}/", timeout=5) as resp:
            assert resp.status == 200
        assert (out / "summary.json").exists() and (out / "recording.rrd").exists()
    finally:
        hang = proc.stop()
    assert not hang, hang
    assert proc.proc.returncode == 0, proc.text[-2000:]
