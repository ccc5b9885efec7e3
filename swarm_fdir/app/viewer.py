"""Viewing runs: the Rerun viewer binary, a local web-viewer server, and ``fdir view``.

Everything binds to 127.0.0.1. The ``rerun_cli`` package's binary is started directly (its
``bin/rerun`` wrapper does not forward signals), so stopping the server really stops it.
"""

from __future__ import annotations

import importlib.util
import os
import shutil
import signal
import sys
import threading
import urllib.parse
from dataclasses import dataclass
from pathlib import Path

from swarm_fdir.app.process import ManagedProcess, ProcessStartError
from swarm_fdir.wire.viz import ViewerError, check_viewer  # noqa: F401 - re-exported

DEFAULT_GRPC_PORT = 9877
DEFAULT_WEB_PORT = 9090
START_TIMEOUT_S = 15.0


def rerun_binary() -> str:
    """Path of the Rerun viewer/CLI binary shipped with ``rerun-sdk``."""
    spec = importlib.util.find_spec("rerun_cli")
    if spec is not None and spec.origin:
        candidate = Path(spec.origin).parent / "rerun"
        if candidate.exists():
            return str(candidate)
    found = shutil.which("rerun") or str(Path(sys.executable).parent / "rerun")
    if not Path(found).exists():
        raise ViewerError("the Rerun viewer is not installed: pip install 'rerun-sdk>=0.41,<0.42'")
    return found


def grpc_url(port: int) -> str:
    """The gRPC proxy URL loggers stream to."""
    return f"rerun+http://127.0.0.1:{port}/proxy"


def web_url(web_port: int, grpc_port: int) -> str:
    """The browser URL of the web viewer, pointed at the gRPC proxy (software WebGL works)."""
    return f"http://127.0.0.1:{web_port}/?url={urllib.parse.quote(grpc_url(grpc_port), safe='')}"


@dataclass
class WebServer:
    """A running ``rerun --serve-web`` (gRPC proxy + web viewer) on loopback."""

    proc: ManagedProcess
    grpc_port: int
    web_port: int

    @property
    def grpc_url(self) -> str:
        """Where nodes stream to."""
        return grpc_url(self.grpc_port)

    @property
    def web_url(self) -> str:
        """What to open in a browser."""
        return web_url(self.web_port, self.grpc_port)

    def stop(self) -> None:
        """Stop the server (terminate, kill after 5 s)."""
        self.proc.stop(grace_s=5.0)


def start_web_server(
    grpc_port: int = DEFAULT_GRPC_PORT,
    web_port: int = DEFAULT_WEB_PORT,
    recording: Path | None = None,
) -> WebServer:
    """Start the web viewer and gRPC proxy on 127.0.0.1 (optionally preloaded with a file)."""
    cmd = [
        rerun_binary(),
        "--serve-web",
        "--bind",
        "127.0.0.1",
        "--port",
        str(grpc_port),
        "--web-viewer-port",
        str(web_port),
    ]
    if recording is not None:
        cmd.append(str(recording))
    server = WebServer(ManagedProcess("rerun --serve-web", cmd), grpc_port, web_port)
    try:
        server.proc.wait_port(web_port, START_TIMEOUT_S)
        server.proc.wait_port(grpc_port, START_TIMEOUT_S)
    except ProcessStartError as exc:
        server.stop()
        raise ViewerError(str(exc)) from None
    except BaseException:  # Ctrl-C or SIGTERM while it starts: never leave it behind
        server.stop()
        raise
    return server


def serve_until_interrupted(server: WebServer) -> None:
    """Block until Ctrl-C (or the server exits), then stop the server."""
    try:
        server.proc.wait()
    except KeyboardInterrupt:
        pass
    finally:
        server.stop()


def recording_of(path: Path) -> Path:
    """``DIR/recording.rrd`` for a run directory, or the ``.rrd`` file itself."""
    path = Path(path)
    rrd = path / "recording.rrd" if path.is_dir() else path
    if not rrd.is_file() or rrd.suffix != ".rrd":
        raise ViewerError(
            f"{path}: no recording here (expected a run directory with recording.rrd, or an .rrd "
            "file; runs made with --no-viz have none)"
        )
    return rrd


def _sigterm_as_interrupt(signum, frame) -> None:
    raise KeyboardInterrupt


def view(path: Path, *, serve_web: bool, grpc_port: int, web_port: int) -> int:
    """``fdir view``: open a run's recording in the native viewer, or serve it to a browser.

    SIGTERM is handled like Ctrl-C: the viewer child is stopped (terminate, then kill), never
    orphaned; returns 130 then."""
    rrd = recording_of(path)
    if not serve_web and not any(
        os.environ.get(v) for v in ("DISPLAY", "WAYLAND_DISPLAY", "WAYLAND_SOCKET")
    ):
        raise ViewerError(
            "no display here (DISPLAY / WAYLAND_DISPLAY unset): use fdir view --serve-web "
            "and open the printed URL in a browser"
        )
    main = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, _sigterm_as_interrupt) if main else None
    try:
        if not serve_web:
            native = ManagedProcess("rerun", [rerun_binary(), "--bind", "127.0.0.1", str(rrd)])
            try:
                return int(native.wait() or 0)
            except KeyboardInterrupt:
                return 130
            finally:
                native.stop(grace_s=5.0)
        server: WebServer | None = None
        try:
            server = start_web_server(grpc_port, web_port, recording=rrd)
            print(f"fdir: serving {rrd} at {server.web_url} (Ctrl-C stops)", file=sys.stderr)
            sys.stderr.flush()
            serve_until_interrupted(server)
        except KeyboardInterrupt:  # Ctrl-C (or SIGTERM) while starting or just after the URL
            pass
        finally:
            # a SIGTERM between the printed URL and serve_until_interrupted's own try (seen
            # under load) must not leave the server behind; stop() is idempotent
            if server is not None:
                server.stop()
        return 0
    finally:
        if main:
            signal.signal(signal.SIGTERM, previous)
