"""`datasets.open` tells every kind of data apart by content, never by name, and every kind has
the mode that maps it."""

from __future__ import annotations

import pytest

from platoon_slam import datasets, modes
from platoon_slam.errors import RecordingError


def _write(path, text: str | bytes):
    path.parent.mkdir(parents=True, exist_ok=True)
    (path.write_bytes if isinstance(text, bytes) else path.write_text)(text)
    return path


CASES = {
    "mcap": (lambda d: _write(d / "run.log", b"\x89MCAP0\r\n" + bytes(8)), datasets.Kind.bag),
    "ros1": (lambda d: _write(d / "run.data", b"#ROSBAG V2.0\n" + bytes(8)), datasets.Kind.bag),
    "rosbag2": (
        lambda d: _write(d / "bag" / "metadata.yaml", "rosbag2_bagfile_information: {}\n").parent,
        datasets.Kind.bag,
    ),
    "carmen": (
        lambda d: _write(d / "log.txt", "# a comment\nODOM 1.0 2.0 0.1 0 0 0 12.5 host 12.5\n"),
        datasets.Kind.carmen,
    ),
    "urg04lx": (lambda d: _write(d / "exp.txt", " ".join(["1"] * 707) + "\n"), datasets.Kind.urg04lx),
    "3dtk": (lambda d: _write(d / "scans" / "scan000.3d", "0 0 0\n").parent, datasets.Kind.threedtk),
    "mrclam": (
        lambda d: (
            (_write(d / "m" / "Barcodes.dat", "1 5\n"), _write(d / "m" / "newRobot1_Odometry.txt", "0 0 0\n"))[0].parent
        ),
        datasets.Kind.mrclam,
    ),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_each_kind_is_recognised_by_its_content(tmp_path, case):
    make, kind = CASES[case]
    path = make(tmp_path)
    dataset = datasets.open(path)
    assert dataset == datasets.Dataset(path, kind)


def test_every_kind_has_a_mode():
    assert set(modes.MODULES) == set(datasets.Kind)


@pytest.mark.parametrize(
    "make, message",
    [
        (lambda d: d / "missing.mcap", "no such file or folder"),
        (lambda d: _write(d / "empty.mcap", b""), "the file is empty"),
        (lambda d: _write(d / "notes.mcap", "hello\n"), "not a ROS bag"),
        (lambda d: _write(d / "folder" / "readme.txt", "x").parent, "no Barcodes.dat with newRobotK_*.txt (MR.CLAM)"),
    ],
)
def test_what_is_none_of_them_is_named_in_one_line(tmp_path, make, message):
    path = make(tmp_path)
    with pytest.raises(
        RecordingError, match=message.replace("(", r"\(").replace(")", r"\)").replace("*", r"\*")
    ) as err:
        datasets.open(path)
    assert str(path) in str(err.value) and "\n" not in str(err.value)
