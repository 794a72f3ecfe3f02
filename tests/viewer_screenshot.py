"""The README's picture of rerun's web viewer on a recorded run, made in headless Chromium (not a test: the
viewer's wasm takes 20-40 s to start on two cores, too long for the suite).

    python -m tests.viewer_screenshot RUN_DIR OUT.png [--wait S]

Opens ``hrteam view RUN_DIR --web``'s page with software WebGL (SwiftShader; see shared/notes/browser.md), waits
for the viewer to draw, and saves a screenshot; every process it starts is ended by its pid.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from agents.viewer import RECORDING_FILE, start_viewer

CHROMIUM = "/usr/bin/chromium"
ARGS = ["--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--ignore-gpu-blocklist",
        "--enable-webgl"]


def shoot(run_dir: Path, out: Path, wait_s: float) -> None:
    from playwright.sync_api import sync_playwright

    viewer = start_viewer(run_dir / RECORDING_FILE, web=True)
    try:
        with sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=CHROMIUM, args=ARGS)
            try:
                page = browser.new_page(viewport={"width": 1600, "height": 1000})
                page.goto(viewer.address + "&renderer=webgl")
                page.wait_for_selector("canvas", timeout=60_000)
                time.sleep(wait_s)  # the viewer draws into one canvas and has no page state to wait on
                page.screenshot(path=str(out))
            finally:
                browser.close()
    finally:
        viewer.stop()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("run_dir", type=Path)
    ap.add_argument("out", type=Path)
    ap.add_argument("--wait", type=float, default=40.0, help="seconds to let the viewer start and draw")
    args = ap.parse_args()
    shoot(args.run_dir, args.out, args.wait)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
