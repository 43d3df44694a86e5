"""Recordings as files other tools read: zstd-compressed MCAP chunks read alike by rosbags and by
the mcap library, and a recording cut short (a power loss) read and mapped up to its damage."""

import json

import numpy as np
import pytest
from mcap.reader import make_reader

from platoon_slam.config import MappingConfig, validate
from platoon_slam.datasets import Recording
from platoon_slam.errors import RecordingError
from platoon_slam.simulation.run import simulate


@pytest.fixture(scope="module")
def tube(tmp_path_factory):
    path = tmp_path_factory.mktemp("files") / "tube.mcap"
    simulate(validate({"seed": 5, "world": {"type": "lava-tube", "length": 10.0}}), path)
    return path


def _mcap_messages(path):
    with open(path, "rb") as f:
        return [
            (channel.topic, message.log_time, message.data) for _, channel, message in make_reader(f).iter_messages()
        ]


def test_chunks_are_zstd_and_both_readers_see_the_same_messages(tube, tmp_path):
    with open(tube, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary.chunk_indexes and {c.compression for c in summary.chunk_indexes} == {"zstd"}
    theirs = _mcap_messages(tube)
    with Recording(tube) as rec:
        ours = [(conn.topic, stamp, bytes(raw)) for conn, stamp, raw in rec.reader.messages()]
    assert sorted(ours) == sorted(theirs) and len(theirs) > 1000
    plain = tmp_path / "plain.mcap"
    simulate(validate({"seed": 5, "world": {"type": "lava-tube", "length": 10.0}}), plain, compression="none")
    with open(plain, "rb") as f:
        assert {c.compression for c in make_reader(f).get_summary().chunk_indexes} == {""}
    assert sorted(_mcap_messages(plain)) == sorted(theirs)  # the same run, byte for byte, either way
    assert tube.stat().st_size < plain.stat().st_size / 3


@pytest.mark.parametrize("fraction", [0.35, 0.7, 0.995])
def test_a_recording_cut_short_is_read_up_to_its_damage(tube, tmp_path, fraction, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    data = tube.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * fraction)])
    whole = _mcap_messages(tube)
    with Recording(cut) as rec:
        kept = [(conn.topic, stamp, bytes(raw)) for conn, stamp, raw in rec.reader.messages()]
        recovered = rec.recovered
    assert (
        recovered is not None and recovered.bytes == len(cut.read_bytes()) and recovered.bytes_read <= recovered.bytes
    )
    assert 0 < len(kept) == recovered.messages <= len(whole)
    if fraction < 0.9:  # cut through the messages (else through the index after them: nothing lost)
        assert len(kept) < len(whole)
    # What is kept is what was written before the damage: the whole recording's first messages,
    # in the order they were written (whole chunks; the chunk cut through is lost).
    assert kept == whole[: len(kept)]
    assert recovered.seconds_kept == pytest.approx((kept[-1][1] - kept[0][1]) * 1e-9)


def test_a_cut_recording_is_mapped_and_its_maps_cycles_are_the_whole_runs(tube, tmp_path, monkeypatch):
    from platoon_slam.mapper import map_recording

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    data = tube.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * 0.6)])
    cfg = MappingConfig(method="platoon-icp")
    whole, part = map_recording(tube, cfg), map_recording(cut, cfg)
    assert 2 <= len(part.cycles) < len(whole.cycles) and part.recovered is not None
    n = len(part.cycles) - 1  # the last cycle may have lost its end to the damage
    np.testing.assert_array_equal(part.trajectory("lead")[1][:n], whole.trajectory("lead")[1][:n])


def test_the_map_command_says_what_a_cut_recording_kept(tube, tmp_path):
    import os
    import subprocess
    import sys

    cut = tmp_path / "cut.mcap"
    cut.write_bytes(tube.read_bytes()[: int(tube.stat().st_size * 0.6)])
    env = {**os.environ, "XDG_CACHE_HOME": str(tmp_path / "cache")}
    for _ in range(2):  # the second time from the recovered copy kept in the cache: said again
        res = subprocess.run(
            [
                sys.executable,
                "-m",
                "platoon_slam.cli",
                "map",
                str(cut),
                "--out",
                str(tmp_path / "m"),
                "--overwrite",
                "--method",
                "platoon",
            ],
            capture_output=True,
            text=True,
            env=env,
        )
        assert res.returncode == 0, res.stderr
        assert "warning: " in res.stderr and "was cut short" in res.stderr and "messages" in res.stderr
    summary = json.loads((tmp_path / "m" / "summary.json").read_text())
    assert summary["recording_cut_short"]["messages"] > 0


