"""The mapping configuration's sections, and configurations written before keys moved: the
graph's flat keys (loop_radius, panel_error_model, ...) went into graph.loop, graph.panel,
graph.imu and graph.odometry; graph.registration went beside icp; graph.loop_max_step became
icp.settled_step. Old files (users' own, and every map folder's config.yaml) still read the same."""

from __future__ import annotations

import copy
import logging

from platoon_slam import config as cfgmod
from platoon_slam.config import GRAPH_KEYS_MOVED, MappingConfig


def _as_written_before(data: dict) -> dict:
    """The layout of a dump from before the keys moved, made from today's by moving them back."""
    data = copy.deepcopy(data)
    for graph, with_registration in ((data["graph"], True), (data["single_robot"]["graph"], False)):
        for old, (section, key) in GRAPH_KEYS_MOVED.items():
            graph[old] = graph[section].pop(key)
        for section in ("panel", "imu", "odometry", "loop"):
            assert not graph.pop(section), section  # every key of the sections had an old name
        graph["registration"] = data.pop("registration") if with_registration else {}
    data["graph"]["loop_max_step"] = data["icp"].pop("settled_step")
    data["single_robot"]["graph"]["loop_max_step"] = data["single_robot"]["icp"].pop("settled_step")
    return data


def test_a_configuration_written_before_the_keys_moved_reads_the_same(caplog):
    for cfg in (MappingConfig(), MappingConfig.model_validate({"graph": {"loop": {"radius_m": 3.5}, "dof": 3}})):
        old = _as_written_before(cfgmod.to_dict(cfg))
        assert "loop_radius" in old["graph"] and "loop" not in old["graph"]
        with caplog.at_level(logging.WARNING, logger="platoon_slam.config"):
            assert cfgmod.validate_mapping(old) == cfg
    assert "graph.loop_radius is now graph.loop.radius_m" in caplog.text
    assert "graph.registration is now registration" in caplog.text
    assert "single_robot.graph.loop_max_step is now single_robot.icp.settled_step" in caplog.text


def test_a_new_key_given_beside_its_old_name_wins():
    cfg = cfgmod.validate_mapping({"graph": {"loop_radius": 3.0, "loop": {"radius_m": 4.0}}})
    assert cfg.graph.loop.radius_m == 4.0


def test_the_dump_has_the_sections_and_reads_back_equal():
    cfg = MappingConfig.model_validate({"graph": {"odometry": {"enabled": True}}, "stop_and_go": {"map_voxel": 0.3}})
    data = cfgmod.to_dict(cfg)
    assert set(data["graph"]) >= {"panel", "imu", "odometry", "loop"} and "registration" in data
    assert not set(data["graph"]) & set(GRAPH_KEYS_MOVED)
    assert cfgmod.validate_mapping(data) == cfg
