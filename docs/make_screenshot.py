"""Screenshots of a run's recording in the Rerun web viewer (headless Chromium, software WebGL).

The one way the README's viewer pictures are made::

    .venv/bin/python docs/make_screenshot.py RUN_DIR docs/img          # three moments
    .venv/bin/python docs/make_screenshot.py RUN_DIR out.png --time 3600  # one moment
    .venv/bin/python docs/make_screenshot.py RUN_DIR out.png --time 290 --panel 1  # agent 1's panel

With a directory, it writes ``viewer_before_fault.png`` (half-way to the first fault),
``viewer_alarm.png`` (just after the ground's first alarm decision) and ``viewer_end.png`` (the last
tick), the times taken from the run's ``summary.json``.

A moment is shown as a viewer shows a live run at that time: the recording is cut at ``T`` (every
temporal row after ``T`` dropped, static data kept), the run's blueprint (rebuilt from the
resolved scenario, as the sim sends it) merged back in, and the cut served; the viewer's cursor
is then at ``T``. (Rerun 0.41's ``#when=`` URL fragment is not applied to a proxy URL, and its
blueprint has no field for the time cursor.)

Needs Debian's ``chromium`` (``apt-get install chromium``) and the ``playwright`` Python package
(``.venv/bin/pip install playwright``; no browser download: it drives ``/usr/bin/chromium``).
Everything stays on 127.0.0.1.
"""

from __future__ import annotations

import argparse
import json
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from swarm_fdir.app.viewer import recording_of, rerun_binary, start_web_server  # noqa: E402
from swarm_fdir.wire.viz import APP_ID, TIMELINE  # noqa: E402

CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--enable-unsafe-swiftshader",
    "--use-angle=swiftshader",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]
ALARM_AFTER_S = 60.0


def moments(summary: dict) -> dict[str, float]:
    """``{file stem: sim time}``: before the first fault, just after the first alarm, the end."""
    end = float(summary["sim_time_s"])
    starts = [float(f["start_s"]) for f in summary.get("faults_injected", []) if "start_s" in f]
    alarms = [float(al["t_s"]) for a in summary["agents"] for al in a["alarms"]]
    out = {"viewer_before_fault": 0.5 * min(starts) if starts else 0.25 * end}
    if alarms:
        out["viewer_alarm"] = min(min(alarms) + ALARM_AFTER_S, end)
    out["viewer_end"] = end
    return out


def free_port() -> int:
    """A free TCP port on 127.0.0.1."""
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def cut_recording(
    rrd: Path, summary: dict, t_s: float, out: Path, panel_agent: int | None = None
) -> Path:
    """``out``: the recording up to ``t_s`` (static data kept) with the run's blueprint."""
    import pyarrow.compute as pc
    import rerun.chunk as chunk

    from swarm_fdir.scenario import scenario_from_dict
    from swarm_fdir.sim.viz import build_blueprint, framing_of
    from swarm_fdir.wire.worldcache import world_for

    t_ns = int(round(t_s * 1e9))

    def upto(ch):
        if ch.is_static:
            return [ch]
        batch = ch.to_record_batch()
        if TIMELINE not in batch.schema.names:
            return [ch]
        mask = pc.less_equal(batch.column(TIMELINE).cast("int64"), t_ns)
        kept = pc.sum(mask).as_py() or 0
        if kept == batch.num_rows:
            return [ch]
        if kept == 0:
            return []
        return chunk.Chunk.from_record_batch(
            batch.filter(mask), index=TIMELINE, entity_path=ch.entity_path
        )

    reader = chunk.RrdReader(str(rrd))
    store = reader.recordings()[0]
    data = out.with_suffix(".data.rrd")
    reader.stream().flat_map(upto).write_rrd(
        str(data), application_id=store.application_id, recording_id=store.recording_id
    )
    scenario = scenario_from_dict(summary["scenario_resolved"])
    blueprint = build_blueprint(
        scenario.agents.count,
        scenario.time.duration_s,
        framing_of(world_for(scenario)),
        panel_agent=panel_agent,
    )
    rbl = out.with_suffix(".rbl")
    blueprint.save(APP_ID, str(rbl))
    subprocess.run(
        [rerun_binary(), "rrd", "merge", str(data), str(rbl), "-o", str(out)],
        check=True,
        capture_output=True,
    )
    return out


def shoot(rrd: Path, out: Path, args) -> None:
    """Serve ``rrd``, load it in headless Chromium, let the viewer render, save a PNG."""
    from playwright.sync_api import sync_playwright

    # free ports by default: a viewer someone else serves on a fixed port would be shot instead
    server = start_web_server(
        args.grpc_port or free_port(), args.web_port or free_port(), recording=rrd
    )
    if server.proc.proc.poll() is not None:
        raise SystemExit(
            f"the web viewer did not start (ports {server.grpc_port}, {server.web_port})"
        )
    try:
        with sync_playwright() as pw:
            browser = pw.chromium.launch(
                executable_path=shutil.which("chromium"), args=CHROMIUM_ARGS
            )
            page = browser.new_page(viewport={"width": args.width, "height": args.height})
            page.goto(server.web_url + "&renderer=webgl")
            time.sleep(args.wait)
            out.parent.mkdir(parents=True, exist_ok=True)
            page.screenshot(path=str(out), timeout=180_000)  # a loaded machine renders slowly
            browser.close()
    finally:
        server.stop()
    print(f"wrote {out}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("run_dir", type=Path)
    ap.add_argument("out", type=Path, help="a .png file (with --time) or a directory")
    ap.add_argument("--time", type=float, default=None, help="sim time of one screenshot [s]")
    ap.add_argument(
        "--wait",
        type=float,
        default=60.0,
        help="seconds to let the viewer load and render (more on a loaded machine: 180)",
    )
    ap.add_argument(
        "--panel", type=int, default=None, metavar="AGENT", help="open on that agent's panel tab"
    )
    ap.add_argument("--width", type=int, default=1800)
    ap.add_argument("--height", type=int, default=1000)
    ap.add_argument("--grpc-port", type=int, default=0, help="default: a free port")
    ap.add_argument("--web-port", type=int, default=0, help="default: a free port")
    args = ap.parse_args()
    summary = json.loads((args.run_dir / "summary.json").read_text())
    rrd = recording_of(args.run_dir)
    if args.out.suffix == ".png":
        t = args.time if args.time is not None else float(summary["sim_time_s"])
        shots = {args.out: t}
    else:
        shots = {args.out / f"{stem}.png": t for stem, t in moments(summary).items()}
    with tempfile.TemporaryDirectory() as tmp:
        for out, t_s in shots.items():
            cut = cut_recording(rrd, summary, t_s, Path(tmp) / f"{out.stem}.rrd", args.panel)
            shoot(cut, out, args)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
