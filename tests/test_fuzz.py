"""Every reader against damaged input (issue 7): seed files of each format, written here and,
where ../shared/data is present, cut from the real data sets, then truncated, bit-flipped and
edited line by line, plus text that hypothesis makes up. A reader must return or raise the
project's own error naming the file, within a few seconds, without a memory blow-up; the
number of cases run is printed (pytest -s) and asserted."""

import gzip
import os
import resource
import signal
from pathlib import Path

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from platoon_slam.config import read_yaml, validate, validate_mapping
from platoon_slam.datasets import Recording
from platoon_slam.datasets.cycles import read_cycles
from platoon_slam.simulation.run import simulate
from platoon_slam.datasets import carmen, g2o, threedtk, urg04lx
from platoon_slam.datasets.g2o import Edge2D, Edge3D, PoseGraph2D, PoseGraph3D
from platoon_slam.errors import PlatoonSlamError
from platoon_slam.geometry import se3
from platoon_slam.formats import pointcloud, tum

SHARED = Path(os.environ.get("PLATOON_SLAM_SHARED_DATA", Path(__file__).resolve().parents[2] / "shared" / "data"))
CASE_SECONDS = 10
MUTANTS = 120  # per seed file
PEAK_MB = 2500  # the whole run, this process


def _config(path):
    return validate_mapping(read_yaml(path), str(path))


def _cycles(path):
    with Recording(path) as rec:
        return list(read_cycles(rec))


def _carmen_seed(path: Path) -> None:
    ranges = " ".join(f"{2 + np.sin(k / 9):.3f}" for k in range(181))
    lines = ["# log", "PARAM robot_front_laser_max 81.9 x 0"]
    for k in range(6):
        lines.append(f"ODOM {0.1 * k:.3f} 0 0 0 0 0 {k}.0 host {k}.0")
        lines.append(f"FLASER 181 {ranges} {0.1 * k:.3f} 0 0 {0.1 * k:.3f} 0 0 {k}.5 host {k}.5")
    path.write_text("\n".join(lines) + "\n")


def _urg_seed(path: Path) -> None:
    rows = [
        " ".join(
            [str(100000 * k), "0", str(100 * k), str(110 * k)]
            + ["0"] * 20
            + [str(1000 + j) for j in range(682)]
            + ["0"]
        )
        for k in range(4)
    ]
    path.write_text("\n".join(rows) + "\n")


def _seeds(folder: Path) -> list[tuple[str, Path, object]]:
    """(name, seed file, reader) for every format we read."""
    rng = np.random.default_rng(0)
    out = []

    def add(name, reader):
        out.append((name, folder / name, reader))

    poses = np.repeat(np.eye(4)[None], 10, 0)
    poses[:, 0, 3] = np.arange(10)
    tum.write(folder / "run.tum", np.arange(10) * 0.1, poses)
    add("run.tum", tum.read)
    pointcloud.write_ply(folder / "map.ply", rng.normal(0, 1, (40, 3)))
    add("map.ply", pointcloud.read_ply)
    pointcloud.write_pcd(folder / "map.pcd", rng.normal(0, 1, (40, 3)))
    add("map.pcd", pointcloud.read_pcd)
    g2o.write(
        folder / "graph2d.g2o",
        PoseGraph2D(
            {k: np.array([k, 0.0, 0.0]) for k in range(4)},
            [Edge2D(k, k + 1, np.array([1.0, 0, 0]), np.eye(3)) for k in range(3)],
        ),
        {k: np.array([k, 0.0, 0.0]) for k in range(4)},
    )
    add("graph2d.g2o", g2o.read)
    T = {k: se3.from_rt(np.eye(3), (k, 0.0, 0.0)) for k in range(3)}
    g2o.write(folder / "graph3d.g2o", PoseGraph3D(T, [Edge3D(k, k + 1, T[1], np.eye(6)) for k in range(2)]), T)
    add("graph3d.g2o", g2o.read)
    _carmen_seed(folder / "room.log")
    add("room.log", carmen.read)
    with gzip.open(folder / "room.log.gz", "wb") as f:
        f.write((folder / "room.log").read_bytes())
    add("room.log.gz", carmen.read)
    _urg_seed(folder / "exp.dat")
    add("exp.dat", urg04lx.read)
    np.savetxt(folder / "scan000.3d", rng.normal(0, 500, (150, 3)), fmt="%.3f")
    add("scan000.3d", threedtk.read_points)
    (folder / "scan000.pose").write_text("10 20 30\n1 2 3\n")
    add("scan000.pose", threedtk.read_pose)
    simulate(
        validate({"world": {"type": "sandpit", "path_length": 5.0}, "platoon": {"cycles": 1}}), folder / "run.mcap"
    )
    add("run.mcap", _cycles)
    (folder / "mapping.yaml").write_text(
        "method: graph\nlead: lead\ngraph:\n  loop:\n    radius_m: 4.0\nsingle_robot:\n  max_range: 30\n"
    )
    add("mapping.yaml", _config)
    if (SHARED / "carmen").is_dir():  # real files, cut to a size that keeps the run short
        real = [
            ("aces.log", SHARED / "carmen" / "aces-corrected.log.gz", carmen.read, 160),
            ("exp1.dat", SHARED / "urg04lx" / "exp1.dat", urg04lx.read, 6),
            ("manhattan.g2o", SHARED / "g2o" / "manhattan.g2o", g2o.read, 200),
        ]
        for name, source, reader, lines in real:
            opener = gzip.open if source.suffix == ".gz" else open
            with opener(source, "rt") as f:
                (folder / name).write_text("".join(next(f) for _ in range(lines)))
            add(name, reader)
    return out


