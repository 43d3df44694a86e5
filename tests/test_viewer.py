"""The map viewer page: its data, and the page itself in a real headless browser (Debian's
chromium driven by Playwright): it loads without console errors, draws a non-blank picture,
and its measuring tool gives the distance between two known points."""

import base64
import io
import json
import shutil

import numpy as np
import pytest
from scipy.spatial import cKDTree

from platoon_slam.errors import PlatoonSlamError
from platoon_slam.geometry import se3
from platoon_slam.formats import pointcloud, tum
from platoon_slam.viewer import page_data, render_page, write_viewer

A, B = np.array([3.0, -1.5, 0.4]), np.array([6.0, 2.5, 0.4])  # 5.000 m apart, clear of the walls


@pytest.fixture()
def map_dir(tmp_path):
    """A 10 m box corridor of points, two isolated points A and B, a lead and follower path."""
    rng = np.random.default_rng(0)
    n = 20000
    x = rng.uniform(0, 10, n)
    side = rng.integers(0, 4, n)
    u = rng.uniform(-1, 1, n)
    y = np.where(side == 0, -2.0, np.where(side == 1, 2.0, 2 * u))
    z = np.where(side == 2, 0.0, np.where(side == 3, 2.5, 1.25 + 1.25 * u))
    cloud = np.vstack([np.column_stack([x, y, z]), A, B])
    pointcloud.write_ply(tmp_path / "map.ply", cloud)
    stamps = np.arange(11.0)
    for name, dy in (("lead", 0.0), ("follower", -0.3)):
        poses = np.array([se3.from_rt(np.eye(3), (k, dy, 0.3)) for k in range(11)])
        tum.write(tmp_path / f"{name}.tum", stamps, poses)
    (tmp_path / "summary.json").write_text(
        json.dumps({"loop_closures": [{"earlier": 0, "later": 10, "accepted": False, "reason": "test"}]})
    )
    return tmp_path


def _floats(b64):
    return np.frombuffer(base64.b64decode(b64), "<f4").reshape(-1, 3)


def test_page_data_keeps_every_point_within_budget_and_decimates_beyond(map_dir):
    data = page_data(map_dir)
    points = _floats(data["points"]) + data["origin"]
    cloud = pointcloud.read_ply(map_dir / "map.ply")
    distance, index = cKDTree(cloud).query(points)  # the page holds them in random order
    assert len(points) == len(cloud) and distance.max() < 1e-5 and len(np.unique(index)) == len(cloud)
    assert data["scans"] == 11 and not data["decimated"]
    assert {line["name"] for line in data["lines"]} == {"lead", "follower", "rejected"}
    small = page_data(map_dir, point_budget=5000)
    assert small["decimated"] and small["total_points"] == len(cloud) and len(_floats(small["points"])) == 5000
    kept = _floats(small["points"]) + small["origin"]
    assert len(np.unique(np.round(kept, 4), axis=0)) == 5000  # a subset, no repeats


def test_page_never_ends_its_data_script_early(map_dir):
    html = render_page(page_data(map_dir), "a </script> title")
    assert html.count("</script>") == 2 and "&lt;/script&gt;" in html


def test_missing_map_names_the_folder(tmp_path):
    with pytest.raises(PlatoonSlamError, match="not a map folder"):
        page_data(tmp_path)


CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")


@pytest.mark.skipif(CHROMIUM is None, reason="Debian's chromium is not installed (apt-get install chromium)")
def test_page_in_a_headless_browser(map_dir):
    playwright = pytest.importorskip("playwright.sync_api", reason="playwright is in the test extras")
    from PIL import Image

    page_path = write_viewer(map_dir)
    problems = []
    with playwright.sync_playwright() as pw:
        browser = pw.chromium.launch(
            executable_path=CHROMIUM,
            args=[
                "--no-sandbox",
                "--disable-gpu",
                "--disable-background-networking",
                "--disable-component-update",
                "--disable-sync",
                "--no-first-run",
            ],
        )
        try:
            page = browser.new_page(viewport={"width": 900, "height": 600})
            page.on("console", lambda m: problems.append(m.text) if m.type == "error" else None)
            page.on("pageerror", lambda err: problems.append(str(err)))
            page.on(
                "request", lambda r: problems.append("network: " + r.url) if not r.url.startswith("file:") else None
            )
            page.goto(page_path.as_uri())
            page.wait_for_function("window.platoonViewer && window.platoonViewer.ready", timeout=30000)
            shot = np.asarray(Image.open(io.BytesIO(page.screenshot())).convert("RGB")).astype(int)
            # The measuring tool: zoomed onto A and B, as one does to pick points, click A, then
            # B, where the page itself projects them.
            page.evaluate(
                "o => { const c = window.platoonViewer.camera; c.target = o; c.distance = 8; "
                "window.platoonViewer.redraw(); }",
                ((A + B) / 2 - page_data(map_dir)["origin"]).tolist(),
            )
            page.click("#measure")
            for point in (A, B):
                x, y = page.evaluate("p => window.platoonViewer.project(p)", point.tolist())
                page.mouse.click(x, y)
            distance = float(page.get_attribute("#measurement", "data-distance"))
        finally:
            browser.close()
    assert not problems
    background = np.array([20, 23, 28])  # the page's clear colour
    drawn = np.abs(shot[60:560] - background).sum(axis=2) > 30  # below the bar, above the footer
    assert drawn.mean() > 0.05  # the corridor covers a good part of the view
    assert len(np.unique(shot[60:560][drawn], axis=0)) > 50  # coloured by height, not one flat colour
    assert distance == pytest.approx(5.0, abs=1e-3)


