"""Worlds against their specification: dimensions, watertightness, features, determinism."""

import numpy as np
import pytest

from platoon_slam.config import (
    Branch,
    Collapse,
    FeaturelessSection,
    HallwayWorld,
    LavaTubeWorld,
    MeshWorld,
    SandpitWorld,
    validate,
)
from platoon_slam.errors import ConfigError, WorldError
from platoon_slam.simulation.worlds import build_world
from platoon_slam.simulation.worlds.lava_tube import generate as generate_tube


def _sections(world, every=0.5):
    """Centreline points with their horizontal left normals, every ``every`` metres."""
    c = world.centreline
    step = max(1, int(round(every / np.linalg.norm(c[1] - c[0]))))
    idx = np.arange(step, len(c) - step, step)
    tangent = c[idx + 1, :2] - c[idx - 1, :2]
    tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
    return c[idx], np.column_stack([-tangent[:, 1], tangent[:, 0], np.zeros(len(idx))])


def test_hallway_centreline_is_the_papers_loop():
    world = build_world(HallwayWorld(), seed=0)
    assert world.closed
    assert world.length == pytest.approx(79.64, abs=0.05)
    xy = world.centreline[:, :2]
    assert np.ptp(xy[:, 0]) == pytest.approx(21.96, abs=0.01)
    assert np.ptp(xy[:, 1]) == pytest.approx(17.86, abs=0.01)


def test_hallway_corridor_is_2m_wide_3m_high_with_recesses_and_pillars():
    world = build_world(HallwayWorld(), seed=0)
    pts, left = _sections(world, 0.25)
    origin = pts + [0, 0, 1.0]
    d_left = world.caster.distances(origin, left, 10)
    d_right = world.caster.distances(origin, -left, 10)
    up = world.caster.distances(origin, np.tile([0, 0, 1.0], (len(pts), 1)), 10)
    # Away from corners the corridor is 2 m wide; recesses add 0.15 m, pillars take 0.15 m.
    width = d_left + d_right
    straight = np.isfinite(width) & (width < 2.5)
    assert np.median(width[straight]) == pytest.approx(2.0, abs=0.01)
    assert np.any(np.isclose(width[straight], 2.15, atol=0.02)), "no door recess seen"
    assert np.any(np.isclose(width[straight], 1.85, atol=0.02)), "no pillar seen"
    np.testing.assert_allclose(up, 2.0, atol=1e-3)  # 3 m ceiling, 1 m above the floor


def _tube_probe(world, every=0.5):
    pts, left = _sections(world, every)
    origin = pts + [0, 0, 0.4]
    d_l = world.caster.distances(origin, left, 20)
    d_r = world.caster.distances(origin, -left, 20)
    up = world.caster.distances(pts + [0, 0, 0.05], np.tile([0, 0, 1.0], (len(pts), 1)), 20)
    return d_l, d_r, up


def test_lava_tube_dimensions_within_requested_ranges():
    cfg = LavaTubeWorld(length=60.0, rocks_per_metre=0.0)
    world = generate_tube(cfg, seed=3)
    d_l, d_r, up = _tube_probe(world)
    width = d_l + d_r
    assert np.all(np.isfinite(width))
    # Width at 0.4 m above the floor is a little under the full width (walls lean in).
    assert width.max() <= 4.0 + 1e-6 and width.min() >= 0.8 * 2.0
    assert np.ptp(width) > 1.0, "width should vary along the tube"
    assert up.min() >= cfg.clearance - 0.05 and up.max() <= 3.0 + 1e-6
    floor = world.centreline[:, 2]
    assert np.ptp(floor) <= 0.5 + 1e-9
    pitch = np.degrees(np.arctan(np.abs(np.gradient(floor, 0.1))))
    assert pitch.max() <= 20.0
    assert world.length == pytest.approx(60.0, rel=0.01)
    assert world.facts["width_m"][0] >= 2.0 - 1e-9 and world.facts["width_m"][1] <= 4.0 + 1e-9


