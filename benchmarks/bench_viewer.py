"""The viewer page on a large map: page size, time to load and draw it, and the time of one
redraw and of one pick (the measuring tool's search), in headless Debian chromium. Software
rendering (no GPU here), so the draw times are an upper bound of a laptop's.

    python benchmarks/bench_viewer.py MAP_DIR [--points 1500000] [--repeats 3]
"""

from __future__ import annotations

import argparse
import shutil
import statistics
import tempfile
import time
from pathlib import Path

from results import Results

ABOUT = """`platoon-slam view` on the 1 km map in headless chromium, 1280 × 800, software GL (no GPU here:
an upper bound of a laptop's draw times)."""


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("map_dir", type=Path)
    parser.add_argument("--points", type=int, default=1_500_000)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    from playwright.sync_api import sync_playwright

    from platoon_slam.viewer import write_viewer

    chromium = shutil.which("chromium")
    with tempfile.TemporaryDirectory() as tmp:
        t = time.perf_counter()
        page_path = write_viewer(args.map_dir, Path(tmp) / "view.html", args.points)
        write_s = time.perf_counter() - t
        size_mb = page_path.stat().st_size / 1e6
        loads, draws, picks = [], [], []
        with sync_playwright() as pw:
            browser = pw.chromium.launch(
                executable_path=chromium,
                args=[
                    "--no-sandbox",
                    "--disable-background-networking",
                    "--disable-component-update",
                    "--disable-sync",
                    "--no-first-run",
                    "--use-gl=angle",
                    "--use-angle=swiftshader",
                ],
            )
            for _ in range(args.repeats):
                page = browser.new_page(viewport={"width": 1280, "height": 800})
                t = time.perf_counter()
                page.goto(page_path.as_uri())
                page.wait_for_function("window.platoonViewer && window.platoonViewer.ready", timeout=300_000)
                loads.append(time.perf_counter() - t)
                draws.append(
                    page.evaluate(
                        "() => { const v = window.platoonViewer, t0 = performance.now(); v.redraw(true); "
                        "const t1 = performance.now(); v.state.moving = true; v.redraw(true); "
                        "v.state.moving = false; return [t1 - t0, performance.now() - t1]; }"
                    )
                )
                picks.append(
                    page.evaluate(
                        "() => { const t = performance.now(); "
                        "document.getElementById('measure').click(); "
                        "const c = document.getElementById('view'); const r = c.getBoundingClientRect(); "
                        "const at = {clientX: r.width / 2, clientY: r.height / 2, pointerId: 1}; "
                        "c.dispatchEvent(new PointerEvent('pointerdown', at)); "
                        "c.dispatchEvent(new PointerEvent('pointerup', at)); "
                        "return performance.now() - t; }"
                    )
                )
                page.close()
            browser.close()
    results = Results("viewer", "The viewer on the 1 km map", ABOUT)
    columns = [
        "page (MB)",
        "write page (s)",
        "load and first draw (s)",
        "full redraw (ms)",
        "redraw while moving (ms)",
        "pick (ms)",
    ]
    row = [
        f"{size_mb:.0f}",
        f"{write_s:.1f}",
        f"{statistics.median(loads):.1f}",
        f"{statistics.median(d[0] for d in draws):.0f}",
        f"{statistics.median(d[1] for d in draws):.0f}",
        f"{statistics.median(picks):.0f}",
    ]
    results.table(columns, [row])
    results.note(f"Point budget {args.points:,}, median of {args.repeats} page loads.")
    results.save()


if __name__ == "__main__":
    main()
