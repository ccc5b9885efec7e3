"""Screenshots of a run's recording in the Rerun web viewer (headless Chromium, software WebGL).

The one way the README's viewer pictures are made::

    .venv/bin/python docs/make_screenshot.py RUN_DIR docs/img          # three moments
    .venv/bin/python docs/make_screenshot.py RUN_DIR out.png --time 3600  # one moment

With a directory, it writes ``viewer_before_fault.png`` (half-way to the first fault),
``viewer_alarm.png`` (just after the ground's first alarm decision) and ``viewer_end.png`` (the last
tick), the times taken from the run's ``summary.json``. The time cursor is set with the viewer
URL's ``#when=sim_time@<T>s`` fragment, one page load per moment.

Needs Debian's ``chromium`` (``apt-get install chromium``) and the ``playwright`` Python package
(``.venv/bin/pip install playwright``; no browser download: it drives ``/usr/bin/chromium``).
Everything stays on 127.0.0.1.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from swarm_fdir.app.viewer import recording_of, start_web_server  # noqa: E402
from swarm_fdir.comms.viz import TIMELINE  # noqa: E402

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


def shoot(page, url: str, out: Path, wait_s: float) -> None:
    """Load ``url`` in a fresh page state, let the viewer render, save a PNG."""
    page.goto("about:blank")
    page.goto(url)
    time.sleep(wait_s)
    out.parent.mkdir(parents=True, exist_ok=True)
    page.screenshot(path=str(out))
    print(f"wrote {out}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("run_dir", type=Path)
    ap.add_argument("out", type=Path, help="a .png file (with --time) or a directory")
    ap.add_argument("--time", type=float, default=None, help="sim time of one screenshot [s]")
    ap.add_argument("--wait", type=float, default=40.0, help="seconds to let the viewer render")
    ap.add_argument("--width", type=int, default=1800)
    ap.add_argument("--height", type=int, default=1000)
    args = ap.parse_args()
    from playwright.sync_api import sync_playwright

    if args.out.suffix == ".png":
        summary = json.loads((args.run_dir / "summary.json").read_text())
        t = args.time if args.time is not None else float(summary["sim_time_s"])
        shots = {args.out: t}
    else:
        summary = json.loads((args.run_dir / "summary.json").read_text())
        shots = {args.out / f"{stem}.png": t for stem, t in moments(summary).items()}
    server = start_web_server(19877, 19090, recording=recording_of(args.run_dir))
    try:
        with sync_playwright() as pw:
            browser = pw.chromium.launch(
                executable_path=shutil.which("chromium"), args=CHROMIUM_ARGS
            )
            page = browser.new_page(viewport={"width": args.width, "height": args.height})
            for out, t_s in shots.items():
                url = f"{server.web_url}&renderer=webgl#when={TIMELINE}@{t_s:.0f}s"
                shoot(page, url, out, args.wait)
            browser.close()
    finally:
        server.stop()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