def _mutants(data: bytes, rng: np.random.Generator):
    """Truncations, bit flips, and edits of whole lines and fields."""
    n = len(data)
    for cut in [0, 1, n // 2, n - 1, *rng.integers(0, n, 20)]:
        yield f"truncated at {cut}", data[:cut]
    for _ in range(40):
        b = bytearray(data)
        for pos in rng.integers(0, n, rng.integers(1, 9)):
            b[pos] ^= 1 << int(rng.integers(0, 8))
        yield "bits flipped", bytes(b)
    lines = data.split(b"\n")
    nasty = [b"nan", b"inf", b"-1", b"1e309", b"99999999999999999999", b"", b"x", b"\xff\xfe", b"0" * 5000]
    for _ in range(MUTANTS - 64):
        edited = list(lines)
        k = int(rng.integers(0, len(edited)))
        kind = int(rng.integers(0, 4))
        if kind == 0:
            del edited[k]
        elif kind == 1:
            edited.insert(k, edited[k])
        elif kind == 2:
            fields = edited[k].split(b" ")
            fields[int(rng.integers(0, len(fields)))] = nasty[int(rng.integers(0, len(nasty)))]
            edited[k] = b" ".join(fields)
        else:
            fields = edited[k].split(b" ")
            edited[k] = b" ".join(fields[: int(rng.integers(0, len(fields) + 1))])
        yield "line edited", b"\n".join(edited)


class _Hang(Exception):
    pass


def _alarm(signum, frame):
    raise _Hang()


def _failure(reader, path: Path, label: str):
    """None if the reader returned or refused the file by name; else what went wrong."""
    signal.signal(signal.SIGALRM, _alarm)
    signal.alarm(CASE_SECONDS)
    try:
        reader(path)
    except PlatoonSlamError as err:
        if path.name not in str(err):
            return f"{path.name} {label}: the error does not name the file: {err}"
    except _Hang:
        return f"{path.name} {label}: no answer in {CASE_SECONDS} s"
    except Exception as err:  # noqa: BLE001 - the point of the test
        return f"{path.name} {label}: {type(err).__name__}: {str(err)[:120]}"
    finally:
        signal.alarm(0)
    return None


def test_every_reader_survives_truncated_flipped_and_edited_files(tmp_path):
    cases, failures = 0, {}
    seeds = _seeds(tmp_path)
    for name, seed, reader in seeds:
        data = seed.read_bytes()
        reader(seed)  # the seed itself reads
        rng = np.random.default_rng(len(data))
        for label, mutant in _mutants(data, rng):
            target = tmp_path / "mutant" / name
            target.parent.mkdir(exist_ok=True)
            target.write_bytes(gzip.compress(mutant) if name.endswith(".gz") and label != "bits flipped" else mutant)
            failure = _failure(reader, target, label)
            if failure:  # one example of each kind of failure
                failures.setdefault(failure.split(":")[0] + failure.split(":")[1][:40], failure)
            cases += 1
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"{cases} damaged files read, peak memory {peak_mb:.0f} MB")
    assert list(failures.values()) == [], "\n".join(failures.values())
    assert cases == MUTANTS * len(seeds) and len(seeds) >= 12 and peak_mb < PEAK_MB


TOKENS = [
    "nan",
    "inf",
    "FLASER ",
    "ODOM ",
    "ROBOTLASER1 ",
    "VERTEX_SE2 ",
    "EDGE_SE2 ",
    "VERTEX_SE3:QUAT ",
    "EDGE_SE3:QUAT ",
    "ply\n",
    "format binary_little_endian 1.0\n",
    "element vertex ",
    "end_header\n",
    "FIELDS x y z\n",
    "POINTS ",
    "DATA binary\n",
    "graph:\n  ",
    "method: ",
    "lead: ",
    "1e309 ",
]
READERS = {
    "run.tum": tum.read,
    "map.ply": pointcloud.read_ply,
    "map.pcd": pointcloud.read_pcd,
    "graph.g2o": g2o.read,
    "room.log": carmen.read,
    "exp.dat": urg04lx.read,
    "scan000.3d": threedtk.read_points,
    "scan000.pose": threedtk.read_pose,
    "mapping.yaml": _config,
}


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    name=st.sampled_from(sorted(READERS)),
    text=st.lists(st.sampled_from(list("0123456789.-e +\n:{}[]#") + TOKENS), max_size=200).map("".join),
)
def test_made_up_text_is_read_or_refused_by_name(tmp_path, name, text):
    path = tmp_path / name
    path.write_text(text)
    assert _failure(READERS[name], path, "made-up text") is None
