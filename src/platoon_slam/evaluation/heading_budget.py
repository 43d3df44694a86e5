"""Where the heading goes: each step's heading change as every source measured it, against the
truth a simulated recording holds.

A platoon cycle's lead step (lead(t-1) -> lead(t)) is measured by the panels (the follower, where
it stood, saw the lead before and after its step: ``T_F_L_2(t-1)^-1 T_F_L_1(t)``), by the 2D
slice ICP, by the 3D registration of the sweeps and by the lead's gyro over its move; the
solution is what the graph made of them.
A source's heading error in a step is the heading change it implies in the world (from the
true pose before the step) minus the true one. A random walk of σ per step over n steps ends
≈ σ √n off in heading, and the lateral error grows with the path (σ 0.06° over 1,175 steps of
0.85 m: ≈ 21 m at 1 km).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

import numpy as np

from ..config import GraphConfig, MappingConfig
from ..datasets import Recording
from ..datasets.cycles import read_cycles
from ..geometry import se2, se3
from ..graph.platoon_graph3d import gyro_sigmas
from ..mapper import MappingResult
from ..mapper.sweep import without_garbage, without_robots
from ..mounts import T_base_tilt
from ..platoon.error_model import panel_sigmas
from .report import associate, ground_truth_poses

SOURCES = ("panels", "slice ICP", "registration 3D", "gyro", "solution")


@dataclass
class HeadingErrors:
    """One source's heading errors (rad) and the true heading changes of the same steps."""

    steps: np.ndarray  # the cycle index ending each step
    errors: np.ndarray
    true_turns: np.ndarray
    assumed: np.ndarray  # the heading σ the graph gives each step's factor (NaN: none)

    def summary(self) -> dict:
        """Mean, σ, lag-1 autocorrelation and correlation with the true turn (degrees)."""
        e = self.errors
        return {
            "steps": int(len(e)),
            "mean_deg": math.degrees(float(np.mean(e))) if len(e) else None,
            "sigma_deg": math.degrees(float(np.std(e))) if len(e) > 1 else None,
            "lag1": _correlation(e[:-1], e[1:]),
            "with_turn": _correlation(e, self.true_turns),
            "sum_deg": math.degrees(float(np.sum(e))),
            # RMS of the σ the graph assumes: beside sigma_deg, whether its factors are honest
            "assumed_sigma_deg": _rms_deg(self.assumed),
        }


def sweeps_at_true_poses(recording: Path, cfg: MappingConfig = MappingConfig()) -> Iterator[tuple]:
    """Each cycle's lead sweep as the mapper prepares it (garbage and the robots dropped, the
    follower where it truly is), in the lead's base frame, with the lead's true pose: the
    registration's input without the estimator's errors."""
    T_base = T_base_tilt(cfg.platform)
    with Recording(recording) as rec:
        lead, follower = ground_truth_poses(rec, cfg.lead), ground_truth_poses(rec, cfg.follower)
        for cycle in read_cycles(rec, cfg.lead, cfg.follower):
            TL, TF = (associate(np.array([cycle.stamp]), *gt)[0] for gt in (lead, follower))
            rel = se3.inverse(TF) @ TL
            T_F_L = se2.from_xytheta(rel[0, 3], rel[1, 3], math.atan2(rel[1, 0], rel[0, 0]))
            yield TL, without_robots(without_garbage(cycle, cfg, T_base)[0], cfg, T_F_L)


def _rms_deg(sigmas: np.ndarray) -> float | None:
    finite = sigmas[np.isfinite(sigmas)]
    return math.degrees(float(np.sqrt(np.mean(finite**2)))) if len(finite) else None


def _correlation(a: np.ndarray, b: np.ndarray) -> float | None:
    if len(a) < 3 or np.std(a) == 0 or np.std(b) == 0:
        return None
    return float(np.corrcoef(a, b)[0, 1])


def _yaw(T3: np.ndarray) -> float:
    return math.atan2(T3[1, 0], T3[0, 0])


def _planar_turn(T2: np.ndarray) -> float:
    """The heading change of a planar step (the panels' and the slice ICP's: levelled frames)."""
    return math.atan2(T2[1, 0], T2[0, 0])


def _wrap(angle: np.ndarray) -> np.ndarray:
    return (angle + np.pi) % (2 * np.pi) - np.pi


def _panel_sigma(cfg: GraphConfig, T_F_L_2: np.ndarray, T_F_L_1: np.ndarray) -> float:
    """The lead step's heading σ from the two panel factors that make it."""
    return math.hypot(panel_sigmas(cfg.panel, T_F_L_2)[1], panel_sigmas(cfg.panel, T_F_L_1)[1])


def _registration_sigma(cfg: GraphConfig, information: np.ndarray) -> float:
    """The heading (rotation about the body's z) σ of a 3D registration's factor, before its
    robust kernel: the information deflated as the graph deflates it."""
    return math.sqrt(np.linalg.inv(cfg.registration_information_scale * information)[2, 2])


def heading_errors(result: MappingResult, true_lead: np.ndarray) -> dict[str, HeadingErrors]:
    """Each source's per-step heading errors; ``true_lead``: the lead's true SE(3) pose at each
    cycle's stamp. Steps a source did not measure (a panel missed, a registration not used) are
    left out of its errors."""
    cycles, cfg = result.cycles, result.config.graph
    _, estimated = result.trajectory(result.config.lead)
    measured: dict[str, list[tuple[int, float, float, float]]] = {name: [] for name in SOURCES}
    for t in range(1, len(cycles)):
        start = true_lead[t - 1]
        truth = _yaw(true_lead[t]) - _yaw(start)
        before, now = cycles[t - 1].measured, cycles[t].measured
        if before.T_F_L_2 is not None and now.T_F_L_1 is not None:
            turn = _planar_turn(se2.inverse(before.T_F_L_2) @ now.T_F_L_1)
            measured["panels"].append((t, turn, truth, _panel_sigma(cfg, before.T_F_L_2, now.T_F_L_1)))
        if now.icp is not None and now.icp_used:
            measured["slice ICP"].append((t, _planar_turn(now.icp.T), truth, math.nan))
        if now.reg3d is not None and now.reg3d_used:  # from the true start, the heading it leads to
            turn = _yaw(start @ now.reg3d.T) - _yaw(start)
            measured["registration 3D"].append((t, turn, truth, _registration_sigma(cfg, now.reg3d.information)))
        gyro = now.gyro_turns.get("lead")
        if gyro is not None:
            turn = _yaw(start @ se3.from_rt(gyro.rotation, np.zeros(3))) - _yaw(start)
            measured["gyro"].append((t, turn, truth, float(gyro_sigmas(cfg, gyro)[2])))
        turn = _yaw(estimated[t]) - _yaw(estimated[t - 1])
        measured["solution"].append((t, turn, truth, math.nan))
    out = {}
    for name, rows in measured.items():
        if not rows:
            continue
        steps, turns, truths, assumed = (np.array(column) for column in zip(*rows))
        out[name] = HeadingErrors(steps.astype(int), _wrap(turns - truths), _wrap(truths), assumed)
    return out