def test_lava_tube_has_features_everywhere_unless_asked():
    # Roughness: the wall distance varies at short scales all along the tube.
    world = generate_tube(LavaTubeWorld(length=40.0, rocks_per_metre=0.0), seed=5)
    d_l, _, _ = _tube_probe(world, every=0.1)
    detail = d_l - np.convolve(d_l, np.ones(21) / 21, mode="same")
    windows = np.lib.stride_tricks.sliding_window_view(detail[20:-20], 50)  # 5 m windows
    assert windows.std(axis=1).min() > 0.005


def test_featureless_section_is_straight_and_smooth():
    feat = FeaturelessSection(start=15.0, length=10.0, roughness_scale=0.0)
    world = generate_tube(LavaTubeWorld(length=40.0, featureless=feat), seed=5)
    s = np.concatenate([[0], np.cumsum(np.linalg.norm(np.diff(world.centreline[:, :2], axis=0), axis=1))])
    inside = (s > 15.0) & (s < 25.0)
    xy = world.centreline[inside, :2]
    heading = np.arctan2(np.diff(xy[:, 1]), np.diff(xy[:, 0]))
    assert np.ptp(heading) < 1e-6
    d_l, _, _ = _tube_probe(world, every=0.1)
    s_probe = np.arange(len(d_l)) * 0.1 + 0.1
    flat = d_l[(s_probe > 15.5) & (s_probe < 24.5)]
    assert flat.std() < 1e-3


