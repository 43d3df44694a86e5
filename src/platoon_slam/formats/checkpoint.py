"""Checkpoints of a mapping run, so that a run killed part-way (a flat battery, SIGKILL) resumes
where it stopped and ends with the same map and trajectories, bit for bit, as a run that was
never interrupted.

A checkpoint folder holds chunks (``cycles_FIRST_LAST.npz``: the cycle estimates, and the
map parts made since the previous chunk: the graph's closed blocks of sweeps, or the scans the
other methods place as they go) and
``state.npz`` (the mapper's carry-over state, the chunks written so far, and what the run was:
the recording's size and the configuration). Each file is written atomically and the state
only after its chunk, so a kill at any moment leaves the previous consistent checkpoint.
Values are stored as JSON inside the .npz beside NumPy arrays (``allow_pickle=False``):
reading a checkpoint never runs code from the file, and only the project's own record types
are rebuilt from it.
"""

from __future__ import annotations

import dataclasses
import io
import json
import logging
from pathlib import Path
from typing import Any, Iterable

import numpy as np

from ..errors import PlatoonSlamError
from . import atomic

log = logging.getLogger(__name__)
FORMAT = 6  # 4: the mapper's state is one record; 5: a cycle's poses, measurements and faults apart; 6: gyro turns


class _Packer:
    """Values to JSON, with arrays set aside for the .npz."""

    def __init__(self) -> None:
        self.arrays: dict[str, np.ndarray] = {}

    def pack(self, v: Any) -> Any:
        if isinstance(v, np.ndarray):
            key = f"a{len(self.arrays)}"
            self.arrays[key] = v
            return {"array": key}
        if dataclasses.is_dataclass(v):
            return {
                "record": type(v).__name__,
                "fields": {f.name: self.pack(getattr(v, f.name)) for f in dataclasses.fields(v)},
            }
        if isinstance(v, tuple):
            return {"tuple": [self.pack(x) for x in v]}
        if isinstance(v, list):
            return [self.pack(x) for x in v]
        if isinstance(v, dict):
            return {"dict": [[k, self.pack(x)] for k, x in v.items()]}
        if isinstance(v, (np.floating, np.integer, np.bool_)):
            return v.item()
        if v is None or isinstance(v, (bool, int, float, str)):
            return v
        raise TypeError(f"cannot store a {type(v).__name__} in a checkpoint")


def _unpack(v: Any, arrays, types: dict[str, type]) -> Any:
    if isinstance(v, list):
        return [_unpack(x, arrays, types) for x in v]
    if not isinstance(v, dict):
        return v
    if "array" in v:
        return arrays[v["array"]]
    if "tuple" in v:
        return tuple(_unpack(x, arrays, types) for x in v["tuple"])
    if "dict" in v:
        return {k: _unpack(x, arrays, types) for k, x in v["dict"]}
    kind = types.get(str(v.get("record")))
    if kind is None:
        raise PlatoonSlamError(f"unknown record type {v.get('record')!r}")
    return kind(**{k: _unpack(x, arrays, types) for k, x in v["fields"].items()})


def _write(path: Path, value: Any) -> None:
    packer = _Packer()
    text = json.dumps(packer.pack(value)).encode("utf-8")
    buffer = io.BytesIO()
    arrays = {"json": np.frombuffer(text, np.uint8), **packer.arrays}
    np.savez(buffer, **arrays)  # type: ignore[arg-type]  # numpy's stub: **arrays could be allow_pickle
    atomic.write_bytes(path, buffer.getvalue())


def _read(path: Path, types: dict[str, type]) -> Any:
    try:
        with np.load(path, allow_pickle=False) as stored:
            arrays = dict(stored)
        return _unpack(json.loads(arrays.pop("json").tobytes().decode("utf-8")), arrays, types)
    except (OSError, ValueError, KeyError, TypeError, EOFError) as err:
        raise PlatoonSlamError(f"{path}: damaged checkpoint ({type(err).__name__}: {err})") from None


def identity(recording: Path, config_text: str) -> dict:
    """What a checkpoint must match to be resumed: the same recording and configuration."""
    path = Path(recording)
    size = sum(p.stat().st_size for p in path.rglob("*") if p.is_file()) if path.is_dir() else path.stat().st_size
    return {"format": FORMAT, "recording": path.name, "bytes": size, "config": config_text}


class Checkpointer:
    """Writes a run's checkpoints to ``folder`` (see the module's text); ``types`` are the
    record types (dataclasses) its values may hold, the only ones it rebuilds."""

    def __init__(self, folder: Path, run: dict, types: Iterable[type]):
        self.folder, self.run = Path(folder), run
        self.types = {t.__name__: t for t in types}
        self.chunks: list[str] = []
        self.saved = self.saved_parts = 0  # cycles and map parts in the chunks

    def save(self, cycles: list, map_parts: list, mapper_state: dict) -> None:
        """``cycles`` and ``map_parts``: everything so far (only what is new is written)."""
        self.folder.mkdir(parents=True, exist_ok=True)
        new = cycles[self.saved :]
        if new:
            name = f"cycles_{new[0].index:06d}_{new[-1].index:06d}.npz"
            _write(self.folder / name, {"cycles": new, "map_parts": map_parts[self.saved_parts :]})
            self.chunks.append(name)
            self.saved, self.saved_parts = len(cycles), len(map_parts)
        _write(self.folder / "state.npz", {"run": self.run, "chunks": self.chunks, "mapper": mapper_state})
        log.info("checkpoint: %d cycles in %s", self.saved, self.folder)

    def load(self) -> tuple[list, list, dict]:
        """The cycles, map parts and mapper state of the last checkpoint; an error if it is
        another run's."""
        if not (self.folder / "state.npz").is_file():
            raise PlatoonSlamError(f"{self.folder}: no checkpoint to resume from")
        state = _read(self.folder / "state.npz", self.types)
        if state.get("run") != self.run:
            differs = sorted(k for k in self.run if state.get("run", {}).get(k) != self.run[k])
            raise PlatoonSlamError(
                f"{self.folder}: the checkpoint is of another run ({', '.join(differs)} differ); "
                "map without --resume, or into another folder"
            )
        chunks = [_read(self.folder / name, self.types) for name in state["chunks"]]
        cycles = [c for chunk in chunks for c in chunk["cycles"]]
        parts = [p for chunk in chunks for p in chunk["map_parts"]]
        self.chunks, self.saved, self.saved_parts = list(state["chunks"]), len(cycles), len(parts)
        return cycles, parts, state["mapper"]
