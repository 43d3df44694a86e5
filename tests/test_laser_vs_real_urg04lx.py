"""The laser model against real Hokuyo URG-04LX logs (Mines ParisTech CoreSLAM exp1/exp2).

The statistics need no ground truth (neighbouring beams only), so a simulated scan set and
the real logs are compared directly: random noise on smooth surfaces per range band, invalid
readings there, and the rates of mixed pixels and lost returns at depth edges.
"""

import os
from pathlib import Path

import numpy as np
import pytest

from platoon_slam.config import validate
from platoon_slam.datasets import Recording, urg04lx
from platoon_slam.errors import RecordingError
from platoon_slam.evaluation.laser_statistics import compute
from platoon_slam.simulation.run import simulate

SHARED = Path(os.environ.get("PLATOON_SLAM_SHARED_DATA", Path(__file__).resolve().parents[2] / "shared" / "data"))
DATA = SHARED / "urg04lx"
needs_data = pytest.mark.skipif(not (DATA / "exp1.dat").is_file(), reason=f"real URG-04LX logs not found in {DATA}")


@pytest.fixture(scope="module")
def real_stats():
    logs = [urg04lx.read(DATA / f"exp{i}.dat") for i in (1, 2)]
    return compute(np.vstack([log.ranges for log in logs]))


@pytest.fixture(scope="module")
def simulated_stats(tmp_path_factory):
    scans = []
    for world in ("hallway", "lava-tube"):
        path = tmp_path_factory.mktemp("sim") / f"{world}.mcap"
        simulate(validate({"world": {"type": world}, "platoon": {"cycles": 10}}), path)
        with Recording(path) as rec:
            scans += [s.ranges for s in rec.laser_scans("lead")]
    return compute(np.array(scans))


@needs_data
def test_real_logs_have_the_urg04lx_geometry():
    log = urg04lx.read(DATA / "exp1.dat")
    assert log.ranges.shape == (756, 682)
    assert np.degrees(log.angles[-1] - log.angles[0]) == pytest.approx(239.4, abs=0.1)
    valid = log.ranges[np.isfinite(log.ranges)]
    assert valid.min() >= 0.02 and valid.max() < 5.6  # returns beyond the 4 m spec exist


@needs_data
def test_simulated_noise_matches_real_urg04lx(real_stats, simulated_stats):
    for band, real in real_stats.noise_sigma.items():
        assert simulated_stats.noise_sigma[band] == pytest.approx(real, rel=0.35), band


@needs_data
def test_simulated_invalid_and_edge_rates_match_real_urg04lx(real_stats, simulated_stats):
    assert simulated_stats.edges > 300 and real_stats.edges > 10_000
    assert simulated_stats.invalid_on_smooth == pytest.approx(real_stats.invalid_on_smooth, rel=0.5)
    assert simulated_stats.mixed_at_edges == pytest.approx(real_stats.mixed_at_edges, rel=0.5)
    assert simulated_stats.invalid_at_edges == pytest.approx(real_stats.invalid_at_edges, rel=0.6)


def test_reader_on_a_small_log_and_malformed_lines(tmp_path):
    fields = ["1000000", "0", "10", "12"] + ["0"] * 20 + ["1500"] * 341 + ["7"] + ["0"] * 340 + ["0"]
    good = tmp_path / "a.dat"
    good.write_text(" ".join(fields) + "\n")
    log = urg04lx.read(good)
    assert log.stamps[0] == 1.0 and list(log.encoders[0]) == [10, 12]
    assert np.nanmax(log.ranges) == 1.5 and np.isnan(log.ranges[0, 341]) and np.isnan(log.ranges[0, -1])
    bad = tmp_path / "b.dat"
    bad.write_text(" ".join(fields[:-5]) + "\n")
    with pytest.raises(RecordingError, match=r"b.dat:1: expected 707 fields"):
        urg04lx.read(bad)
