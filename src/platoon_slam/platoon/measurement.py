"""Relative pose of the robot ahead from its panel (paper Sec. 3.2).

The paper reduces the panel's points to a mean relative position [dx, dy] -> [rho, alpha] and
a heading difference phi from the slope of the line fitted to them. We keep those quantities
(``PaperMeasurement``) and also compose the exact SE(2) relative pose of the two robots'
base frames, including where the laser sits on the follower and the panel on the lead, which
the paper's equations leave out.

Bearing convention: in code, angles are REP-103 (0 straight ahead, positive to the left). The
paper's alpha is measured so that alpha = pi/2 is straight ahead (its Eq. 1 subtracts pi/2):
alpha_paper = alpha_rep103 + pi/2. ``paper_bearing`` is the one place that converts.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..geometry import se2
from .panel import PanelObservation

PANEL_THICKNESS = 0.01  # the face the laser sees lies half of this behind the panel frame


def paper_bearing(alpha_rep103: float) -> float:
    """REP-103 bearing (0 ahead) -> the paper's alpha (pi/2 ahead)."""
    return alpha_rep103 + math.pi / 2


@dataclass(frozen=True)
class PaperMeasurement:
    rho: float  # mean relative range (m)
    alpha: float  # mean relative bearing, the paper's convention (pi/2 ahead)
    phi: float  # heading of the robot ahead relative to the observer (rad)


def paper_quantities(obs: PanelObservation) -> PaperMeasurement:
    """[rho_bar, alpha_bar, phi] exactly as Sec. 3.2 defines them, from the laser-frame points."""
    mean = obs.points.mean(axis=0)
    phi = math.atan2(obs.normal[1], obs.normal[0])
    return PaperMeasurement(float(np.hypot(*mean)), paper_bearing(math.atan2(mean[1], mean[0])), phi)


def relative_pose(obs: PanelObservation, T_base_laser: np.ndarray, T_base_panel: np.ndarray) -> np.ndarray:
    """T_observer_ahead (SE(2)) between the two base frames.

    T_observer_ahead = T_base_laser @ T_laser_panel @ inv(T_base_panel), where T_laser_panel
    puts the panel frame at the face centre (moved back by half the thickness) with its x axis
    along the face normal (the panel faces backwards, toward the observer).
    """
    phi = math.atan2(obs.normal[1], obs.normal[0])
    centre = obs.centre + 0.5 * PANEL_THICKNESS * obs.normal
    T_laser_panel = se2.from_xytheta(centre[0], centre[1], phi)
    return T_base_laser @ T_laser_panel @ se2.inverse(T_base_panel)
