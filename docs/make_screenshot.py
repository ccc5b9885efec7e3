"""Screenshot of a run's recording in the Rerun web viewer (headless Chromium, software WebGL).

Usage: ``python docs/make_screenshot.py RUN_DIR OUT.png [--wait 30] [--time T_S]``. Needs Debian's
``chromium`` and the ``playwright`` Python package (no browser download: it drives
``/usr/bin/chromium``). Everything stays on 127.0.0.1.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from swarm_fdir.app.viewer import recording_of, start_web_server  # noqa: E402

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


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("run_dir", type=Path)
    ap.add_argument("out", type=Path)
    ap.add_argument("--wait", type=float, default=30.0, help="seconds to let the viewer render")
    ap.add_argument("--width", type=int, default=1800)
    ap.add_argument("--height", type=int, default=1000)
    args = ap.parse_args()
    from playwright.sync_api import sync_playwright

    server = start_web_server(19877, 19090, recording=recording_of(args.run_dir))
    try:
        with sync_playwright() as pw:
            browser = pw.chromium.launch(
                executable_path=shutil.which("chromium"), args=CHROMIUM_ARGS
            )
            page = browser.new_page(viewport={"width": args.width, "height": args.height})
            page.goto(server.web_url + "&renderer=webgl")
            time.sleep(args.wait)
            args.out.parent.mkdir(parents=True, exist_ok=True)
            page.screenshot(path=str(args.out))
            browser.close()
    finally:
        server.stop()
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
