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
        return [(channel.topic, message.log_time, message.data) for _, channel, message in make_reader(f).iter_messages()]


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
    assert recovered is not None and recovered.bytes == len(cut.read_bytes()) and recovered.bytes_read <= recovered.bytes
    assert 0 < len(kept) == recovered.messages <= len(whole)
    if fraction < 0.9:  # cut through the messages (else through the index after them: nothing lost)
        assert len(kept) < len(whole)
    # What is kept is what was written before the damage: the whole recording's first messages,
    # in the order they were written (whole chunks; the chunk cut through is lost).
    assert kept == whole[: len(kept)]
    assert recovered.seconds_kept == pytest.approx((kept[-1][1] - kept[0][1]) * 1e-9)


def test_a_cut_recording_is_mapped_and_its_maps_cycles_are_the_whole_runs(tube, tmp_path, monkeypatch):
    from platoon_slam.pipeline import map_recording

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
        res = subprocess.run([sys.executable, "-m", "platoon_slam.cli", "map", str(cut), "--out", str(tmp_path / "m"),
                              "--overwrite", "--method", "platoon"], capture_output=True, text=True, env=env)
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
