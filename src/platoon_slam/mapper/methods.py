"""The mapping methods, told apart once: what each does in a cycle and after the last."""

from __future__ import annotations

from dataclasses import dataclass

from ..config import MappingConfig


@dataclass(frozen=True)
class Method:
    """What a method does (``cfg.method``: odometry, platoon, platoon-icp or graph)."""

    name: str
    panels: bool  # Eqs. 1-4 place the robots (odometry: the wheels alone)
    slice_icp: bool  # Sec. 3.3-3.4: each horizontal slice ICP'd to the last, both robots corrected
    graph: bool  # a factor graph solved after the cycles, the map built from its blocks of sweeps
    six_dof: bool  # the 6-DoF graph: sweeps registered in 3D, SE(3) poses
    height_from_pitch: bool  # the lead's height integrated from its pitch and its steps
    odometry_factors: bool  # the graph also holds each robot's dead-reckoned steps

    @property
    def dof(self) -> int:
        return 6 if self.six_dof else 3


def method_of(cfg: MappingConfig) -> Method:
    graph = cfg.method == "graph"
    six_dof = graph and cfg.graph.dof == 6
    return Method(
        name=cfg.method,
        panels=cfg.method != "odometry",
        slice_icp=cfg.method in ("platoon-icp", "graph") and not six_dof,
        graph=graph,
        six_dof=six_dof,
        height_from_pitch=cfg.vertical == "imu-pitch" or six_dof,
        odometry_factors=six_dof and cfg.graph.odometry.enabled,
    )
