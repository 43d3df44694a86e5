"""Issue 7: nothing lost or silently corrupted. Output files are replaced atomically; input
files are never executed, unpickled or allowed to steer writes outside the output folder."""

import ast
import re
from pathlib import Path

import numpy as np
import pytest

from platoon_slam.formats import atomic, pointcloud, tum

SRC = Path(__file__).resolve().parents[1] / "src" / "platoon_slam"


def test_a_failed_write_leaves_the_previous_file_whole_and_no_partial_file(tmp_path, monkeypatch):
    path = tmp_path / "lead.tum"
    tum.write(path, np.array([1.0]), np.eye(4)[None])
    before = path.read_bytes()

    def crash(*args):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(atomic.os, "replace", crash)
    with pytest.raises(Exception, match="No space left"):
        tum.write(path, np.arange(5.0), np.repeat(np.eye(4)[None], 5, 0))
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["lead.tum"]


def test_an_error_inside_the_block_deletes_the_temporary_file(tmp_path):
    with pytest.raises(RuntimeError):
        with atomic.replacing(tmp_path / "map.ply") as tmp:
            tmp.write_bytes(b"ply\nformat binary_little_endian 1.0\n")  # half a file, then a crash
            raise RuntimeError("killed")
    assert list(tmp_path.iterdir()) == []


def test_the_temporary_name_keeps_the_suffix_writers_go_by(tmp_path):
    tmp = atomic.temporary_name(tmp_path / "map.laz")
    assert tmp.suffix == ".laz" and tmp.parent == tmp_path and tmp.name.startswith(".")
    pointcloud.write_ply(tmp_path / "map.ply", np.zeros((3, 3)))
    assert pointcloud.read_ply(tmp_path / "map.ply").shape == (3, 3)


WRITERS = {"write_text", "write_bytes", "savefig", "export", "savetxt", "savez"}


def _writes_in_place(call: ast.Call, source: str) -> bool:
    """A call that writes a file (a writer method, np.savez, open for writing) other than to an
    atomic writer's temporary path (named ``tmp``) or through ``atomic``."""
    func = call.func
    name = func.attr if isinstance(func, ast.Attribute) else func.id if isinstance(func, ast.Name) else ""
    text = ast.get_source_segment(source, call) or ""
    if name == "open":
        mode = call.args[1] if len(call.args) > 1 else next((k.value for k in call.keywords if k.arg == "mode"), None)
        writes = isinstance(mode, ast.Constant) and isinstance(mode.value, str) and mode.value[:1] in "wa"
    else:
        writes = name in WRITERS
    return writes and "tmp" not in text and not text.startswith("atomic.")


def test_every_output_file_goes_through_the_atomic_writer():
    # A writer added later that writes in place would leave a half file on a crash.
    offenders = []
    for path in SRC.rglob("*.py"):
        if path.name == "atomic.py":
            continue
        source = path.read_text()
        for node in ast.walk(ast.parse(source)):
            if isinstance(node, ast.Call) and _writes_in_place(node, source):
                offenders.append(f"{path.relative_to(SRC)}:{node.lineno}: {ast.get_source_segment(source, node)}")
    # cli/simulation.py: w.export(out), the world's own writer (simulation/worlds); formats/checkpoint.py:
    # np.savez into memory, written with atomic.write_bytes.
    allowed = {"cli/simulation.py", "formats/checkpoint.py"}
    assert [o for o in offenders if o.split(":")[0] not in allowed] == []


def test_the_in_place_writer_check_finds_one():
    source = (
        "def f(path):\n    np.savetxt(\n        path, x)\n"
        "    with atomic.replacing(path) as tmp:\n        np.savetxt(\n            tmp, x)\n"
    )
    calls = [n for n in ast.walk(ast.parse(source)) if isinstance(n, ast.Call)]
    assert [c.lineno for c in calls if _writes_in_place(c, source)] == [2]


def _calls(tree: ast.AST) -> list[str]:
    names = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Call):
            f = node.func
            names.append(f.attr if isinstance(f, ast.Attribute) else getattr(f, "id", ""))
    return names


