"""Stamps as integer nanoseconds from the recording to every file written: the stamps in the
trajectories, the poses MCAP and the exports are the recording's own, to the nanosecond."""

import gzip

import numpy as np
import pytest
from mcap.reader import make_reader
from typer.testing import CliRunner

from platoon_slam import stamps
from platoon_slam.cli import app
from platoon_slam.datasets import Recording

runner = CliRunner()


def test_text_and_nanoseconds_convert_exactly():
    assert stamps.from_text("1767225601.1") == 1_767_225_601_100_000_000
    assert stamps.to_text(1_767_225_601_100_000_000) == "1767225601.100000000"
    assert stamps.from_text("0.000000001") == 1 and stamps.to_text(1) == "0.000000001"
    assert stamps.to_text(-1_500_000_000) == "-1.500000000"
    assert f"{1767225601.1:.9f}" == "1767225601.099999905"  # why float seconds will not do
    for ns in np.random.default_rng(0).integers(0, 2**62, 1000):
        assert stamps.from_text(stamps.to_text(int(ns))) == ns
    with pytest.raises(ValueError):
        stamps.from_text("nan")


def _first_field(path):
    return [line.split()[0] for line in path.read_text().splitlines() if line and not line.startswith("#")]


def test_every_written_stamp_is_the_recordings(tmp_path):
    bag, out = tmp_path / "tube.mcap", tmp_path / "m"
    assert runner.invoke(app, ["simulate", "lava-tube", "--length", "8", "--out", str(bag)]).exit_code == 0
    assert runner.invoke(app, ["map", str(bag), "--out", str(out)]).exit_code == 0
    assert runner.invoke(app, ["export", str(out)]).exit_code == 0
    with Recording(bag) as rec:  # the stamps the lead's scans carry, as their headers say
        recorded = {stamps.from_msg(msg.header.stamp) for _, _, msg in rec.messages(["/lead/scan"])}
    for robot in ("lead", "follower"):
        written = _first_field(out / f"{robot}.tum")
        assert written and all(
            stamps.from_text(t) in recorded and t == stamps.to_text(stamps.from_text(t)) for t in written
        )
        times = (out / f"{robot}.kitti.times").read_text().split()
        assert times == written
    with open(out / "poses.mcap", "rb") as f:
        for schema, channel, message, decoded in _decoded(f):
            headers = [t.header for t in decoded.transforms] if channel.topic == "/tf" else [decoded.header]
            for header in headers:  # a /tf message's transforms carry the stamps
                ns = header.stamp.sec * 10**9 + header.stamp.nanosec
                assert ns == message.log_time and ns in recorded


def _decoded(f):
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)
    for schema, channel, message in make_reader(f).iter_messages():
        yield schema, channel, message, store.deserialize_cdr(message.data, schema.name)


def test_a_carmen_logs_stamps_are_written_as_the_log_has_them(tmp_path):
    lines = []
    for k in range(60):
        x = 0.1 * k
        lines.append(f"ODOM {x:.6f} 0 0 0 0 0 {1234.000001 + k * 0.1:.6f} host 0")
        ranges = " ".join(f"{2.0 + 0.3 * np.sin(a * 7 + x):.3f}" for a in np.linspace(0, np.pi, 181))
        lines.append(f"FLASER 181 {ranges} {x:.6f} 0 0 {x:.6f} 0 0 {1234.050001 + k * 0.1:.6f} host 0")
    with gzip.open(tmp_path / "corridor.log.gz", "wt") as f:
        f.write("\n".join(lines) + "\n")
    res = runner.invoke(app, ["map", str(tmp_path / "corridor.log.gz"), "--out", str(tmp_path / "m")])
    assert res.exit_code == 0, res.output
    logged = [line.split()[-3] for line in lines if line.startswith("FLASER")]
    assert _first_field(tmp_path / "m" / "robot.tum") == [stamps.to_text(stamps.from_text(t)) for t in logged]
    assert _first_field(tmp_path / "m" / "reference.tum") == _first_field(tmp_path / "m" / "robot.tum")
