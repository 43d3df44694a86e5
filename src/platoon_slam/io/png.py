"""A minimal PNG writer (8-bit RGB, zlib) so that maps can be looked at without extra packages."""

from __future__ import annotations

import struct
import zlib
from pathlib import Path

import numpy as np

from ..errors import PlatoonSlamError
from . import atomic


def _chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)


def write_png(path: Path | str, rgb: np.ndarray) -> None:
    """Write an (H, W, 3) uint8 image."""
    rgb = np.ascontiguousarray(rgb, dtype=np.uint8)
    h, w, _ = rgb.shape
    raw = b"".join(b"\x00" + rgb[row].tobytes() for row in range(h))  # filter type 0 per row
    data = (b"\x89PNG\r\n\x1a\n" + _chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0))
            + _chunk(b"IDAT", zlib.compress(raw, 6)) + _chunk(b"IEND", b""))
    try:
        atomic.write_bytes(path, data)
    except OSError as err:
        raise PlatoonSlamError(f"{path}: cannot write image ({err.strerror})") from None