def test_a_recording_cut_before_its_first_chunk_says_so(tube, tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(tube.read_bytes()[:2000])
    with pytest.raises(RecordingError, match="cut.mcap: cut short before its first whole chunk"):
        with Recording(cut):
            pass


def _transforms(path):
    """(parent, child, stamp ns, (4, 4)) of every transform on /tf and /tf_static, and which are static."""
    from rosbags.highlevel import AnyReader

    from platoon_slam.geometry import rotations, se3

    out = []
    with AnyReader([path]) as reader:
        conns = [c for c in reader.connections if c.topic in ("/tf", "/tf_static")]
        for conn, _, raw in reader.messages(connections=conns):
            for t in reader.deserialize(raw, conn.msgtype).transforms:
                r, p = t.transform.rotation, t.transform.translation
                pose = se3.from_rt(rotations.from_quaternion([r.x, r.y, r.z, r.w]), np.array([p.x, p.y, p.z]))
                out.append(
                    (
                        t.header.frame_id,
                        t.child_frame_id,
                        t.header.stamp.sec * 10**9 + t.header.stamp.nanosec,
                        pose,
                        conn.topic == "/tf_static",
                    )
                )
    return out


def _lookup(transforms, target, source, ns):
    """target <- source at ``ns``, from the latest transform of each link at or before it (static
    ones at any time), walking from the source up its parents as tf2 does."""
    pose, frame = np.eye(4), source
    while frame != target:
        links = [t for t in transforms if t[1] == frame and (t[4] or t[2] <= ns)]
        assert links, f"no transform to {frame} at {ns}"
        parent, _, _, link, _ = max(links, key=lambda t: (t[4], t[2]))
        pose, frame = link @ pose, parent
    return pose


def test_scans_fall_into_the_map_through_the_recorded_transforms_alone(tube, tmp_path):
    from scipy.spatial import cKDTree

    from platoon_slam import stamps
    from platoon_slam.formats import pointcloud, tum
    from platoon_slam.outputs.platoon import write_outputs
    from platoon_slam.mapper import map_recording

    from rosbags.highlevel import AnyReader

    with AnyReader([tube]) as reader:  # /tf_static is offered latched, as `ros2 bag record` keeps it
        static = [c for c in reader.connections if c.topic == "/tf_static"]
        assert static and static[0].ext.offered_qos_profiles[0].durability.name == "TRANSIENT_LOCAL"
    out = tmp_path / "m"
    write_outputs(map_recording(tube, MappingConfig()), out)
    transforms = _transforms(tube) + _transforms(out / "poses.mcap")
    lead_stamps, lead_poses = tum.read(out / "lead.tum", nanoseconds=True)
    cloud = cKDTree(pointcloud.read_ply(out / "map.ply"))
    with Recording(tube) as rec:
        scans = [(stamps.from_msg(m.header.stamp), m) for _, _, m in rec.messages(["/lead/scan"])]
    for ns, pose in zip(lead_stamps[::3], lead_poses[::3]):  # the base, at each cycle: the map's pose
        np.testing.assert_allclose(_lookup(transforms, "map", "lead/base_link", ns), pose, atol=1e-6)
    distances = []
    for ns, msg in scans[::7]:
        if ns < lead_stamps[0]:
            continue
        r = np.asarray(msg.ranges, float)
        a = msg.angle_min + msg.angle_increment * np.arange(len(r))
        ok = np.isfinite(r) & (r > 0.3)
        local = np.column_stack([r[ok] * np.cos(a[ok]), r[ok] * np.sin(a[ok]), np.zeros(ok.sum()), np.ones(ok.sum())])
        in_map = (_lookup(transforms, "map", msg.header.frame_id, ns) @ local.T).T[:, :3]
        distances.append(cloud.query(in_map)[0])
    # The scans resolved through /tf_static, /tf (odometry, the tilt joint) and map -> odom lie on the
    # map the mapper built from them: within its 5 cm voxels.
    assert len(distances) > 20 and np.median(np.concatenate(distances)) < 0.03
