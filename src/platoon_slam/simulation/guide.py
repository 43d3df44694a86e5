"""The simulator's operator: steps the platoon along the world's centreline.

It sees the true poses, as a person steering real robots by eye would; it never feeds the
recording, only the motion commands.
"""

from __future__ import annotations

import math
from typing import Optional

import numpy as np

from ..config import PlatoonConfig
from ..geometry import se2
from ..platoon.procedure import Motion
from ..geometry.polyline import resample_polyline

END_MARGIN = 0.4  # keep the platoon this far from the ends of an open path (m)


class CentrelineGuide:
    def __init__(self, centreline: np.ndarray, closed: bool, cfg: PlatoonConfig, true_pose):
        self.cfg = cfg
        self.closed = closed
        self.pts = resample_polyline(centreline[:, :2], 0.05, closed=closed)
        seg = np.linalg.norm(np.diff(np.vstack([self.pts, self.pts[:1]]) if closed else self.pts, axis=0), axis=1)
        self.s = np.concatenate([[0.0], np.cumsum(seg)])
        self.total = float(self.s[-1])
        self.true_pose = true_pose  # index -> [x, y, yaw]
        self.count = cfg.robots
        if closed:
            lead_s, self.end = 0.0, self.total
        else:
            lead_s = END_MARGIN + (self.count - 1) * cfg.follow_gap
            self.end = self.total - END_MARGIN
            if lead_s + 0.5 * cfg.lead_step > self.end:
                raise ValueError(
                    f"the path ({self.total:.1f} m) is too short for {self.count} robots {cfg.follow_gap} m apart"
                )
        self.arc = [lead_s - i * cfg.follow_gap for i in range(self.count)]

    def point(self, s: float) -> np.ndarray:
        if self.closed:
            s = s % self.total
            pts = np.vstack([self.pts, self.pts[:1]])
        else:
            s = float(np.clip(s, 0.0, self.total))
            pts = self.pts
        return np.array([np.interp(s, self.s, pts[:, 0]), np.interp(s, self.s, pts[:, 1])])

    def heading(self, s: float) -> float:
        a, b = self.point(s - 0.1), self.point(s + 0.1)
        return math.atan2(b[1] - a[1], b[0] - a[0])

    def start_poses(self, yaw: float | None = None) -> list[tuple[float, ...]]:
        """Each robot on the centreline (robot 0, the lead, furthest ahead), facing ``yaw`` or
        along the path."""
        return [(*self.point(s), self.heading(s) if yaw is None else yaw) for s in self.arc]

    def _motion_to(self, index: int, target: np.ndarray) -> Motion:
        x, y, yaw = self.true_pose(index)
        dx, dy = target[0] - x, target[1] - y
        return Motion(float(se2.wrap_angle(math.atan2(dy, dx) - yaw)), math.hypot(dx, dy))

    def lead_motion(self) -> Optional[Motion]:
        remaining = self.end - self.arc[0]
        if remaining < 0.3 * self.cfg.lead_step:
            return None
        self.arc[0] += min(self.cfg.lead_step, remaining)
        return self._motion_to(0, self.point(self.arc[0]))

    def true_arc(self, index: int) -> float:
        """Arc length of the point of the path nearest the robot's true position."""
        x, y, _ = self.true_pose(index)
        near = np.abs(self.s - self.arc[index]) < 3.0  # search near the planned arc (loops)
        if self.closed:
            near = np.abs((self.s - self.arc[index] + self.total / 2) % self.total - self.total / 2) < 3.0
        idx = np.flatnonzero(near[: len(self.pts)])
        k = idx[np.argmin(np.hypot(self.pts[idx, 0] - x, self.pts[idx, 1] - y))]
        s = float(self.s[k])
        if self.closed:  # keep the unwrapped arc continuous
            s += self.total * round((self.arc[index] - s) / self.total)
        return s

    def follower_motion(self, index: int) -> Motion:
        """To ``follow_gap`` behind where the robot ahead really stopped (it may have slipped)."""
        self.arc[index] = self.true_arc(index - 1) - self.cfg.follow_gap
        return self._motion_to(index, self.point(self.arc[index]))

    def face_ahead(self, index: int) -> float:
        x, y, yaw = self.true_pose(index)
        ax, ay, _ = self.true_pose(index - 1)
        return float(se2.wrap_angle(math.atan2(ay - y, ax - x) - yaw))