def test_no_module_evaluates_or_unpickles_anything_an_input_file_holds():
    for path in SRC.rglob("*.py"):
        tree = ast.parse(path.read_text())
        calls = _calls(tree)
        assert "eval" not in calls and "exec" not in calls, path
        for node in ast.walk(tree):
            if not isinstance(node, ast.Attribute) or not isinstance(node.value, ast.Name):
                continue
            owner, attr = node.value.id, node.attr
            if owner == "yaml":
                assert attr in ("safe_load", "safe_dump", "YAMLError"), f"{path}: yaml.{attr}"
            if owner == "pickle" and attr in ("load", "loads", "Unpickler"):
                assert path.name == "cycles.py", f"{path}: unpickles"
        for node in ast.walk(tree):  # NumPy files: never with pickled objects inside
            if (
                isinstance(node, ast.Call)
                and isinstance(node.func, ast.Attribute)
                and node.func.attr == "load"
                and getattr(node.func.value, "id", "") == "np"
            ):
                assert any(
                    k.arg == "allow_pickle" and getattr(k.value, "value", None) is False for k in node.keywords
                ), path


def test_the_only_unpickling_reads_our_own_child_process():
    # read_ahead's child parses the recording and pickles the Python objects it built; the
    # parent unpickles only that pipe, never bytes taken from an input file.
    text = (SRC / "datasets" / "cycles.py").read_text()
    assert re.findall(r"pickle\.loads?\(([^)]*)\)", text) == ["stdout"]
    assert "stdout = child.stdout\n" in text  # the pipe from read_ahead's own child


@pytest.mark.parametrize("name", ["../outside", "/etc/x", "a/b", "..", ""])
def test_robot_names_that_would_write_outside_the_output_folder_are_refused(name):
    from platoon_slam.config import validate_mapping
    from platoon_slam.errors import ConfigError

    with pytest.raises(ConfigError, match="lead"):
        validate_mapping({"lead": name}, "field.yaml")


def _outputs(folder: Path) -> dict:
    """Every output file's bytes; summary.json without its timings."""
    import json

    files = {p.name: p.read_bytes() for p in folder.iterdir() if p.is_file() and p.name != "summary.json"}
    summary = {
        k: v for k, v in json.loads((folder / "summary.json").read_text()).items() if not k.startswith("seconds")
    }
    return {**files, "summary": summary}


