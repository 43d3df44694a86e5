"""Cooperative localisation's folder: each robot's trajectory (TUM), summary.json with each robot's
error against the data set's Vicon poses, and the manifest."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from .. import __version__
from ..datasets.mrclam import DataSet
from ..formats import atomic, manifest, tum
from ..geometry import se2
from ..modes.cooperative import Localisation, errors
from ..modes.result import COOPERATIVE


def write_outputs(result: Localisation, data: DataSet, out, overwrite: bool = False) -> dict[str, Path]:
    """robotK.tum (K = 1...: the data set's numbering; seconds on its clock, z = 0), summary.json
    and the manifest; another run's outputs in ``out`` are refused, or replaced with ``overwrite``."""
    out = Path(out)
    manifest.prepare(out, overwrite)
    paths = {}
    for r, poses in enumerate(result.poses, start=1):
        paths[f"robot{r}"] = out / f"robot{r}.tum"
        tum.write(paths[f"robot{r}"], result.stamps, np.array([se2.from_xytheta(*p) for p in poses]))
    paths["summary"] = out / "summary.json"
    atomic.write_text(paths["summary"], json.dumps(summary(result, data), indent=2) + "\n")
    paths["manifest"] = manifest.start(out, paths, COOPERATIVE, str(data.path))
    return paths


def summary(result: Localisation, data: DataSet) -> dict:
    return {
        "mode": COOPERATIVE,
        "version": __version__,
        "data_set": str(data.path),
        "robots": len(result.poses),
        "ticks": len(result.stamps),
        "measurements_used": result.measurements,
        "rms_error_against_vicon": [
            {"robot": r, "position_m": position, "heading_deg": heading}
            for r, (position, heading) in enumerate(errors(result, data), start=1)
        ],
        "seconds_total": result.seconds,
    }
