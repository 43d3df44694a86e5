"""Every command that takes a map folder works on every kind the project writes: a platoon's, a
single robot's 2D map (a CARMEN log of a known room) and the stop-and-go 3D mode's (3DTK scans
of a known yard), each against its own truth."""

import json

import numpy as np
import pytest
import trimesh
import yaml
from typer.testing import CliRunner

from platoon_slam.cli import app
from platoon_slam.formats import tum
from platoon_slam.viewer import page_data
from test_mesh import _passes_open3d
from test_single_robot import _write_log
from test_stop_and_go import _path, _write_scans

runner = CliRunner()


def _ok(*args):
    res = runner.invoke(app, [str(a) for a in args])
    assert res.exit_code == 0, res.output
    return res


@pytest.fixture(scope="module")
def folders(tmp_path_factory):
    d = tmp_path_factory.mktemp("kinds")
    _ok("simulate", "lava-tube", "--length", "8", "--out", d / "tube.mcap")
    _ok("map", d / "tube.mcap", "--out", d / "platoon")
    truth_2d = _write_log(d / "room.log.gz", np.random.default_rng(5))
    _ok("map", d / "room.log.gz", "--out", d / "room")
    truth_3d = _path(6)
    _write_scans(d / "scans", truth_3d, truth_3d, np.random.default_rng(6))
    _ok("map", d / "scans", "--out", d / "yard")
    tum.write(d / "yard_truth.tum", np.arange(6.0), np.array(truth_3d))
    for kind in ("platoon", "room", "yard"):  # here, so that no test depends on another having run
        _ok("mesh", d / kind, *(["--voxel", "0.25"] if kind == "yard" else []))  # a 0.08 m voxel's yard: 0.6 M faces
        _ok("export", d / kind)
    return d, truth_2d


@pytest.mark.parametrize("kind", ["platoon", "room", "yard"])
def test_mesh_export_and_view_work_on_every_kind_of_folder(folders, kind):
    d, _ = folders
    out = d / kind
    mesh = trimesh.load(out / "mesh.ply", process=False)
    assert mesh.is_watertight
    plan = yaml.safe_load((out / "floor.yaml").read_text())
    assert plan["image"] == "floor.pgm" and plan["resolution"] > 0
    header = (out / "floor.pgm").read_bytes()[:40].split(b"\n")
    assert header[0] == b"P5"
    _ok("view", out, "--points", "20000")
    data = page_data(out)
    names = {line["name"] for line in data["lines"] if line["group"] == "trajectories"}
    assert names == {"platoon": {"lead", "follower"}, "room": {"robot"}, "yard": {"scanner"}}[kind]
    assert data["flat"] == (kind == "room") and data["scans"] > 2
    listed = json.loads((out / "manifest.json").read_text())["files"]
    assert {"mesh.ply", "floor.pgm", "map.laz", "view.html"} <= set(listed)
    _passes_open3d(mesh)  # last: it skips where Open3D cannot be loaded


def test_a_2d_maps_mesh_and_floor_plan_are_the_room(folders):
    d, truth = folders
    out = d / "room"
    mesh = trimesh.load(out / "mesh.ply", process=False)
    z = np.asarray(mesh.vertices)[:, 2]
    assert z.min() > -0.2 and z.max() < 2.2  # walls raised to the 2 m asked for, from the floor
    profile = np.loadtxt(out / "cross_sections.csv", delimiter=",", skiprows=1)
    assert np.isnan(profile[:, 2]).all() and np.nanmedian(profile[:, 1]) > 1.0  # widths measured, heights not
    plan = yaml.safe_load((out / "floor.yaml").read_text())
    raw = (out / "floor.pgm").read_bytes()
    width, height = map(int, raw.split(b"\n")[2].split())
    image = np.frombuffer(raw[-width * height :], np.uint8).reshape(height, width)[::-1]  # row 0 at the lowest y
    free = np.argwhere(image == 254)
    xy = plan["origin"][:2] + (free[:, ::-1] + 0.5) * plan["resolution"]
    # The room is the 12 x 8 m rectangle and its alcove; the map starts where the log's odometry
    # does, which is where the truth does: free cells lie inside it.
    inside = (xy[:, 0] > -0.2) & (xy[:, 0] < 12.2) & (xy[:, 1] > -0.2) & (xy[:, 1] < 9.7)
    assert len(free) > 1000 and inside.mean() > 0.95, inside.mean()


def test_evaluate_works_on_every_kind_against_its_truth(folders):
    d, truth_2d = folders
    res = _ok("evaluate", d / "tube.mcap", d / "platoon", "--json")
    assert json.loads(res.stdout)["lead"]["ate_rmse_m"] < 0.2
    res = _ok("evaluate", d / "room.log.gz", d / "room", "--json")
    report = json.loads(res.stdout)
    assert report["robots"] == ["robot"] and "room.log.gz" in report["truth"]
    assert report["robot"]["ate_rmse_m"] < 0.05 and report["robot"]["poses"] == len(truth_2d)
    res = runner.invoke(app, ["evaluate", str(d / "scans"), str(d / "yard")])
    assert res.exit_code == 2 and "--reference" in res.stderr  # 3DTK poses are estimates, not truth
    res = _ok("evaluate", d / "scans", d / "yard", "--reference", d / "yard_truth.tum", "--json")
    assert json.loads(res.stdout)["scanner"]["ate_rmse_m"] < 0.05
    assert json.loads((d / "yard" / "evaluation.json").read_text())["truth"].endswith("yard_truth.tum")