def test_long_tube_is_watertight():
    world = generate_tube(LavaTubeWorld(length=200.0), seed=11)
    assert world.mesh.is_watertight  # the shell and every rock are closed surfaces
    rng = np.random.default_rng(0)
    idx = rng.integers(5, len(world.centreline) - 5, 400)
    origins = np.repeat(world.centreline[idx] + [0, 0, 0.5], 50, axis=0)
    dirs = rng.normal(size=(len(origins), 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    d = world.caster.distances(origins, dirs, 1e4)
    assert np.all(np.isfinite(d)), "a ray escaped a closed tube"


def test_skylight_opens_the_roof_and_nothing_else():
    from platoon_slam.config import Skylight

    world = generate_tube(LavaTubeWorld(length=30.0, skylight=Skylight(at=14.0, length=2.0, depth=6.0)), seed=2)
    s = np.concatenate([[0], np.cumsum(np.linalg.norm(np.diff(world.centreline[:, :2], axis=0), axis=1))])
    up = np.tile([0, 0, 1.0], (len(s), 1))
    d = world.caster.distances(world.centreline + [0, 0, 0.2], up, 1e4)
    under = (s > 14.3) & (s < 15.7)
    assert np.all(np.isinf(d[under])), "no sky through the skylight"
    closed_roof = (s > 0.2) & ((s < 12) | (s > 18)) & (s < s[-1] - 0.2)  # end caps aside
    assert np.all(np.isfinite(d[closed_roof]))


def test_side_branch_opens_a_passage():
    world = generate_tube(
        LavaTubeWorld(length=30.0, branch=Branch(at=12.0, angle_deg=60.0, side="left", length=8.0)), seed=4
    )
    pts, left = _sections(world, 0.1)
    s = np.arange(len(pts)) * 0.1 + 0.1
    d_l = world.caster.distances(pts + [0, 0, 0.5], left, 50)
    at = (s > 11.5) & (s < 12.5)
    assert np.nanmax(d_l[at]) > 4.0, "looking left at the branch should see down the passage"


def test_collapse_raises_the_floor_and_is_rock():
    world = generate_tube(LavaTubeWorld(length=30.0, collapse=Collapse(at=12.0, length=4.0, height=0.4)), seed=4)
    s = np.concatenate([[0], np.cumsum(np.linalg.norm(np.diff(world.centreline[:, :2], axis=0), axis=1))])
    crest = np.argmin(np.abs(s - 14.0))
    plain = generate_tube(LavaTubeWorld(length=30.0), seed=4).centreline
    assert world.centreline[crest, 2] - plain[crest, 2] == pytest.approx(0.4, abs=0.01)
    assert world.material_at(*world.centreline[crest, :2]) == "rock"
    assert world.material_at(*world.centreline[10, :2]) in ("sand", "rock")


def test_worlds_are_deterministic_per_seed():
    a, b, c = (generate_tube(LavaTubeWorld(length=20.0), seed=s) for s in (7, 7, 8))
    np.testing.assert_array_equal(a.mesh.vertices, b.mesh.vertices)
    assert a.mesh.vertices.shape != c.mesh.vertices.shape or not np.allclose(a.mesh.vertices, c.mesh.vertices)


def test_sandpit_is_flat_and_open():
    world = build_world(SandpitWorld(), seed=0)
    assert np.ptp(world.mesh.vertices[:, 2]) < 0.05
    d = world.caster.distances(np.array([[0, 0, 0.3]]), np.array([[0, 0, 1.0]]), 1e4)
    assert np.isinf(d[0])
    assert world.default_material == "sand"


def test_mesh_world_follows_the_free_space_of_an_exported_tube(tmp_path):
    tube = generate_tube(LavaTubeWorld(length=25.0, rocks_per_metre=0.0), seed=9)
    paths = tube.export(tmp_path / "tube")
    world = build_world(MeshWorld(path=paths["mesh"]), seed=0)
    # The computed path runs nearly end to end, close to the generator's centreline.
    assert world.length > 0.8 * tube.length
    from scipy.spatial import cKDTree

    dist, _ = cKDTree(tube.centreline[:, :2]).query(world.centreline[:, :2])
    assert np.percentile(dist, 95) < 0.5
    # Exports: the centreline CSV and summary carry the tube length.
    import json

    summary = json.loads(paths["summary"].read_text())
    # The user's mesh runs through the whole simulator like a built-in world.
    from platoon_slam.config import validate
    from platoon_slam.simulation.run import simulate

    cfg = validate(
        {"world": {"type": "mesh", "path": str(paths["mesh"]), "start": [1.0, 0.0, 0.2]}, "platoon": {"cycles": 2}}
    )
    result = simulate(cfg, tmp_path / "mesh.mcap")
    assert result.cycles == 3 and all(e["panel_beams"] > 0 for e in result.platoon_log)
    assert result.world.start_yaw == 0.2
    assert summary["length_m"] == pytest.approx(tube.length)
    assert np.loadtxt(paths["centreline"], delimiter=",", skiprows=1).shape == tube.centreline.shape


def test_mesh_world_with_user_waypoints(tmp_path):
    hall = build_world(HallwayWorld(), seed=0)
    hall.mesh.export(tmp_path / "hall.stl")
    world = build_world(
        MeshWorld(path=tmp_path / "hall.stl", start=(5.0, 0.0, 0.0), waypoints=[(15.0, 0.0), (21.96, 5.0)]), seed=0
    )
    assert world.length == pytest.approx(10.0 + np.hypot(6.96, 5.0), abs=0.01)
    with pytest.raises(WorldError, match=r"waypoints\[1\]"):
        build_world(
            MeshWorld(path=tmp_path / "hall.stl", start=(5.0, 0.0, 0.0), waypoints=[(15.0, 0.0), (11.0, 8.0)]), seed=0
        )


def test_bad_world_input_names_the_parameter(tmp_path):
    with pytest.raises(ConfigError, match="width_range"):
        validate({"world": {"type": "lava-tube", "width_range": [-1, 3]}})
    with pytest.raises(ConfigError, match="unknown key 'world.lenght'"):
        validate({"world": {"type": "lava-tube", "lenght": 3}})
    with pytest.raises(ConfigError, match="featureless"):
        validate({"world": {"type": "lava-tube", "length": 10, "featureless": {"start": 5, "length": 20}}})
    with pytest.raises(WorldError, match="roughness"):
        generate_tube(LavaTubeWorld(width_range=(2.0, 2.2), roughness=3.0), seed=0)
    with pytest.raises(WorldError, match="max_pitch_deg"):
        generate_tube(
            LavaTubeWorld(length=20, collapse=Collapse(at=5, length=1.0, height=1.0), height_range=(0.3, 3.0)), seed=0
        )
    bad = tmp_path / "broken.ply"
    bad.write_text("ply\nformat ascii 1.0\nelement vertex 3\nend_header\n1 2\n")
    with pytest.raises(WorldError, match="broken.ply"):
        build_world(MeshWorld(path=bad), seed=0)
    with pytest.raises(WorldError, match="not found"):
        build_world(MeshWorld(path=tmp_path / "missing.obj"), seed=0)
