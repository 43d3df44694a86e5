"""Binary little-endian PLY and binary PCD point clouds (x y z float32), read and write.

Both are the formats CloudCompare, Open3D, PCL, MeshLab and Foxglove open.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import PlatoonSlamError
from . import atomic


def _write_bytes(path: Path, header: str, points: np.ndarray) -> None:
    try:
        atomic.write_bytes(path, header.encode("ascii") + np.ascontiguousarray(points, dtype="<f4").tobytes())
    except OSError as err:
        raise PlatoonSlamError(f"{path}: cannot write point cloud ({err.strerror})") from None


def write_ply(path: Path | str, points: np.ndarray) -> None:
    header = (
        f"ply\nformat binary_little_endian 1.0\ncomment platoon-slam map\nelement vertex {len(points)}\n"
        "property float x\nproperty float y\nproperty float z\nend_header\n"
    )
    _write_bytes(Path(path), header, points)


def write_pcd(path: Path | str, points: np.ndarray) -> None:
    n = len(points)
    header = (
        "# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\n"
        f"TYPE F F F\nCOUNT 1 1 1\nWIDTH {n}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\nDATA binary\n"
    )
    _write_bytes(Path(path), header, points)


def _split_header(path: Path, end_marker: bytes) -> tuple[list[str], bytes]:
    try:
        raw = Path(path).read_bytes()
    except OSError as err:
        raise PlatoonSlamError(f"{path}: cannot read point cloud ({err.strerror})") from None
    cut = raw.find(end_marker)
    if cut < 0:
        raise PlatoonSlamError(f"{path}: no header end ('{end_marker.decode().strip()}') found")
    cut += len(end_marker)
    return raw[:cut].decode("ascii", "replace").splitlines(), raw[cut:]


def _count(path, text, field: str) -> int:
    """The header's point count: a whole number, at least 0."""
    if text is None or not text.isdigit() or len(text) > 12:
        raise PlatoonSlamError(f"{path}: the header's {field} is {text!r}; expected the number of points")
    return int(text)


def _points(path, body: bytes, n: int) -> np.ndarray:
    if len(body) < n * 12:
        raise PlatoonSlamError(f"{path}: header promises {n} points, data holds {len(body) // 12}")
    return np.frombuffer(body[: n * 12], dtype="<f4").reshape(n, 3).astype(np.float64)


def read_ply(path: Path | str) -> np.ndarray:
    """Points of a binary little-endian PLY with float x, y, z as its only vertex properties."""
    lines, body = _split_header(Path(path), b"end_header\n")
    if not lines or lines[0] != "ply" or "format binary_little_endian 1.0" not in lines:
        raise PlatoonSlamError(f"{path}: expected a binary little-endian PLY file")
    props = [ln.split()[-1] for ln in lines if ln.startswith("property")]
    if props != ["x", "y", "z"] or not all("float" in ln for ln in lines if ln.startswith("property")):
        raise PlatoonSlamError(f"{path}: expected float x, y, z vertex properties, found {props}")
    counts = [ln.split()[-1] for ln in lines if ln.startswith("element vertex")]
    return _points(path, body, _count(path, counts[0] if counts else None, "element vertex"))


def read_pcd(path: Path | str) -> np.ndarray:
    lines, body = _split_header(Path(path), b"DATA binary\n")
    fields = dict((ln.split(maxsplit=1) + [""])[:2] for ln in lines if ln.strip() and not ln.startswith("#"))
    if fields.get("FIELDS") != "x y z" or fields.get("TYPE") != "F F F":
        raise PlatoonSlamError(f"{path}: expected binary PCD with float fields x y z")
    return _points(path, body, _count(path, fields.get("POINTS"), "POINTS"))