def test_roof_cut_starts_where_the_map_has_a_roof(map_dir):
    data = page_data(map_dir)  # the corridor has a ceiling 2.2 m above the robots' path
    assert data["roof_cut"]["default"] == pytest.approx(1.2) and data["roof_cut"]["max"] == pytest.approx(2.2, abs=1e-6)
    above = np.frombuffer(base64.b64decode(data["above"]), "<f4")
    points = _floats(data["points"]) + data["origin"]
    np.testing.assert_allclose(above, points[:, 2] - 0.3, atol=1e-5)  # the path runs 0.3 m above the floor
    floor = pointcloud.read_ply(map_dir / "map.ply")
    pointcloud.write_ply(map_dir / "map.ply", floor[floor[:, 2] < 1.0])  # no roof: nothing hidden at first
    assert page_data(map_dir)["roof_cut"]["default"] is None and not page_data(map_dir)["flat"]


@pytest.mark.skipif(CHROMIUM is None, reason="Debian's chromium is not installed (apt-get install chromium)")
def test_the_page_frames_the_whole_map_with_a_legend_and_a_true_scale_bar(map_dir):
    playwright = pytest.importorskip("playwright.sync_api", reason="playwright is in the test extras")

    page_path = write_viewer(map_dir)
    cloud = pointcloud.read_ply(map_dir / "map.ply")
    extremes = cloud[np.unique(np.concatenate([np.argmin(cloud, axis=0), np.argmax(cloud, axis=0)]))]
    with playwright.sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox", "--disable-gpu"])
        try:
            for width, height in ((900, 600), (500, 900)):  # wide and tall windows alike
                page = browser.new_page(viewport={"width": width, "height": height})
                page.goto(page_path.as_uri())
                page.wait_for_function("window.platoonViewer && window.platoonViewer.ready", timeout=30000)
                for p in extremes:
                    x, y = page.evaluate("p => window.platoonViewer.project(p)", p.tolist())
                    assert 0 <= x <= width and 0 <= y <= height, (p, x, y)
                legend = [page.text_content(f"#legend-{k}") for k in ("what", "low", "high")]
                assert legend == ["height", "0.00 m", "2.50 m"]
                page.select_option("#colour", "scan")
                assert [page.text_content(f"#legend-{k}") for k in ("what", "low", "high")] == ["scan", "0", "10"]
                assert page.text_content("#cut-value") == "above 1.20 m hidden"
                # Seen from straight above, A and B (5 m apart, at the target's height) give the
                # pixels per metre the scale bar must show.
                page.evaluate(
                    "() => { const c = window.platoonViewer.camera; c.pitch = 1.5707; c.target[2] = 0.4 - "
                    f"{page_data(map_dir)['origin'][2]}; window.platoonViewer.redraw(); }}"
                )
                a, b = (np.array(page.evaluate("p => window.platoonViewer.project(p)", q.tolist())) for q in (A, B))
                scale = page.evaluate("() => window.platoonViewer.scale")
                bar = page.evaluate("() => document.getElementById('scale-bar').getBoundingClientRect().width")
                assert scale["pixels"] / scale["metres"] == pytest.approx(np.linalg.norm(b - a) / 5.0, rel=0.01)
                assert bar == pytest.approx(scale["pixels"], abs=3)  # its border included
                assert page.text_content("#scale-label") == f"{scale['metres']:g} m"
                page.close()
        finally:
            browser.close()
