"""A map folder's manifest (manifest.json): the run that made the folder, and every file it and
the commands after it (mesh, export, view, evaluate) wrote. It holds no sizes, hashes or times,
so the same run gives the same manifest, byte for byte.

A folder never mixes two runs: before `map` writes into a folder, `prepare` refuses a folder
that holds another run's outputs, or with ``overwrite`` removes them — the files its manifest
lists, and, for folders written before manifests existed, the files our commands are known to
write. Files of the user's own that are neither are left alone.
"""

from __future__ import annotations

import json
import logging
import re
import shutil
from pathlib import Path

from ..errors import PlatoonSlamError
from . import atomic

log = logging.getLogger(__name__)
MANIFEST = "manifest.json"
FORMAT = 1
CHECKPOINT = "checkpoint"
# What our commands write into a map folder (robots' trajectories match *.tum, *.kitti...).
_KNOWN = re.compile(
    r"^(map(_top|_ascii)?\.(ply|pcd|png|las|laz|bt|mcap)|poses\.mcap|graph\.g2o|config\.yaml|"
    r"summary\.json|evaluation\.json|view\.html|mesh\.(ply|obj|stl)|cross_sections\.(csv|png|svg)|"
    r"floor\.(pgm|yaml)|map_top\.svg|[A-Za-z0-9_-]+\.(tum|kitti|kitti\.times))$"
)


def read(folder: Path | str) -> dict:
    """The folder's manifest, or an empty one."""
    path = Path(folder) / MANIFEST
    if not path.is_file():
        return {}
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as err:
        raise PlatoonSlamError(f"{path}: not a readable manifest ({err})") from None
    return data if isinstance(data, dict) else {}


def previous_outputs(folder: Path | str) -> list[str]:
    """Names of the files in ``folder`` that an earlier run or command of ours wrote."""
    folder = Path(folder)
    if not folder.is_dir():
        return []
    listed = set(read(folder).get("files", {}))
    present = {p.name for p in folder.iterdir() if p.is_file()}
    found = (listed & present) | {name for name in present if _KNOWN.match(name)}
    return sorted(found | ({MANIFEST} if MANIFEST in present else set()))


def check(folder: Path | str, overwrite: bool) -> None:
    """Refuse ``folder`` for a new run if it holds another run's outputs and ``overwrite`` is not
    given: called before the work, so a refusal costs nothing."""
    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise PlatoonSlamError(f"{folder}: not a folder (the output folder of the run)")
    found = previous_outputs(folder)
    if found and not overwrite:
        shown = ", ".join(found[:6]) + (f" and {len(found) - 6} more" if len(found) > 6 else "")
        raise PlatoonSlamError(
            f"{folder}: holds another run's outputs ({shown}); give --overwrite to replace them, or another --out"
        )


def prepare(folder: Path | str, overwrite: bool) -> None:
    """Make ``folder`` ready for a new run's outputs (``check``, then remove the earlier run's):
    called when the new outputs are ready to be written, so a run that fails keeps the old ones."""
    folder = Path(folder)
    check(folder, overwrite)
    found = previous_outputs(folder)
    for name in found:
        (folder / name).unlink(missing_ok=True)
    if found:
        log.info("%s: removed %d files of the previous run", folder, len(found))
    atomic.make_folder(folder)


def drop_checkpoint(folder: Path | str) -> None:
    shutil.rmtree(Path(folder) / CHECKPOINT, ignore_errors=True)


def start(folder: Path | str, paths: dict, mode: str, source: str) -> Path:
    """The manifest of a new run in ``folder`` that wrote ``paths`` (key -> file) from ``source``."""
    from .. import __version__

    folder = Path(folder)
    data = {
        "format": FORMAT,
        "tool": "platoon-slam",
        "version": __version__,
        "mode": mode,
        "source": str(source),
        "files": {},
    }
    return _write(folder, data, paths, "map")


def add(folder: Path | str, paths: dict, command: str) -> Path:
    """Record in the folder's manifest the files ``command`` wrote into it (files elsewhere are not
    the folder's)."""
    folder = Path(folder)
    data = read(folder) or {"format": FORMAT, "tool": "platoon-slam", "files": {}}
    return _write(folder, data, paths, command)


def _write(folder: Path, data: dict, paths: dict, command: str) -> Path:
    files = data.setdefault("files", {})
    for path in paths.values():
        path = Path(path)
        if path.parent.resolve() == folder.resolve() and path.is_file():
            files[path.name] = {"by": command}
    data["files"] = dict(sorted(files.items()))
    return atomic.write_text(folder / MANIFEST, json.dumps(data, indent=2) + "\n")