@pytest.mark.parametrize("method", ["graph", "platoon-icp"])
def test_killed_mid_run_and_resumed_gives_the_same_outputs(tmp_path, method):
    import os
    import signal
    import subprocess
    import sys
    import time

    from platoon_slam.config import validate
    from platoon_slam.simulation.run import simulate

    recording = tmp_path / "tube.mcap"
    simulate(validate({"seed": 3, "world": {"type": "lava-tube", "length": 60.0}}), recording)
    (tmp_path / "cfg.yaml").write_text(f"method: {method}\ncheckpoint_every: 3\n")
    command = [sys.executable, "-m", "platoon_slam.cli", "map", str(recording), "--config", str(tmp_path / "cfg.yaml")]
    subprocess.run(command + ["--out", str(tmp_path / "whole")], check=True, capture_output=True)

    run = subprocess.Popen(
        command + ["--out", str(tmp_path / "killed")],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    state = tmp_path / "killed" / "checkpoint" / "state.npz"
    deadline = time.time() + 300
    while not state.exists() and run.poll() is None and time.time() < deadline:
        time.sleep(0.05)
    time.sleep(float(np.random.default_rng().uniform(0.0, 1.5)))  # somewhere after the first checkpoint
    os.killpg(run.pid, signal.SIGKILL)  # the mapper and its reading child, as a flat battery would
    run.wait()
    assert state.exists(), "the run left no checkpoint"
    assert not (tmp_path / "killed" / "lead.tum").exists(), "the run finished before it was killed"
    subprocess.run(command + ["--out", str(tmp_path / "killed"), "--resume"], check=True, capture_output=True)
    assert not (tmp_path / "killed" / "checkpoint").exists()
    whole, resumed = _outputs(tmp_path / "whole"), _outputs(tmp_path / "killed")
    assert whole.keys() == resumed.keys()
    for name in whole:
        assert whole[name] == resumed[name], name


def test_a_checkpoint_of_another_run_is_refused(tmp_path):
    from platoon_slam.errors import PlatoonSlamError
    from platoon_slam.formats.checkpoint import Checkpointer

    Checkpointer(tmp_path, {"format": 1, "recording": "a.mcap", "bytes": 10, "config": "x"}, []).save(
        [], [], {"z": 0.0}
    )
    with pytest.raises(PlatoonSlamError, match="another run .*bytes"):
        Checkpointer(tmp_path, {"format": 1, "recording": "a.mcap", "bytes": 11, "config": "x"}, []).load()


def test_faults_are_injected_where_planned_and_the_mapper_notices_missing_panels(tmp_path):
    from platoon_slam.config import MappingConfig, validate
    from platoon_slam.datasets import Recording
    from platoon_slam.datasets.cycles import read_cycles
    from platoon_slam.mapper import map_recording
    from platoon_slam.simulation.faults import FaultPlan, inject
    from platoon_slam.simulation.run import simulate

    clean, faulty = tmp_path / "tube.mcap", tmp_path / "faulty.mcap"
    simulate(validate({"seed": 2, "world": {"type": "lava-tube", "length": 30.0}}), clean)
    where = inject(clean, faulty, FaultPlan(seed=4, panel_dropout=0.15, corrupt_scan=0.1, slip_bursts=0))
    assert where["panel_dropout"] and where["corrupt_scan"] and 0 not in where["panel_dropout"]
    with Recording(clean) as a, Recording(faulty) as b:
        before, after = list(read_cycles(a)), list(read_cycles(b))
    assert [c.index for c in before] == [c.index for c in after]
    for c0, c1 in zip(before, after):
        changed = [np.mean(s0.ranges != s1.ranges) for s0, s1 in zip(c0.sweep, c1.sweep)]
        if c0.index in where["corrupt_scan"]:
            assert all(0.3 < f < 0.5 for f in changed)  # 40 % garbage
        else:
            assert not any(changed)
        for scan in (c1.panel_scan_1, c1.panel_scan_2):
            if scan is not None:  # cycle 0 has no step 1
                blind = bool(np.isnan(scan.ranges[np.abs(scan.angles) < np.radians(30)]).all())
                assert blind == (c0.index in where["panel_dropout"])
    from platoon_slam.outputs.platoon import summary

    result = map_recording(faulty, MappingConfig())
    mapped = summary(result)
    assert mapped["cycles_without_step1_panel"] == mapped["cycles_without_step2_panel"] == where["panel_dropout"]
    assert mapped["faults_noticed"]["garbage_sweep"] == where["corrupt_scan"]
    # Blind, the follower's step came from its own scans, to within 5 cm and 0.5 degrees of the truth.
    from platoon_slam.evaluation.report import associate, ground_truth_poses
    from platoon_slam.geometry import se2
    from platoon_slam.geometry.se3 import planar

    with Recording(clean) as rec:
        truth = associate(np.array([c.stamp for c in result.cycles]), *ground_truth_poses(rec, "follower"))
    bridged = [t for t, c in enumerate(result.cycles) if c.measured.follower_icp is not None]
    assert [result.cycles[t].index for t in bridged] == where["panel_dropout"]
    for t in bridged:
        error = se2.to_xytheta(
            se2.inverse(planar(np.linalg.inv(truth[t - 1]) @ truth[t])) @ result.cycles[t].measured.follower_icp.T
        )
        assert np.hypot(*error[:2]) < 0.05 and abs(np.degrees(error[2])) < 0.5
    # ... and the lead's dead-reckoned steps were registered past the previous sweep too, as truly.
    with Recording(clean) as rec:
        lead = associate(np.array([c.stamp for c in result.cycles]), *ground_truth_poses(rec, "lead"))
    skipped = [t for t, c in enumerate(result.cycles) if c.measured.reg3d_skip is not None]
    dead_reckoned = [t for t, c in enumerate(result.cycles) if c.faults.seed_dead_reckoned]
    assert set(skipped) <= set(dead_reckoned) and len(skipped) >= len(dead_reckoned) / 2  # some overlap too little
    for t in skipped:
        error = np.linalg.inv(np.linalg.inv(lead[t - 2]) @ lead[t]) @ result.cycles[t].measured.reg3d_skip.T
        assert np.linalg.norm(error[:3, 3]) < 0.03


def test_garbage_returns_are_found_in_a_corrupted_sweep_and_none_in_a_clean_one(tmp_path):
    """The truth is the corruption itself: 40 % of each scan's ranges redrawn uniformly, as a
    failing laser or dust would. A true return is lost where both neighbouring rays are
    garbage (0.4^2 = 16 %); of the garbage, under 1 % may stay (the line test alone: ~3 %)."""
    import dataclasses

    from platoon_slam.config import MappingConfig, validate
    from platoon_slam.datasets import Recording
    from platoon_slam.datasets.cycles import read_cycles
    from platoon_slam.mapper import PlatoonMapper
    from platoon_slam.sensors import tilt_scan
    from platoon_slam.simulation.run import simulate

    simulate(validate({"seed": 1, "world": {"type": "lava-tube", "length": 6.0}}), tmp_path / "tube.mcap")
    with Recording(tmp_path / "tube.mcap") as rec:
        cycles = list(read_cycles(rec))[1:4]
    cfg, T_base_tilt = MappingConfig(), PlatoonMapper(MappingConfig()).T_base_tilt
    rng = np.random.default_rng(7)
    for cycle in cycles:
        clean = tilt_scan.sweep_to_base(cycle.sweep, T_base_tilt)
        assert not tilt_scan.garbage_returns(cycle.sweep, clean, cfg.lone_tolerance, cfg.garbage_fraction).any()
        corrupted, is_garbage = [], []
        for scan in cycle.sweep:
            ranges = np.array(scan.ranges, float)
            hit = rng.random(len(ranges)) < 0.4
            ranges[hit] = rng.uniform(scan.range_min, scan.range_max, hit.sum())
            valid = np.isfinite(ranges) & (ranges >= scan.range_min) & (ranges <= scan.range_max)
            with np.errstate(invalid="ignore"):  # rays that returned nothing
                is_garbage.append(~(np.abs(ranges - scan.ranges) <= 0.05)[valid])  # off the surface
            corrupted.append(dataclasses.replace(scan, ranges=ranges))
        is_garbage = np.concatenate(is_garbage)
        points = tilt_scan.sweep_to_base(corrupted, T_base_tilt)
        found = tilt_scan.garbage_returns(corrupted, points, cfg.lone_tolerance, cfg.garbage_fraction)
        assert np.mean(~found[is_garbage]) < 0.01
        assert np.mean(~found[~is_garbage]) > 0.80


def test_a_stuck_imu_slip_bursts_and_false_loop_candidates_are_noticed_by_cycle(tmp_path):
    """The injection plan is the truth: each fault is found where it was put, by consistency
    alone (repeated IMU readings; wheels against panels; proposed closures the sweeps refute)."""
    from platoon_slam.config import GraphConfig, LoopClosureConfig, MappingConfig, validate
    from platoon_slam.outputs.platoon import summary
    from platoon_slam.mapper import map_recording
    from platoon_slam.simulation.faults import FaultPlan, inject
    from platoon_slam.simulation.run import simulate

    clean, faulty = tmp_path / "tube.mcap", tmp_path / "faulty.mcap"
    simulate(validate({"seed": 3, "world": {"type": "lava-tube", "length": 30.0}}), clean)
    where = inject(
        clean,
        faulty,
        FaultPlan(seed=5, panel_dropout=0.0, corrupt_scan=0.0, slip_bursts=1, stuck_imu=0.1, false_closures=2),
    )
    assert len(where["false_closure"]) == 2 and where["stuck_imu"] and len(where["slip_burst"]) == 3
    assert all(later - earlier >= 15 for earlier, later in where["false_closure"])  # > 10 m apart in a straight tube
    cfg = MappingConfig(
        graph=GraphConfig(loop=LoopClosureConfig(candidates=[tuple(p) for p in where["false_closure"]]))
    )
    mapped = summary(map_recording(faulty, cfg))
    noticed = mapped["faults_noticed"]
    assert noticed["imu_stuck"] == where["stuck_imu"]
    assert noticed["wheel_slip"] == where["slip_burst"]
    proposed = [lc for lc in mapped["loop_closures"] if lc["reason"].startswith("proposed")]
    assert [[lc["earlier"], lc["later"]] for lc in proposed] == where["false_closure"]
    assert not any(lc["accepted"] for lc in proposed)
    clean_run = summary(map_recording(clean, MappingConfig()))
    assert "imu_stuck" not in clean_run["faults_noticed"] and "wheel_slip" not in clean_run["faults_noticed"]


def test_a_stuck_servo_an_imu_spike_and_lost_sweep_scans_are_noticed_by_cycle_and_bridged(tmp_path):
    """Against the injection plan: a sweep whose tilt readings froze is left out, its cycle
    kept, and the next sweep registered past it as truly as the truth allows; an attitude
    that moved while the lead stood still is left out; scans lost from a sweep are counted.
    The faulty run ends near the clean one."""
    from platoon_slam.config import MappingConfig, validate
    from platoon_slam.datasets import Recording
    from platoon_slam.datasets.cycles import read_cycles
    from platoon_slam.evaluation import metrics
    from platoon_slam.evaluation.report import associate, ground_truth_poses
    from platoon_slam.outputs.platoon import summary
    from platoon_slam.mapper import map_recording
    from platoon_slam.simulation.faults import FaultPlan, inject
    from platoon_slam.simulation.run import simulate

    clean, faulty = tmp_path / "tube.mcap", tmp_path / "faulty.mcap"
    simulate(validate({"seed": 1, "world": {"type": "lava-tube", "length": 40.0}}), clean)
    dropped = tmp_path / "dropped.mcap"
    lost_at = inject(
        clean, dropped, FaultPlan(seed=6, panel_dropout=0.0, corrupt_scan=0.0, slip_bursts=0, dropped_scans=0.1)
    )["dropped_scans"]
    with Recording(clean) as a, Recording(dropped) as b:
        pairs = list(zip(read_cycles(a), read_cycles(b)))
    lost = {c0.index: len(c0.sweep) - len(c1.sweep) for c0, c1 in pairs if len(c0.sweep) > len(c1.sweep)}
    assert sorted(lost) == lost_at
    assert {c.index: c.skipped_scans["missing from the sweep"] for _, c in pairs if c.skipped_scans} == lost
    where = inject(
        clean,
        faulty,
        FaultPlan(seed=6, panel_dropout=0.0, corrupt_scan=0.0, slip_bursts=0, stuck_servo=0.1, imu_spike=0.1),
    )
    assert where["stuck_servo"] and where["imu_spike"]
    result = map_recording(faulty, MappingConfig())
    noticed = summary(result)["faults_noticed"]
    assert noticed["imu_jumped"] == where["imu_spike"]
    assert [c.index for c in result.cycles if "servo stuck" in c.faults.skipped_scans] == where["stuck_servo"]
    assert [c.index for c in result.cycles] == list(range(len(result.cycles)))  # no cycle lost
    with Recording(clean) as rec:
        truth = associate(np.array([c.stamp for c in result.cycles]), *ground_truth_poses(rec, "lead"))
    for t, c in enumerate(result.cycles):
        if c.index in where["imu_spike"]:
            assert c.measured.roll_pitch is None
        if c.index - 1 in where["stuck_servo"] and not {c.index, c.index - 2} & set(where["stuck_servo"]):
            assert c.measured.reg3d_skip is not None  # the only registration that ties this step
            error = np.linalg.inv(np.linalg.inv(truth[t - 2]) @ truth[t]) @ c.measured.reg3d_skip.T
            assert np.linalg.norm(error[:3, 3]) < 0.03
    clean_result = map_recording(clean, MappingConfig())
    assert "imu_jumped" not in summary(clean_result)["faults_noticed"]
    assert not any(c.faults.skipped_scans for c in clean_result.cycles)
    ends = [metrics.end_error(r.trajectory("lead")[1], truth) for r in (clean_result, result)]
    assert ends[1] < ends[0] + 0.10


def test_a_stale_follower_scan_is_noticed_its_panel_left_out_and_the_step_bridged(tmp_path):
    """Against the recording itself (the cycles whose step-1 scan the injection replaced with
    the cycle before's): a stale follower scan, whose panel is where the lead was then (the gyro
    check lets most through), is noticed, as a repeat of one sent before or, back to back (the
    first one's original, never sent), by its walls, seen from where the follower stood a step
    before. Its panel is left out and the lead's step comes from the follower's own scans and
    its step-2 panel, to within 3 cm and 0.3 degrees of the truth."""
    from platoon_slam.config import MappingConfig, validate
    from platoon_slam.datasets import Recording
    from platoon_slam.datasets.cycles import read_cycles
    from platoon_slam.evaluation import metrics
    from platoon_slam.evaluation.report import associate, ground_truth_poses
    from platoon_slam.geometry import se2
    from platoon_slam.outputs.platoon import summary
    from platoon_slam.mapper import map_recording
    from platoon_slam.geometry.se3 import planar
    from platoon_slam.simulation.faults import FaultPlan, inject
    from platoon_slam.simulation.run import simulate

    clean, faulty = tmp_path / "tube.mcap", tmp_path / "faulty.mcap"
    simulate(validate({"seed": 1, "world": {"type": "lava-tube", "length": 40.0}}), clean)
    inject(clean, faulty, FaultPlan(seed=7, panel_dropout=0.0, corrupt_scan=0.0, slip_bursts=0, false_panel=0.15))
    with Recording(clean) as a, Recording(faulty) as b:
        pairs = list(zip(read_cycles(a), read_cycles(b)))
    stale = [
        c1.index
        for c0, c1 in pairs
        if c0.panel_scan_1 is not None
        and not np.array_equal(c0.panel_scan_1.ranges, c1.panel_scan_1.ranges, equal_nan=True)
    ]
    repeats, sent = [], []  # the step-1 scans equal to one sent before; every scan so far
    for _, c1 in pairs:
        if c1.panel_scan_1 is not None and any(np.array_equal(c1.panel_scan_1.ranges, r, equal_nan=True) for r in sent):
            repeats.append(c1.index)
        sent += [scan.ranges for scan in (c1.panel_scan_1, c1.panel_scan_2) if scan is not None]
    assert len(repeats) >= 3 and set(repeats) < set(stale)  # back-to-back ones are not repeats
    result, clean_result = map_recording(faulty, MappingConfig()), map_recording(clean, MappingConfig())
    assert summary(result)["faults_noticed"]["panel_scan_stale"] == stale
    assert "panel_scan_stale" not in summary(clean_result)["faults_noticed"]
    with Recording(clean) as rec:
        truth = associate(np.array([c.stamp for c in result.cycles]), *ground_truth_poses(rec, "lead"))
    for t, c in enumerate(result.cycles):
        if c.index in stale:
            assert c.measured.T_F_L_1 is None and c.faults.stale_scans == [1] and c.measured.follower_icp is not None
            error = se2.to_xytheta(
                se2.inverse(planar(np.linalg.inv(truth[t - 1]) @ truth[t]))
                @ planar(np.linalg.inv(result.cycles[t - 1].poses.T3_world_lead) @ c.poses.T3_world_lead)
            )
            assert np.hypot(*error[:2]) < 0.03 and abs(np.degrees(error[2])) < 0.3
    ends = [metrics.end_error(r.trajectory("lead")[1], truth) for r in (clean_result, result)]
    assert ends[1] < ends[0] + 0.05


def test_a_follower_scan_sent_again_is_a_repeat_and_a_fresh_one_is_not():
    """A scan's ranges sent again (restamped) are a repeat for the last REPEAT_MEMORY scans;
    another scan of the same scene, with the laser's noise, never is."""
    from dataclasses import replace

    from platoon_slam.mapper.checks import REPEAT_MEMORY, RepeatedScans
    from platoon_slam.types import LaserScan

    rng = np.random.default_rng(0)
    scene = np.linspace(1.0, 4.0, 681)

    def scan(stamp):
        return LaserScan(stamp, "follower/laser", -2.0, 0.006, 0.02, 5.6, scene + rng.normal(0, 0.01, 681))

    repeats, first = RepeatedScans(), scan(0.0)
    assert not repeats.seen(first)
    assert not repeats.seen(scan(1.0))
    assert repeats.seen(replace(first, stamp=2.0))
    for k in range(REPEAT_MEMORY):
        assert not repeats.seen(scan(3.0 + k))
    assert not repeats.seen(replace(first, stamp=30.0))  # forgotten by now


def test_a_dead_reckoned_step_without_a_registration_starts_where_the_one_two_back_puts_it():
    """The graph's initial values (mapper.initial_values.follow_registrations): cycle 3's lead was
    dead-reckoned 0.8 m off (wheel slip), its sweep could not register to the previous one (left
    out) but did to the one two back; cycles 3-5 start at the true poses, each follower kept
    where it was relative to its lead."""
    from platoon_slam.geometry import se3
    from platoon_slam.mapper import CycleEstimate, CyclePoses
    from platoon_slam.mapper.initial_values import follow_registrations
    from platoon_slam.registration.icp3d import Registration3D

    truth = [se3.from_xyz_rpy(1.0 * k, 0.1 * k * k, 0.02 * k, 0.0, 0.01, 0.05 * k) for k in range(6)]
    behind = se3.from_xyz_rpy(-1.0, 0.1, 0.0, 0.0, 0.0, 0.02)  # each follower, seen from its lead
    slipped = se3.from_xyz_rpy(0.8, 0.0, 0.0, 0.0, 0.0, 0.0)
    cycles = []
    for k, lead in enumerate(truth):
        estimated = lead if k < 3 else truth[2] @ slipped @ se3.inverse(truth[2]) @ lead  # 3-5 chained from it
        c = CycleEstimate(k, float(k), CyclePoses(np.eye(3), np.eye(3), 0.0))
        c.poses.set3(estimated, estimated @ behind)
        cycles.append(c)
    cycles[3].faults.seed_dead_reckoned = True
    cycles[3].measured.reg3d_skip = Registration3D(
        se3.inverse(truth[1]) @ truth[3], True, 5, 0.01, 500, 0.45, np.eye(6)
    )
    follow_registrations(cycles)
    for c, lead in zip(cycles, truth):
        np.testing.assert_allclose(c.poses.T3_world_lead, lead, atol=1e-9)
        np.testing.assert_allclose(se3.inverse(c.poses.T3_world_lead) @ c.poses.T3_world_follower, behind, atol=1e-9)


def test_the_gyro_drift_is_learnt_from_the_panels(tmp_path):
    """The estimated yaw drift matches the gyro's against the ground truth (simulated: a
    constant rate per run, here 0.5 degrees a cycle)."""
    from platoon_slam.config import MappingConfig, validate
    from platoon_slam.datasets import Recording
    from platoon_slam.datasets.cycles import read_cycles
    from platoon_slam.evaluation.report import associate, ground_truth_poses
    from platoon_slam.geometry import rotations
    from platoon_slam.mapper import PlatoonMapper
    from platoon_slam.simulation.run import simulate

    path = tmp_path / "tube.mcap"
    simulate(
        validate({"seed": 6, "world": {"type": "lava-tube", "length": 60.0}, "imu": {"yaw_drift_deg_per_min": 5.0}}),
        path,
    )  # a worse AHRS than the default's
    mapper = PlatoonMapper(MappingConfig())
    with Recording(path) as rec:
        cycles = list(read_cycles(rec))
        truth = associate(np.array([c.stamp for c in cycles]), *ground_truth_poses(rec, "lead"))
    for cycle in cycles:
        mapper.process(cycle)
    mapper.finish()
    true_yaw = np.array([rotations.to_rpy(T[:3, :3])[2] for T in truth])
    gyro = np.array([c.imu_yaw["lead"] for c in cycles])
    seconds = np.diff([c.stamp for c in cycles])
    true_rate = np.mean(np.angle(np.exp(1j * (np.diff(gyro) - np.diff(true_yaw)))) / seconds)
    per_cycle = np.degrees(np.median(seconds))
    assert abs(true_rate) * per_cycle > 0.3  # a drift worth learning
    assert abs(mapper.state.gyro.rate["lead"] - true_rate) * per_cycle < 0.2


def _heading_check(step: int, measured_deg: float) -> bool:
    from platoon_slam.config import MappingConfig
    from platoon_slam.datasets.cycles import Cycle
    from platoon_slam.geometry import se2
    from platoon_slam.mapper.checks import HeadingGate
    from platoon_slam.mapper.state import MapperState
    from platoon_slam.mapper.steps import PanelSteps
    from platoon_slam.platoon.meter import PanelMeter

    cfg = MappingConfig()
    # Three robot steps ago the lead was seen straight ahead; since then (gyros) the lead turned
    # 60 degrees left and the follower 20 degrees left by the end of step 2, 0 by step 1.
    state = MapperState(
        prev_yaw={"lead": 0.0, "follower": 0.0}, heading=HeadingGate(se2.from_xytheta(1.0, 0.0, 0.0), 0.0, 0.0, 3)
    )
    cycle = Cycle(7, imu_yaw={"lead": np.radians(60), "follower": np.radians(20)})
    yaws = PanelSteps(cfg, PanelMeter(cfg), follower_scans=False).yaws_at(cycle, state, step)
    return state.heading.refusal(se2.from_xytheta(1.0, 0.0, np.radians(measured_deg)), *yaws, cfg) is None


def test_a_panel_heading_is_checked_against_the_last_accepted_one_and_both_gyros():
    # Relative heading = lead's minus follower's: after step 2, 60 - 20 = 40 degrees.
    assert _heading_check(2, 40.0) and _heading_check(2, 41.0)
    assert not _heading_check(2, 40.0 + 90.0) and not _heading_check(2, 40.0 - 30.0)
    # In step 1 the follower has not moved yet: 60 - 0.
    assert _heading_check(1, 60.0) and not _heading_check(1, 40.0)
