"""The follower's measurement of the lead: its panel found in one scan, as the relative pose of
the two robots' base frames (paper Sec. 3.2)."""

from __future__ import annotations

import logging
from typing import Optional

import numpy as np

from .. import mounts
from ..config import MappingConfig
from ..geometry import se2, se3
from ..types import LaserScan
from . import panel
from .measurement import relative_pose

log = logging.getLogger(__name__)


class PanelMeter:
    """T_follower_lead from a follower scan, with the mounts of the configuration."""

    def __init__(self, cfg: MappingConfig):
        self.width, self.detector = cfg.panel.width, cfg.detector
        self.T_base_laser2d = se3.planar(mounts.T_base_tilt(cfg.platform))  # the panel scans are taken at tilt 0
        self.T_base_panel2d = se3.planar(mounts.T_base_panel(cfg.panel))

    def measure(
        self, scan: Optional[LaserScan], predicted_T_F_L: Optional[np.ndarray], widen: bool = True
    ) -> Optional[np.ndarray]:
        """T_follower_lead from one follower scan, or None when the panel is not found; a
        prediction narrows the search to where the panel should be. With ``widen`` a panel not
        found there is searched for further out, then anywhere (where no other panel can be in
        view: a pair's follower sees only the lead's)."""
        if scan is None:
            return None
        predicted = None
        if predicted_T_F_L is not None:  # where the panel face should be, in the laser frame
            T = se2.inverse(self.T_base_laser2d) @ predicted_T_F_L @ self.T_base_panel2d
            predicted = T[:2, 2]
        det = self.detector
        obs = panel.detect(scan.ranges, scan.angles, self.width, det, predicted)
        if obs is None and predicted is not None and widen:
            # The prediction is a hint (wheel odometry on sand is poor): look again, wider.
            wide = det.model_copy(update={"gate": det.wide_gate})
            obs = panel.detect(scan.ranges, scan.angles, self.width, wide, predicted)
            if obs is None:
                # Wheels that spun (a slip burst) can put the prediction metres off: the best
                # panel-shaped face anywhere, which the gyro check then has to agree with.
                obs = panel.detect(scan.ranges, scan.angles, self.width, det, None)
            if obs is not None:
                log.info(
                    "panel found %.2f m from its predicted position", float(np.linalg.norm(obs.centre - predicted))
                )
        if obs is None:
            return None
        return relative_pose(obs, self.T_base_laser2d, self.T_base_panel2d)
