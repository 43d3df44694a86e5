"""Typed configuration: pydantic sections, YAML in and out, unknown keys rejected by name.

Every model forbids extra keys, so a typo such as ``lenght`` is an error that names the key
rather than a silently ignored value.
"""

from __future__ import annotations

import difflib
import functools
import logging
import textwrap
from collections.abc import Mapping
from pathlib import Path
from typing import Annotated, Literal, Optional, Union, get_args, get_origin

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from .errors import ConfigError

log = logging.getLogger(__name__)

Positive = Annotated[float, Field(gt=0)]
NonNegative = Annotated[float, Field(ge=0)]
NonNegativeInt = Annotated[int, Field(ge=0)]
Probability = Annotated[float, Field(ge=0, le=1)]
Material = Literal["sand", "rock", "concrete"]


class Section(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, use_attribute_docstrings=True)


def _moved(data, where: str, moves: Mapping[str, tuple[str, ...]]):
    """A configuration written before its keys moved (``moves``: old key -> new path below the
    same section), read as it is now; each old key is logged. A new key given too wins."""
    if not isinstance(data, dict) or not set(data) & set(moves):
        return data
    data = dict(data)
    for old in [key for key in data if key in moves]:
        _put(data, moves[old], data.pop(old))
        log.warning("%s.%s is now %s.%s: read as that", where, old, where, ".".join(moves[old]))
    return data


def _lifted(data, where: str, moves: dict[str, Optional[tuple[str, ...]]]):
    """As _moved, for keys that left the ``graph`` subsection for this section (None: dropped);
    ``where``: the section's own prefix in messages ("single_robot." or "")."""
    graph = data.get("graph") if isinstance(data, dict) else None
    if not isinstance(graph, dict) or not set(graph) & set(moves):
        return data
    data, graph = dict(data), dict(graph)
    for old in [key for key in graph if key in moves]:
        value, path = graph.pop(old), moves[old]
        if path is None:
            log.warning("%sgraph.%s is no longer used: ignored", where, old)
            continue
        _put(data, path, value)
        log.warning("%sgraph.%s is now %s%s: read as that", where, old, where, ".".join(path))
    data["graph"] = graph
    return data


def _put(data: dict, path: tuple[str, ...], value) -> None:
    """``value`` at ``path`` in ``data``, the sections on the way copied (or made); a value already there wins."""
    node = data
    for part in path[:-1]:
        node[part] = dict(node.get(part) or {})
        node = node[part]
    node.setdefault(path[-1], value)


def _check_range(name: str, pair: tuple[float, float]) -> None:
    lo, hi = pair
    if not (0 < lo <= hi):
        raise ValueError(f"{name} must be [min, max] with 0 < min <= max, got [{lo}, {hi}]")


# ----------------------------------------------------------------------------- worlds


class FeaturelessSection(Section):
    """A straight stretch with smooth walls: the degenerate case for ICP along the axis."""

    start: NonNegative = 10.0
    """Where the stretch begins, metres along the centreline."""
    length: Positive = 10.0
    """Its length (m)."""
    roughness_scale: NonNegative = 0.05
    """Multiplies the wall roughness inside the stretch (1: as elsewhere, 0: smooth)."""


class Collapse(Section):
    """A breakdown pile: a mound of rubble on the floor the robots climb over."""

    at: NonNegative = 20.0
    """Where the pile begins, metres along the centreline."""
    length: Positive = 4.0
    """Its length along the tube (m)."""
    height: Positive = 0.4
    """Its peak above the floor (m)."""
    boulders: Annotated[int, Field(ge=0)] = 25
    """Boulders scattered on it."""


class Skylight(Section):
    """An opening in the ceiling with a shaft to the surface: rays escape through it."""

    at: NonNegative = 16.0
    """Where the opening begins, metres along the centreline."""
    length: Positive = 2.0
    """Its length along the tube (m)."""
    width_fraction: Annotated[float, Field(gt=0, lt=1)] = 0.5
    """Its width, as a fraction of the local tube width."""
    depth: Positive = 6.0
    """The shaft's height above the ceiling (m; Pisgah: 6 m to the surface)."""


class Branch(Section):
    """A side passage leaving the main tube; the robots stay in the main tube."""

    at: NonNegative = 12.0
    """Where the side passage leaves, metres along the centreline."""
    angle_deg: Annotated[float, Field(ge=20, le=90)] = 45.0
    """Its angle to the main tube (degrees)."""
    side: Literal["left", "right"] = "left"
    """Which wall it leaves through, looking along the tube."""
    length: Positive = 8.0
    """Its length (m)."""
    width: Positive = 1.8
    """Its width (m)."""
    height: Positive = 1.5
    """Its floor-to-roof height (m)."""


class LavaTubeWorld(Section):
    """A procedural lava tube like Pisgah's (paper Sec. 4.3)."""

    type: Literal["lava-tube"] = "lava-tube"
    """The world's kind."""
    seed: Optional[NonNegativeInt] = None
    """The world's own random seed; null: the run's seed."""
    length: Positive = 32.0
    """Centreline length (m)."""
    width_range: tuple[float, float] = (2.0, 4.0)
    """[least, greatest] tube width (m)."""
    height_range: tuple[float, float] = (0.30, 3.0)
    """[least, greatest] floor-to-roof height anywhere in a cross-section (m); the roof curves down to the
    walls, so the least is reached at the sides."""
    clearance: Positive = 0.9
    """Least floor-to-roof height on the centreline, where the robots drive (m)."""
    floor_elevation_change: NonNegative = 0.5
    """Peak-to-peak undulation of the floor about its slope (m)."""
    slope_deg: Annotated[float, Field(ge=-30, le=30)] = 0.0
    """Mean floor grade (degrees; positive: uphill)."""
    max_pitch_deg: Annotated[float, Field(gt=0, le=45)] = 20.0
    """Steepest floor pitch allowed anywhere (degrees)."""
    meander_deg: NonNegative = 30.0
    """Amplitude of the centreline's heading variation (degrees)."""
    bend_wavelength: Positive = 14.0
    """Distance between bends (m)."""
    roughness: NonNegative = 1.0
    """Multiplies the multi-scale wall roughness (1: Pisgah-like)."""
    rocks_per_metre: NonNegative = 1.5
    """Loose rocks on the floor per metre of tube."""
    station_spacing: Annotated[float, Field(gt=0.01, le=1.0)] = 0.1
    """Spacing of the cross-sections the mesh is built from (m)."""
    featureless: Optional[FeaturelessSection] = None
    """A straight stretch with smooth walls (null: none)."""
    collapse: Optional[Collapse] = None
    """A breakdown pile on the floor (null: none)."""
    skylight: Optional[Skylight] = None
    """An opening in the ceiling (null: none)."""
    branch: Optional[Branch] = None
    """A side passage (null: none)."""

    @model_validator(mode="after")
    def _check(self) -> "LavaTubeWorld":
        _check_range("width_range", self.width_range)
        _check_range("height_range", self.height_range)
        if self.clearance > self.height_range[1]:
            raise ValueError(f"clearance {self.clearance} exceeds height_range max {self.height_range[1]}")
        spans = {
            "featureless": self.featureless and (self.featureless.start, self.featureless.length),
            "collapse": self.collapse and (self.collapse.at, self.collapse.length),
            "skylight": self.skylight and (self.skylight.at, self.skylight.length),
            "branch": self.branch and (self.branch.at, 0.0),  # its length leaves the main tube
        }
        for name, span in spans.items():
            if not span:
                continue
            start, extent = span
            if start + extent > self.length - 1.0 or start < 1.0:
                raise ValueError(
                    f"{name} spans {start}..{start + extent} m but must lie within "
                    f"1..{self.length - 1.0} m of the {self.length} m tube"
                )
        return self


class HallwayWorld(Section):
    """The paper's rectangular hallway loop (Sec. 4.1), measured along the corridor centreline."""

    type: Literal["hallway"] = "hallway"
    """The world's kind."""
    seed: Optional[NonNegativeInt] = None
    """The world's own random seed; null: the run's seed."""
    size_x: Positive = 21.96
    """Loop side along x, measured along the corridor centreline (m; the paper's 21.96)."""
    size_y: Positive = 17.86
    """Loop side along y (m; the paper's 17.86)."""
    width: Positive = 2.0
    """Corridor width (m)."""
    height: Positive = 3.0
    """Corridor height (m)."""
    door_spacing: Positive = 4.0
    """Distance between door recesses along the walls (m)."""
    pillar_spacing: Positive = 6.0
    """Distance between pillars along the walls (m)."""

    @model_validator(mode="after")
    def _check(self) -> "HallwayWorld":
        if self.width >= min(self.size_x, self.size_y):
            raise ValueError(f"width {self.width} leaves no inner block in the loop")
        return self


class SandpitWorld(Section):
    """An open, flat sand area for calibration experiments (Sec. 4.2)."""

    type: Literal["sandpit"] = "sandpit"
    """The world's kind."""
    seed: Optional[NonNegativeInt] = None
    """The world's own random seed; null: the run's seed."""
    size: Positive = 20.0
    """Side of the square pit (m)."""
    ripple_amplitude: NonNegative = 0.005
    """Height of the sand's ripples (m)."""
    path_length: Positive = 10.0
    """Length of the straight run along +x through the middle (m), unless `rectangle` is given."""
    rectangle: Optional[tuple[Positive, Positive]] = None
    """[x, y] sides (m) of a closed rectangular loop around the middle instead (Sec. 4.2's error growth); null:
    the straight run."""

    @model_validator(mode="after")
    def _check(self) -> "SandpitWorld":
        if self.rectangle is not None and max(self.rectangle) > self.size - 4.0:
            raise ValueError(f"rectangle {list(self.rectangle)} does not fit a {self.size} m pit with 2 m to spare")
        return self


class MeshWorld(Section):
    """A user's own mesh (PLY/OBJ/STL) as a world."""

    type: Literal["mesh"] = "mesh"
    """The world's kind."""
    seed: Optional[NonNegativeInt] = None
    """The world's own random seed; null: the run's seed."""
    path: Optional[Path] = None
    """The mesh file (PLY, OBJ or STL)."""
    scale: Positive = 1.0
    """Multiplies the vertex coordinates (e.g. 0.01 for a mesh in centimetres)."""
    start: Optional[tuple[float, float, float]] = None
    """[x (m), y (m), yaw (rad)] the platoon starts at; null: computed from free space."""
    waypoints: Optional[list[tuple[float, float]]] = None
    """[[x, y], ...] the lead drives through (m); null: computed along free space."""
    floor_material: Material = "rock"
    """The floor's material (its slip: `slip`)."""
    grid_resolution: Annotated[float, Field(gt=0.02, le=1.0)] = 0.2
    """Cell size of the free-space grid the path is planned on (m)."""
    passage_height: Optional[Positive] = None
    """Floor-to-roof room a robot needs to pass (m); null: the platform's (`robot_passage`), so a lower robot
    passes a lower crawlway."""
    passage_half_width: Optional[Positive] = None
    """Half the width a robot needs to pass (m); null: the platform's."""

    @model_validator(mode="after")
    def _check(self) -> "MeshWorld":
        if self.path is None:
            raise ValueError("world.path must name a mesh file (PLY, OBJ or STL)")
        return self


WorldConfig = Annotated[Union[LavaTubeWorld, HallwayWorld, SandpitWorld, MeshWorld], Field(discriminator="type")]
WORLD_TYPES: dict[str, type[Section]] = {
    "lava-tube": LavaTubeWorld,
    "hallway": HallwayWorld,
    "sandpit": SandpitWorld,
    "mesh": MeshWorld,
}


# ----------------------------------------------------------------------------- robots, sensors


class PlatformConfig(Section):
    """Dr. Robot Jaguar Lite (paper Sec. 4): tracked differential drive."""

    length: Positive = 0.64
    """Body length (m; vendor footprint 640 × 538 × 176 mm)."""
    width: Positive = 0.538
    """Body width (m)."""
    body_height: Positive = 0.176
    """Body height above the ground (m)."""
    track_width: Positive = 0.45
    """Distance between the track centre lines (m)."""
    sprocket_radius: Positive = 0.0825
    """Drive sprocket radius (m)."""
    encoder_ticks_per_rev: Annotated[int, Field(gt=0)] = 2048
    """Encoder ticks per sprocket revolution."""
    speed: Positive = 0.3
    """Driving speed (m/s)."""
    turn_rate: Positive = 0.5
    """Turning rate on the spot (rad/s)."""
    laser_mount: tuple[float, float, float] = (0.12, 0.0, 0.28)
    """[x, y, z] of the laser's tilt axis in base_link (m)."""
    imu_mount: tuple[float, float, float] = (0.0, 0.0, 0.10)
    """[x, y, z] of the IMU in base_link (m)."""


LASER_HEAD_M = 0.05  # a URG-04LX class head reaches this far above (and round) its tilt axis
PASSAGE_MARGIN_M = 0.08  # room left above and beside a robot for bumps, pitch and steering


def robot_passage(platform: "PlatformConfig", panel: "PanelConfig") -> tuple[float, float]:
    """(floor-to-roof height, half width) a robot needs to pass: the highest of its body, its
    laser on the tilt mount and the lead's panel, and half its width, each with a margin."""
    top = max(platform.body_height, platform.laser_mount[2] + LASER_HEAD_M, panel.centre_height + panel.height / 2)
    return top + PASSAGE_MARGIN_M, platform.width / 2 + PASSAGE_MARGIN_M


class LaserConfig(Section):
    """Hokuyo URG-04LX class (20-4000 mm, 240 deg, 683 steps of 360/1024 deg)."""

    beams: Annotated[int, Field(gt=1)] = 683
    """Beams per scan."""
    angle_increment_deg: Positive = 360.0 / 1024.0
    """Angle between beams (degrees; 360/1024)."""
    range_min: Positive = 0.02
    """Shortest range reported (m)."""
    range_max: Positive = 4.0
    """Longest range reported (m)."""
    scan_time: Positive = 0.1
    """Time of one scan (s)."""
    noise: Literal["urg04lx", "datasheet", "percent", "none"] = "urg04lx"
    """Range noise: urg04lx, random noise fitted to real URG-04LX logs (σ = 1.0 mm + 1.2 mm per metre);
    datasheet, the accuracy bound (10 mm below 1 m, 1 % of the range above) as 1 σ; percent, σ =
    noise_percent % of the range (the paper's "3 % error"); none, exact."""
    noise_percent: NonNegative = 3.0
    """σ as a percentage of the range, for noise: percent."""
    range_resolution: NonNegative = 0.001
    """Ranges are rounded to this (m; the sensor reports whole millimetres)."""
    dropout_probability: Probability = 0.0027
    """Probability of an invalid reading on a smooth surface (real logs: 0.27 %)."""
    max_incidence_deg: Annotated[float, Field(gt=0, le=90)] = 82.0
    """Beams striking a surface more obliquely than this return nothing (degrees from the normal)."""
    mixed_pixel_probability: Probability = 0.15
    """At a depth step inside the beam's footprint, probability that the return mixes both surfaces (the
    defaults reproduce real URG-04LX logs' rates; docs/simulation.md)."""
    edge_dropout_probability: Probability = 0.04
    """... and probability that it is lost."""
    mixed_pixel_edge: Positive = 0.05
    """Depth step within one footprint that mixes returns (m)."""
    beam_footprint_deg: NonNegative = 0.25
    """Half-width of the beam's footprint in the scan plane (degrees)."""

    @model_validator(mode="after")
    def _check(self) -> "LaserConfig":
        if self.range_min >= self.range_max:
            raise ValueError(f"range_min {self.range_min} must be below range_max {self.range_max}")
        return self


class ServoConfig(Section):
    """Tilt servo under the laser; positive tilt raises the scan plane (joint axis -y)."""

    sweep_min_deg: float = -30.0
    """Lowest tilt of a 3D sweep (degrees; positive raises the scan plane)."""
    sweep_max_deg: float = 90.0
    """Highest tilt of a 3D sweep (degrees)."""
    step_deg: Positive = 5.0
    """Tilt step between the sweep's scans (degrees; paper Sec. 4.4)."""
    resolution_deg: Positive = 300.0 / 1024.0
    """Servo resolution (degrees; a Dynamixel-class 10-bit servo)."""
    backlash_deg: NonNegative = 0.1
    """1 σ of the true angle about the commanded one (degrees)."""
    speed_dps: Positive = 60.0
    """Servo speed (degrees per second)."""
    settle_time: NonNegative = 0.2
    """Wait after each move before scanning (s)."""
    panel_scan_tilt_deg: float = 0.0
    """Tilt of the follower's laser while it measures the panel (degrees)."""

    @model_validator(mode="after")
    def _check(self) -> "ServoConfig":
        if self.sweep_min_deg > self.sweep_max_deg:
            raise ValueError("sweep_min_deg must not exceed sweep_max_deg")
        return self


class ImuConfig(Section):
    """9-DoF IMU (SparkFun Razor class); its AHRS yaw drifts underground."""

    rate: Annotated[float, Field(gt=0, le=200)] = 10.0
    """IMU rate, also the odometry and ground-truth rate (Hz)."""
    roll_pitch_bias_deg: NonNegative = 0.5
    """Roll and pitch bias, constant per run and per axis (1 σ, degrees)."""
    roll_pitch_noise_deg: NonNegative = 0.3
    """Noise of one roll or pitch reading (1 σ, degrees)."""
    yaw_drift_deg_per_min: NonNegative = 1.0
    """1 σ of the AHRS yaw's constant drift rate (degrees per minute)."""
    yaw_random_walk_deg: NonNegative = 0.05
    """Yaw random walk (degrees per √s)."""
    gyro_bias_dps: NonNegative = 0.2
    """Gyro bias (1 σ, degrees per second)."""
    gyro_noise_dps: NonNegative = 0.1
    """Gyro noise (1 σ, degrees per second)."""
    accel_noise: NonNegative = 0.05
    """Accelerometer noise (1 σ, m/s²)."""


class SlipConfig(Section):
    """Terrain-dependent slip of tracks (fractions; yaw terms in degrees per metre)."""

    slip_mean: Annotated[float, Field(ge=0, lt=1)]
    """Mean forward slip (fraction of the commanded distance lost)."""
    slip_sigma: NonNegative
    """Its spread (1 σ, fraction)."""
    yaw_bias_deg_per_m: float
    """Heading bias while driving straight (degrees per metre)."""
    yaw_sigma_deg_per_m: NonNegative
    """Its spread (1 σ, degrees per metre)."""
    turn_slip_mean: Annotated[float, Field(ge=0, lt=1)]
    """Mean slip of a turn on the spot (fraction of the commanded turn lost)."""
    turn_slip_sigma: NonNegative
    """Its spread (1 σ, fraction)."""


def _default_slip() -> dict[Material, SlipConfig]:
    return {
        # Fine sand: large random, biased slip (paper Sec. 1, 4.4).
        "sand": SlipConfig(
            slip_mean=0.25,
            slip_sigma=0.10,
            yaw_bias_deg_per_m=2.0,
            yaw_sigma_deg_per_m=4.0,
            turn_slip_mean=0.30,
            turn_slip_sigma=0.10,
        ),
        "rock": SlipConfig(
            slip_mean=0.08,
            slip_sigma=0.05,
            yaw_bias_deg_per_m=0.5,
            yaw_sigma_deg_per_m=2.0,
            turn_slip_mean=0.10,
            turn_slip_sigma=0.05,
        ),
        # Hard floor: little forward slip, but tracks scrub when they skid-steer, so turns
        # fall short of what the encoders' geometric track width says.
        "concrete": SlipConfig(
            slip_mean=0.03,
            slip_sigma=0.02,
            yaw_bias_deg_per_m=0.5,
            yaw_sigma_deg_per_m=1.0,
            turn_slip_mean=0.10,
            turn_slip_sigma=0.05,
        ),
    }


class PanelConfig(Section):
    """Target panel on the lead, facing backwards (paper Sec. 3)."""

    width: Positive = 0.40
    """Panel width (m)."""
    height: Positive = 0.30
    """Panel height (m)."""
    centre_height: Positive = 0.28
    """Height of its centre above base_link: the follower's laser height (m)."""
    offset_x: float = -0.34
    """Its position along x in the lead's base_link (m; negative: behind, just past the rear of the body)."""
    sway_m: NonNegative = 0.0
    """A panel on a real mast sways: each scan catches it this far from its nominal mount (1 σ, m, independent
    between scans; 0: rigid; configs/paper.yaml gives the paper's ≈ 2 cm error)."""
    sway_deg: NonNegative = 0.0
    """... and turned this much about the vertical (1 σ, degrees)."""


class PlatoonConfig(Section):
    """The 3-step platoon cycle (paper Sec. 3.1)."""

    robots: Annotated[int, Field(ge=2, le=8)] = 2
    """Robots in the platoon (the first leads)."""
    lead_step: Positive = 0.85
    """Distance the lead moves in step 1 (m; 37 scans in 32 m, Sec. 4.3)."""
    follow_gap: Positive = 1.0
    """Centre-to-centre distance behind the robot ahead after step 2 (m)."""
    max_separation: Positive = 2.5
    """Farthest the follower lets the lead get (m; Sec. 4.2: the error stays ≈ 2 cm below it)."""
    max_relative_angle_deg: Positive = 30.0
    """Largest angle of the lead seen from the follower (degrees)."""
    sweepers: Literal["lead", "all"] = "lead"
    """Who takes a 3D sweep in step 3: the lead (the paper), or every robot (the followers first, then the lead)."""
    cycles: Optional[Annotated[int, Field(ge=1)]] = None
    """Cycles to run; null: as far as the path goes."""


class SimulationConfig(Section):
    seed: NonNegativeInt = 0
    """Random seed of the run (noise, slip; and the world's unless it has its own)."""
    world: WorldConfig = Field(default_factory=LavaTubeWorld)
    """The world: lava-tube, hallway, sandpit or mesh (its `type`)."""
    platform: PlatformConfig = Field(default_factory=PlatformConfig)
    """The robots' body, tracks and mounts."""
    laser: LaserConfig = Field(default_factory=LaserConfig)
    """The tilting 2D laser."""
    servo: ServoConfig = Field(default_factory=ServoConfig)
    """The laser's tilt servo."""
    imu: ImuConfig = Field(default_factory=ImuConfig)
    """The IMU."""
    slip: dict[Material, SlipConfig] = Field(default_factory=_default_slip)
    """Track slip per floor material (sand, rock, concrete); an entry need only hold what it changes."""
    panel: PanelConfig = Field(default_factory=PanelConfig)
    """The target panel on the lead."""
    platoon: PlatoonConfig = Field(default_factory=PlatoonConfig)
    """The platoon's cycle."""

    @field_validator("slip", mode="before")
    @classmethod
    def _slip_over_defaults(cls, slip):
        """A material's entry need only hold the values it changes."""
        if not isinstance(slip, dict):
            return slip
        defaults = {name: entry.model_dump() for name, entry in _default_slip().items()}
        return {
            name: {**defaults.get(name, {}), **entry} if isinstance(entry, dict) else entry
            for name, entry in {**defaults, **slip}.items()
        }

    @model_validator(mode="after")
    def _passage_from_platform(self) -> "SimulationConfig":
        """A mesh world's free space is sought for these robots (the spec written records it)."""
        w = self.world
        if isinstance(w, MeshWorld) and (w.passage_height is None or w.passage_half_width is None):
            height, half_width = robot_passage(self.platform, self.panel)
            filled = w.model_copy(
                update={
                    "passage_height": w.passage_height or height,
                    "passage_half_width": w.passage_half_width or half_width,
                }
            )
            object.__setattr__(self, "world", filled)  # sections are frozen once validated
        return self

    @property
    def world_seed(self) -> int:
        return self.seed if self.world.seed is None else self.world.seed


# ----------------------------------------------------------------------------- mapping


class PanelDetectorConfig(Section):
    """Finding the panel in a follower scan (paper Sec. 3.2); its width comes from `panel`."""

    width_tolerance: Positive = 0.04
    """A run of points is the panel if its length is within this of the panel's width (m; tight: a 0.35 m pillar
    face must not pass)."""
    jump: Positive = 0.04
    """A range step above jump + jump_fraction × range breaks a run (m)."""
    jump_fraction: NonNegative = 0.03
    """... (fraction of the range)."""
    max_rms: Positive = 0.012
    """Straightness: RMS distance of the run's points to their line (m)."""
    min_points: Annotated[int, Field(ge=3)] = 4
    """Fewest points in a run."""
    max_gap: Annotated[int, Field(ge=0)] = 2
    """Invalid beams a run may bridge."""
    max_range: Positive = 4.0
    """Farthest a panel is looked for (m)."""
    gate: Positive = 0.5
    """Candidates farther than this from the predicted position are refused (m) ..."""
    wide_gate: Positive = 1.2
    """... unless none is nearer: then up to this far (m)."""
    max_turn_sigmas: Positive = 5.0
    """A detection is refused when the turn it implies (against the last accepted one) is off the two gyros' by
    more than this many of their combined σ."""


class ICPConfig(Section):
    """Robust point-to-line ICP between consecutive horizontal slices (paper Sec. 3.3)."""

    max_distance: Positive = 0.5
    """Correspondences farther apart than this are ignored at the start (m)."""
    min_distance: Positive = 0.08
    """... and the gate shrinks to no less than this as the fit tightens (m)."""
    iterations: Annotated[int, Field(ge=1)] = 60
    """Iterations at most."""
    tolerance: Positive = 1e-4
    """Stop when an update is smaller than this (m and rad)."""
    settled_step: Positive = 1e-3
    """A last update smaller than this counts as settled although not converged (m and rad; creeping along a
    corridor)."""
    huber: Positive = 0.03
    """Huber kernel width on point-to-line residuals (m)."""
    normal_neighbours: Annotated[int, Field(ge=3)] = 8
    """Neighbours a target point's line normal is fitted to."""
    min_inliers: Annotated[int, Field(ge=3)] = 30
    """Fewest correspondences for a usable result."""
    min_fitness: Probability = 0.5
    """Below this fraction of points matched, the result is not used (logged)."""
    max_correction: Positive = 0.3
    """A result farther than this from its seed is refused (m)."""
    max_correction_deg: Positive = 10.0
    """... or turned more than this from it (degrees)."""


class Registration3DConfig(Section):
    """Scan-to-scan registration of whole lead sweeps, for the 6-DoF graph (see registration/icp3d.py)."""

    voxel: Positive = 0.05
    """Voxel size of the source points (m); at target_voxel every target point is a source point (a step's
    heading 0.054 degrees against 0.068 from 0.10 m voxels, docs/method.md)."""
    target_voxel: Positive = 0.05
    """Voxel size of the target points, whose normals need the denser cloud (m)."""
    normal_radius: Positive = 0.50
    """Neighbours within this radius give a point's normal: wider than the gap between scan lines (m)."""
    min_planarity: Probability = 0.05
    """Middle over largest eigenvalue of the neighbours; below it the points form a line, not a surface."""
    max_curvature: Probability = 1.0
    """Smallest eigenvalue over their sum; above it, an edge or corner."""
    max_normal_angle_deg: Annotated[float, Field(gt=0, le=90)] = 30.0
    """A pair whose normals differ by more than this is two surfaces (degrees)."""
    objective: Literal["symmetric", "point-to-plane"] = "symmetric"
    """symmetric: along both points' mean normal, exact on a curved wall; point-to-plane: on the target's
    tangent plane, which biased the tube's step pitch by -0.04 degrees (docs/method.md)."""
    max_distance: Positive = 0.5
    """First correspondence gate, shrinking as the fit tightens (m)."""
    inlier_distance: Positive = 0.10
    """A point this close to the target surface is an inlier (m)."""
    huber: Positive = 0.05
    """Huber kernel width on point-to-plane residuals (m)."""
    iterations: Annotated[int, Field(ge=1)] = 40
    """Iterations at most."""
    tolerance: Positive = 5e-4
    """Stop when an update is smaller than this (m and rad)."""
    settled_step: Positive = 3e-3
    """A last update smaller than this counts as settled although not converged (m and rad; creeping on a weak
    axis)."""
    min_points: Annotated[int, Field(ge=6)] = 200
    """Fewest points with a normal for a usable result."""
    min_fitness: Probability = 0.5
    """Below this fraction of inliers the result is not used (logged)."""
    max_correction: Positive = 0.3
    """A result farther than this from its seed is refused (m) ..."""
    max_correction_deg: Positive = 10.0
    """... or turned more than this from it (degrees)."""
    dead_reckoning_factor: Positive = 3.0
    """... each times this when the seed was dead-reckoned (no panel)."""
    skip_min_fitness: Probability = 0.35
    """Fitness floor of the registration to the sweep two back where the previous sweep is missing (a stuck
    servo), or of every one with two_back: it overlaps less (fitness 0.44–0.6 where consecutive sweeps give 0.7
    in the simulated tube)."""
    two_back: bool = False
    """Also register every sweep to the one two back, not only where a panel or a sweep is missing: a second
    measurement of the heading, nearly independent of the two single steps' (docs/method.md)."""
    weak_ratio: Positive = 1e-4
    """Directions with less information than this times the strongest keep the seed's value."""
    neighbours: Annotated[int, Field(ge=0)] = 2
    """After the 6-DoF graph is solved, every sweep is registered again to the union of this many sweeps on each
    side at the solved poses, and the graph solved again with those in place of the pairwise registrations: its
    points find nearer ones among several sweeps' scan lines (registration/neighbourhood.py); 0: off."""
    neighbour_distance: Positive = 0.04
    """A neighbourhood registration pairs a point with the nearest of its neighbours' points only within this
    (m), tighter than inlier_distance: pairs farther apart span a gap between scan lines, where the wall's
    roughness, not the pose, sets the residual (from the true poses of a 200 m tube a step's heading 0.019 ->
    0.017 degrees, its length 0.3 -> 0.0 mm too long, docs/method.md)."""
    neighbour_normal_points: Annotated[int, Field(ge=6)] = 10
    """The neighbourhood registration takes every normal from this many nearest points (within normal_radius)
    of the five sweeps' union, not from the 32 one sweep needs to span several scan lines: the union's points
    lie closer, and fewer of them fit the wall where it is rather than smoothed over its roughness (a step's
    heading 0.0157 -> 0.0144 degrees over the 1 km tube, docs/method.md)."""
    neighbour_passes: Annotated[int, Field(ge=1)] = 1
    """How often to do that, each from the last solution."""


class PanelErrorModel(Section):
    """The panel measurement's RMS error as polynomials in separation (m) and |relative
    heading| (rad), fitted in the simulated sand pit (`platoon-slam calibrate`; see
    platoon/error_model.py). Coefficients follow error_model.terms."""

    order: Annotated[int, Field(ge=0, le=6)] = 4
    """Order of the polynomials in separation and relative heading."""
    separation_range: tuple[float, float]
    """[least, greatest] separation the fit covers (m); outside it the model is clamped."""
    angle_range: tuple[float, float]
    """[least, greatest] |relative heading| the fit covers (rad)."""
    position: list[float]
    """Coefficients of the RMS of the position error's norm (m), in error_model.terms' order."""
    heading_deg: list[float]
    """Coefficients of the RMS heading error (degrees)."""
    floor_m: Positive
    """The position error is never taken below this (m)."""
    floor_deg: Positive
    """The heading error is never taken below this (degrees)."""

    @model_validator(mode="after")
    def _check(self) -> "PanelErrorModel":
        n = (self.order + 1) * (self.order + 2) // 2
        if len(self.position) != n or len(self.heading_deg) != n:
            raise ValueError(f"an order-{self.order} model has {n} coefficients per polynomial")
        return self


def _default_panel_error_model() -> PanelErrorModel:
    return _shipped_panel_error_model().model_copy(deep=True)  # each config its own copy


@functools.lru_cache(maxsize=1)
def _shipped_panel_error_model() -> PanelErrorModel:
    """Read once: every MappingConfig() would otherwise read and validate the file again."""
    path = Path(__file__).parent / "data" / "panel_error_default.yaml"
    return PanelErrorModel.model_validate(yaml.safe_load(path.read_text())["graph"]["panel"]["error_model"])


class PanelNoiseConfig(Section):
    """The panel factors' noise (graph.panel): the calibrated error model, or constants."""

    error_model: Optional[PanelErrorModel] = Field(default_factory=lambda: _default_panel_error_model())
    """The panel measurement's error against separation and relative heading, as `platoon-slam calibrate` fits
    it (default: fitted for the default simulated laser and panel); null: the constants below."""
    sigma_m: Positive = 0.01
    """Position σ per axis without an error model (m; the sand-pit benchmark measures 5 mm rigid, 2 cm swaying)."""
    sigma_deg: Positive = 0.5
    """Heading σ without an error model (degrees)."""
    sigma_z_m: Positive = 0.10
    """Height σ of a panel factor: the planar measurement says little about height (m)."""
    sigma_tilt_deg: Positive = 5.0
    """Relative roll and pitch σ of a panel factor (degrees)."""


class ImuNoiseConfig(Section):
    """The IMUs as the 6-DoF graph and the heading gate take them (graph.imu)."""

    sigma_deg: Positive = 0.3
    """Roll/pitch noise of one IMU reading (1 σ, degrees)."""
    sigma_floor_deg: Positive = 0.05
    """The robots stand still during a sweep: the median of its n readings is good to 1.25 σ / √n, but no better
    than this (degrees; vibration, correlated noise)."""
    bias_sigma_deg: Positive = 0.5
    """Prior σ of each IMU's constant roll/pitch bias, which the graph estimates (degrees)."""
    gyro_sigma_deg: Positive = 0.5
    """σ of the gyro's turn between cycles (degrees; the simulated yaw drifts 1° a minute)."""


class OdometryFactorConfig(Section):
    """Wheel odometry (distance) and gyro (turn) between cycles as weak factors (6-DoF graph):
    optional, never required; on sand the tracks slip 25 +- 10 %, hence the wide sigma."""

    enabled: bool = False
    """Add each robot's wheel-odometry step and gyro turn between cycles as weak factors (6-DoF graph)."""
    sigma_fraction: Positive = 0.3
    """Their position σ per axis, as a fraction of the distance travelled (on sand the tracks slip 25 ± 10 %)."""


class GyroFactorConfig(Section):
    """Each robot's gyro over its own move, as a rotation factor between its poses at consecutive sweeps (6-DoF
    graph): the bias from every stand-still, the σ from the stand-stills' spread (datasets/gyro.py)."""

    enabled: bool = True
    """Add the gyro factors."""
    sigma_floor_deg: NonNegative = 0.01
    """Added to each factor's σ per axis: what the stand-stills cannot show (vibration, timing; degrees)."""
    scale_sigma: NonNegative = 0.005
    """The gyro's scale-factor error, as a fraction of the turn, added to the σ (a calibrated MEMS gyro: 0.5 %)."""
    huber: Positive = 3.0
    """Huber kernel on the factors (in σ): a gyro that misread (a stuck driver, a knock) pulls only linearly."""


class LoopClosureConfig(Section):
    """Loop closure (paper Sec. 4.1: a new scan that also registers to an earlier one)."""

    enabled: bool = True
    """Look for loop closures (paper Sec. 4.1: a new scan that also registers to an earlier one)."""
    radius_m: Positive = 2.0
    """Candidates: earlier lead poses this close in the estimate (m) ..."""
    min_separation: Annotated[int, Field(ge=2)] = 15
    """... and at least this many cycles back."""
    min_fitness: Probability = 0.2
    """Fewest fraction of points matched: the two scans may overlap only in part."""
    candidates: list[tuple[NonNegativeInt, NonNegativeInt]] = Field(default_factory=list)
    """[earlier, later] cycle pairs proposed from elsewhere (place recognition, an operator; numbered as
    summary.json's loop_closures); each is verified like the graph's own and refused if wrong."""
    sigma_floor_m: Positive = 0.01
    """Added to a closure's position σ: its registration's own bias, which no residual shows (m; accepted
    hallway closures were off by 2–22 mm)."""
    sigma_floor_deg: Positive = 0.1
    """... and to its rotation σ (degrees; up to 0.18° off)."""
    max_rmse_m: Positive = 0.01
    """Largest RMSE of the 2D registration (m)."""
    search_step_m: Positive = 0.25
    """Where the estimate's 3σ uncertainty is wider than ICP's reach, ICP also starts from a grid over it with
    this step (m) ..."""
    search_max_m: Positive = 1.5
    """... up to this radius, and the tightest settled result is taken (m)."""
    max_rmse_3d_m: Positive = 0.02
    """Largest point-to-plane RMSE of the 3D registration (m)."""
    min_conditioning: Probability = 0.0
    """A 2D closure whose ICP pins one direction less than this times the other is refused (a corridor); 0: off."""


class GraphConfig(Section):
    """The fused estimate (beyond the paper): panel and ICP measurements weighed by their
    uncertainty in one factor graph (GTSAM), instead of ICP overriding the panel."""

    dof: Literal[3, 6] = 6
    """6: Pose3, point-to-plane registration of whole sweeps, IMU roll/pitch; 3: Pose2, ICP on the horizontal
    slice."""
    panel: PanelNoiseConfig = Field(default_factory=PanelNoiseConfig)
    """The panel factors' noise."""
    imu: ImuNoiseConfig = Field(default_factory=ImuNoiseConfig)
    """The IMUs' noise as the graph (and the panel's heading gate) takes it."""
    odometry: OdometryFactorConfig = Field(default_factory=OdometryFactorConfig)
    """Wheel odometry and gyro between cycles as factors (off by default)."""
    gyro: GyroFactorConfig = Field(default_factory=GyroFactorConfig)
    """Each robot's gyro over its move as a rotation factor (6-DoF graph)."""
    loop: LoopClosureConfig = Field(default_factory=LoopClosureConfig)
    """Loop closure."""
    icp_information_scale: Positive = 0.05
    """ICP's JᵀJ/σ² ignores correlated errors: its information is multiplied by this."""
    icp_cauchy: Positive = 2.0
    """Cauchy kernel on ICP factors (in σ): a wrong match barely pulls."""
    registration_information_scale: Positive = 0.05
    """As icp_information_scale, for the 3D registration."""
    neighbour_information_scale: Positive = 0.4
    """As registration_information_scale, for the neighbourhood registrations (registration.neighbours), which
    are more precise: with 0.05 to 0.2 the end NEES of the 1 km and the smooth tubes fell below their band
    (docs/method.md)."""
    neighbour_gap_sigma_m: NonNegative = 0.05
    """Added to the σ of a neighbourhood registration across a step no panel measured, along the way the robot went
    (m): it starts from poses that rest on registrations alone, which slide along a corridor (4–22 cm in the
    hallway) beyond the fits' pairing distance (registration.neighbour_distance), so it cannot see their error
    (docs/method.md). 0: as firm as every other fit."""
    neighbour_weak_sigma_m: NonNegative = 0.05
    """Added to the σ of every neighbourhood registration of the chain along its weakest direction in translation
    (m): there (a smooth tube's axis) its estimate rests less on the points' noise than on where they lie, which
    lengthened every step of the featureless tube alike (docs/method.md). 0: none."""
    ground_sigma_m: Positive = 0.02
    """Each robot's step between cycles lies in its mean floor plane to within this (m; the floor's roughness
    under the tracks)."""
    online_window: Optional[Annotated[int, Field(ge=2)]] = 50
    """The online form smooths over this many cycles, so a cycle's cost stays bounded; null: iSAM2 over every
    pose so far, at a cost growing with the run."""

    @model_validator(mode="before")
    @classmethod
    def _earlier_keys(cls, data):
        return _moved(data, "graph", GRAPH_KEYS_MOVED)


GRAPH_KEYS_MOVED = {
    "panel_error_model": ("panel", "error_model"),
    "panel_sigma_m": ("panel", "sigma_m"),
    "panel_sigma_deg": ("panel", "sigma_deg"),
    "panel_sigma_z": ("panel", "sigma_z_m"),
    "panel_sigma_tilt_deg": ("panel", "sigma_tilt_deg"),
    "imu_sigma_deg": ("imu", "sigma_deg"),
    "imu_sigma_floor_deg": ("imu", "sigma_floor_deg"),
    "imu_bias_sigma_deg": ("imu", "bias_sigma_deg"),
    "gyro_sigma_deg": ("imu", "gyro_sigma_deg"),
    "odometry_factors": ("odometry", "enabled"),
    "odometry_sigma_fraction": ("odometry", "sigma_fraction"),
    "loop_closure": ("loop", "enabled"),
    "loop_radius": ("loop", "radius_m"),
    "loop_min_separation": ("loop", "min_separation"),
    "loop_min_fitness": ("loop", "min_fitness"),
    "loop_candidates": ("loop", "candidates"),
    "loop_sigma_floor_m": ("loop", "sigma_floor_m"),
    "loop_sigma_floor_deg": ("loop", "sigma_floor_deg"),
    "loop_max_rmse": ("loop", "max_rmse_m"),
    "loop_search_step": ("loop", "search_step_m"),
    "loop_search_max": ("loop", "search_max_m"),
    "loop_max_rmse_3d": ("loop", "max_rmse_3d_m"),
    "loop_min_conditioning": ("loop", "min_conditioning"),
}


def _scan_icp() -> "ICPConfig":
    # Real wheel odometry between subsampled scans is off by decimetres: ICP may correct more.
    return ICPConfig(max_distance=1.0, max_correction=1.0, max_correction_deg=20.0, huber=0.05)


def _scan_graph() -> "GraphConfig":
    # Real laser noise (1-3 cm) and long loops: looser RMSE, wider candidates, a wider search.
    loop = LoopClosureConfig(
        radius_m=6.0,
        min_separation=30,
        max_rmse_m=0.06,
        min_fitness=0.3,
        search_max_m=3.0,
        search_step_m=0.5,
        min_conditioning=0.1,
    )
    return GraphConfig(loop=loop)


class WheelOdometryConfig(Section):
    """Differential-drive geometry that turns a log's encoder ticks into odometry. The defaults
    are the Mines ParisTech rover's, which recorded the URG-04LX logs, as BreezySLAM publishes
    them (its Rover and MinesURG04LX classes)."""

    wheel_radius_m: Positive = 0.077
    """Wheel radius (m)."""
    half_axle_m: Positive = 0.165
    """Half the distance between the wheels (m)."""
    ticks_per_revolution: Positive = 2000
    """Encoder ticks per wheel revolution."""
    laser_offset_m: float = 0.145
    """The laser ahead of the wheel axle's centre (m)."""


RobotName = Annotated[str, Field(pattern=r"^[A-Za-z0-9_-]{1,64}$")]


class SubmapConfig(Section):
    """Submaps and global loop closure of the single-robot 2D mode (graph/scan_slam.py): scans grouped
    into submaps along the registration chain, each later scan matched against the finished submaps
    near it by branch and bound over its pose's uncertainty, verified, and closed as the run goes."""

    scans: Annotated[int, Field(ge=2)] = 20
    """A submap's scans; a new one starts every half as many, so each scan is in two."""
    resolution: Annotated[float, Field(gt=0.005, le=0.5)] = 0.05
    """A submap grid's cell (m)."""
    sigma: Positive = 0.05
    """The likelihood field's σ about the cells beams ended in (m)."""
    levels: Annotated[int, Field(ge=1, le=12)] = 7
    """Levels of the max-pooled pyramid: the coarsest block is 2^(levels-1) cells."""
    match_voxel: Positive = 0.1
    """A scan is thinned to one point per this voxel before it is matched (m)."""
    min_score: Probability = 0.55
    """A match's mean likelihood must reach this."""
    keep: Annotated[float, Field(gt=0, lt=1)] = 0.9
    """The response surface's top: the poses scoring at least this fraction of the best give the match's
    covariance, and one of them far from the best is a rival."""
    window_m: tuple[Positive, Positive] = (1.0, 7.0)
    """The search reaches 3σ of the scan's position, within [min, max] (m)."""
    window_deg: tuple[Positive, Positive] = (10.0, 30.0)
    """... and 3σ of its heading, within [min, max] (degrees)."""
    max_submaps: Annotated[int, Field(ge=1)] = 2
    """At most this many submaps, the nearest, are searched for each scan."""
    every: Annotated[int, Field(ge=1)] = 1
    """Every this many scans is searched for closures."""
    recent_scans: Annotated[int, Field(ge=0)] = 30
    """Submaps holding one of the last this many scans are not searched: the chain links them already."""
    max_free: Probability = 0.2
    """A closure is refused if more of its points than this fall where the submap saw free space."""
    anchor_agreement: Probability = 0.8
    """A closure ties its scan to the submap's scan nearest the match among those whose points fall in or next
    to the other scans' cells at least this fraction as often as the best-agreeing one's do: a scan the chain
    misplaced would carry its error into the closure."""
    ridge_m: Positive = 0.3
    """A match whose top spreads wider than this (m, σ) across its narrowest direction too, or whose rival
    lies off that spread, is ambiguous and refused; one spread along a single direction (a corridor) is
    kept with its covariance."""
    max_residual: tuple[Positive, Positive] = (0.2, 1.0)
    """After the final solve, a closure further than this from the estimate (m, degrees) is dropped."""
    huber: Positive = 1.345
    """The closures' Huber kernel (in σ): a kernel whose pull does not fade with the error."""
    wide_window_m: Positive = 50.0
    """Where 3σ of a scan's position passes ``window_m``'s bound (a long way since the last closure), the
    search reaches 3σ, within this (m) ..."""
    wide_window_deg: Positive = 60.0
    """... and 3σ of its heading, within this (degrees), ..."""
    wide_resolution: Annotated[float, Field(gt=0.005, le=1.0)] = 0.2
    """... on coarse grids of this cell (m, σ too), whose best pose is then searched and verified as any
    other (``window_m``'s and ``window_deg``'s lower bounds about it, on the fine grid), ..."""
    wide_submaps: Annotated[int, Field(ge=1)] = 4
    """... against at most this many submaps, half the nearest, half those whose scans' ranges look most like
    the scan's (a chain turned tens of degrees puts what it revisits far from its estimate), ..."""
    wide_every: Annotated[int, Field(ge=1)] = 10
    """... on every this many scans. A closure so found that moves its scan beyond the usual window counts only
    once one of another scan agrees with it:"""
    wide_confirm_scans: Annotated[int, Field(ge=1)] = 20
    """at most this many scans before it, ..."""
    wide_agree: tuple[Positive, Positive] = (0.5, 2.0)
    """... putting the two scans where the chain between them does, within this (m, degrees)."""

    @model_validator(mode="after")
    def _ranges(self):
        _check_range("submaps.window_m", self.window_m)
        _check_range("submaps.window_deg", self.window_deg)
        if self.wide_window_m < self.window_m[1] or self.wide_window_deg < self.window_deg[1]:
            raise ValueError(
                "submaps.wide_window_m and wide_window_deg must be at least window_m's and window_deg's upper bounds"
            )
        return self


class ScanMappingConfig(Section):
    """The single-robot 2D mode (CARMEN and URG-04LX logs; modes/single_robot.py): each scan registered to
    the scans before it, wheel odometry beside it in place of the panel, and loops closed against submaps
    as the run goes (graph/scan_slam.py)."""

    icp: ICPConfig = Field(default_factory=_scan_icp)
    """ICP between scans (wider than the platoon's: real odometry between subsampled scans is off by decimetres)."""
    graph: GraphConfig = Field(default_factory=_scan_graph)
    """The registrations' information scale and kernel; ``graph.loop.enabled`` switches loop closure, whose
    search and checks are ``submaps``."""
    local_map_scans: Annotated[int, Field(ge=1)] = 10
    """Each scan registers to the last this many (CARMEN: 10 beat 3 on 5 of 8 logs)."""
    odometry_sigma_fraction: Positive = 0.1
    """Odometry σ per axis, as a fraction of the step's length ..."""
    odometry_sigma_m: Positive = 0.05
    """... at least this (m)."""
    odometry_sigma_deg: Positive = 3.0
    """Odometry heading σ per step, plus 10 % of the turn (degrees)."""
    step_search: tuple[NonNegative, NonNegative, Positive] = (0.5, 30.0, 0.1)
    """Before ICP, each scan's step is searched on a grid of its local map within this of the odometry's step:
    (m, degrees, the grid's cell in m); (0, 0, ...) leaves the odometry's step as ICP's seed."""
    step_rescue: tuple[NonNegative, NonNegative, Positive] = (1.0, 90.0, 0.1)
    """Where ICP from the searched step is refused, the search again this wide."""
    step_sigma_floor: tuple[NonNegative, NonNegative] = (0.0, 0.0)
    """Added to each registered step's σ, position and heading (m, degrees): what the fit's own residuals do
    not show, the registration's error itself."""
    rescue_rmse_factor: Positive = 3.0
    """... and where ICP's RMSE is over this times the median of the steps before (a wrong minimum)."""
    step_search_range: Positive = 20.0
    """... over the local map's points within this of the scan (m)."""
    odometry_huber: Positive = 2.0
    """The odometry factors' Huber kernel (in σ): a log's odometry glitches (ACES: single scans 8-24° off)."""
    wheel_drift_steps: Annotated[int, Field(ge=0)] = 200
    """The wheels' systematic error (step scale, heading drift per metre) is fit over the last this
    many registered steps and taken out of each step's odometry (modes/wheel_drift.py); 0: off."""
    calibrate_odometry: bool = True
    """Scale odometry made from encoder ticks through a nominal geometry (URG-04LX logs) onto ICP's steps; never
    CARMEN's ODOM, which its robot calibrated."""
    max_range: Positive = 40.0
    """Longer returns are dropped: too sparse to register (m)."""
    map_voxel: Positive = 0.05
    """Voxel size of the map (m)."""
    wheels: WheelOdometryConfig = Field(default_factory=WheelOdometryConfig)
    """The geometry that turns a URG-04LX log's encoder ticks into odometry."""
    submaps: SubmapConfig = Field(default_factory=SubmapConfig)
    """Submaps and global loop closure."""

    @model_validator(mode="before")
    @classmethod
    def _earlier_keys(cls, data):
        if isinstance(data, dict) and {"loop_passes", "loop_rmse_factor"} & set(data):
            data = dict(data)
            for old in ("loop_passes", "loop_rmse_factor"):
                if data.pop(old, None) is not None:
                    log.warning("single_robot.%s is no longer used (loops close as the run goes): ignored", old)
        return _lifted(data, "single_robot.", {"loop_max_step": ("icp", "settled_step"), "registration": None})


LOOP_KEYS_DROPPED = (
    "loop_min_separation",
    "loop_radius_m",
    "loop_min_fitness",
    "loop_max_rmse_m",
    "loop_max_correction_m",
    "loop_max_correction_deg",
    "loop_min_conditioning",
)


def _scan_submaps() -> SubmapConfig:
    # 3D scans 2 m apart, each seeing 30 m round: a submap of 6 spans a place as 20 of a 2D log's do.
    return SubmapConfig(scans=6, resolution=0.1, sigma=0.1, recent_scans=10, wide_every=3, wide_confirm_scans=6)


class PlaneClosureConfig(Section):
    """Loops closed in the plane on 3D scans' vertical structure (graph/plane_closures.py): the single-robot
    mode's submaps and closure search on each scan's walls and trunks, each closure then refined in 3D."""

    structure_band_m: tuple[float, Positive] = (0.3, 3.0)
    """A scan's vertical structure is looked for between these heights above the scanner, level (m) ..."""
    structure_range_m: Positive = 30.0
    """... within this of it (m) ..."""
    structure_cell_m: Positive = 0.1
    """... in cells of this (m): ..."""
    structure_height_m: Positive = 0.5
    """... a cell whose points there span this much height or more stands (a wall, a trunk, a post; m)."""
    submaps: SubmapConfig = Field(default_factory=_scan_submaps)
    """The submaps and closure search (the single-robot mode's back end, scaled to scans metres apart:
    submaps of 6 scans, on 0.1 m cells)."""
    step_floor: tuple[NonNegative, NonNegative, NonNegative] = (0.02, 0.02, 0.5)
    """Added to each step's σ in the plane, beyond what its factors say (m, fraction of the step's length,
    degrees): the registration's own error, which its fit does not show (on hannover1 the factors give
    0.09° a step; the chain turns 0.27° a step, rms, from the closed solution, and 17° over 100 scans)."""
    agree: tuple[Positive, Positive] = (0.5, 3.0)
    """A closure found in the plane is kept if its 3D registration settles within this of it (m, degrees)."""


def _scan_registration() -> Registration3DConfig:
    # Whole 3D scans of buildings and trees, 2 cm to 30 m away: coarser voxels, a wider reach.
    return Registration3DConfig(
        voxel=0.2,
        target_voxel=0.1,
        normal_radius=0.6,
        max_distance=1.0,
        inlier_distance=0.15,
        huber=0.1,
        min_fitness=0.3,
        max_correction=1.5,
        max_correction_deg=15.0,
    )


class StopAndGoConfig(Section):
    """The stop-and-go 3D mode (folders of 3DTK scans; modes/stop_and_go.py): each scan registered
    to the previous one, the file's initial poses as loose priors, loop closures between scans."""

    registration: Registration3DConfig = Field(default_factory=_scan_registration)
    """Scan-to-scan registration (coarser and wider than the platoon's: whole scans of buildings and trees, up
    to 30 m away)."""
    information_scale: Positive = 0.05
    """The registration's information is multiplied by this (correlated errors)."""
    cauchy: Positive = 2.0
    """Cauchy kernel on registration factors (in σ)."""
    prior_sigma_m: Positive = 0.5
    """The initial poses' steps as priors: position σ in the plane (m; planar estimates, so loose) ..."""
    prior_sigma_z_m: Positive = 1.0
    """... in height (m) ..."""
    prior_sigma_yaw_deg: Positive = 5.0
    """... in heading (degrees) ..."""
    prior_sigma_tilt_deg: Positive = 10.0
    """... and in roll and pitch (degrees)."""
    level_sigma_deg: Optional[Positive] = 3.0
    """3DTK files carry no IMU: the scanner's roll and pitch are taken as level to within this, absolute
    (degrees); null for rough ground."""
    map_voxel: Positive = 0.1
    """Voxel size of the map (m)."""
    consistency_gate_m: Positive = 0.2
    """A point this close to the previous scan's surface agrees with it, in the consistency figure (m)."""
    loop_closure: bool = True
    """Close loops: the scans' vertical structure searched against submaps in the plane, the closures found
    there refined in 3D (graph/plane_closures.py)."""
    plane: PlaneClosureConfig = Field(default_factory=PlaneClosureConfig)
    """How loops are closed: in the plane, on the scans' vertical structure."""
    revisit_radius_m: Positive = 3.0
    """In the revisit consistency figure, a scan is scored against the nearest scan of an earlier pass within
    this (m; at least ``plane.submaps.recent_scans`` scans back)."""

    @model_validator(mode="before")
    @classmethod
    def _earlier_keys(cls, data):
        dropped = [key for key in LOOP_KEYS_DROPPED if isinstance(data, dict) and key in data]
        for key in dropped:
            log.warning("stop_and_go.%s is no longer used (loops are closed on submaps): ignored", key)
        return {k: v for k, v in data.items() if k not in dropped} if dropped else data


class CooperativeConfig(Section):
    """Cooperative localisation of robots that measure each other (MR.CLAM; modes/cooperative.py)."""

    dt: Positive = 0.2
    """Time between poses on the common clock (s)."""
    odometry_sigma_fraction: Positive = 0.1
    """Odometry σ per axis, as a fraction of the interval's distance ..."""
    odometry_sigma_m: Positive = 0.005
    """... at least this (m)."""
    odometry_sigma_rad: Positive = 0.01
    """Odometry heading σ per interval, plus 10 % of the turn (rad)."""
    range_sigma_m: Positive = 0.08
    """σ of a robot-to-robot or landmark range (m)."""
    bearing_sigma_rad: Positive = 0.05
    """σ of a bearing (rad)."""
    cauchy: Positive = 2.0
    """Cauchy kernel on the measurements (in σ): misread barcodes, occlusions."""
    landmarks: bool = False
    """Use the landmarks' measurements too, their surveyed positions as priors."""


class MappingConfig(Section):
    """How a recording is mapped; robot names and mounting default to the simulator's."""

    method: Literal["odometry", "platoon", "platoon-icp", "graph"] = "graph"
    """odometry, platoon (Eqs. 1–4), platoon-icp (the paper's method) or graph (the fused factor graph, beyond
    the paper)."""
    lead: RobotName = "lead"
    """The lead robot's name, as in its topics (/lead/scan) and files (lead.tum): letters, digits, _ and -."""
    follower: RobotName = "follower"
    """The follower robot's name."""
    platform: PlatformConfig = Field(default_factory=PlatformConfig)
    """The robots' body and mounts, as recorded."""
    panel: PanelConfig = Field(default_factory=PanelConfig)
    """The lead's panel, as built."""
    detector: PanelDetectorConfig = Field(default_factory=PanelDetectorConfig)
    """Finding the panel in a follower scan (paper Sec. 3.2)."""
    icp: ICPConfig = Field(default_factory=ICPConfig)
    """ICP between horizontal slices (paper Sec. 3.3)."""
    registration: Registration3DConfig = Field(default_factory=Registration3DConfig)
    """Registration of whole lead sweeps (the 6-DoF graph)."""
    graph: GraphConfig = Field(default_factory=GraphConfig)
    """The fused factor graph (method: graph)."""
    slice_band: Positive = 0.10
    """Half-height of the horizontal slice about the laser (m)."""
    vertical: Literal["imu-pitch", "none"] = "none"
    """Height for the planar methods: none (the paper's, z = 0) or imu-pitch (the lead's pitch times its step;
    an IMU pitch bias b tilts it by b: 0.5° lifts an 80 m loop's end by 0.7 m)."""
    voxel: Positive = 0.05
    """Voxel size of the map (m)."""
    block_cycles: Annotated[int, Field(ge=1)] = 5
    """The graph's map keeps this many consecutive sweeps merged in one voxel cloud, so memory grows with the
    surface mapped, not with the sweeps."""
    self_filter_margin: NonNegative = 0.08
    """Returns this close to either robot's body are dropped (m)."""
    lone_tolerance: tuple[NonNegative, NonNegative] = (0.02, 0.02)
    """[m, fraction of the range]: a sweep return whose range agrees with neither neighbour ray's to within this
    stands alone ..."""
    garbage_fraction: Probability = 0.10
    """... and a sweep with more than this fraction of those has garbage in it: they are dropped (a clean
    simulated sweep has 0.1 %)."""
    topics: dict[str, str] = Field(default_factory=dict)
    """Our topic names to the names a real robot recorded them under, e.g. {/lead/scan: /husky1/front_laser}."""
    single_robot: ScanMappingConfig = Field(default_factory=ScanMappingConfig)
    """The single-robot 2D mode (CARMEN and URG-04LX logs)."""
    stop_and_go: StopAndGoConfig = Field(default_factory=StopAndGoConfig)
    """The stop-and-go 3D mode (folders of 3DTK scans)."""
    cooperative: CooperativeConfig = Field(default_factory=CooperativeConfig)
    """Cooperative localisation (MR.CLAM data sets)."""
    checkpoint_every: Annotated[int, Field(ge=1)] = 50
    """Cycles between checkpoints (`map --resume`)."""

    @model_validator(mode="before")
    @classmethod
    def _earlier_keys(cls, data):
        return _lifted(data, "", {"registration": ("registration",), "loop_max_step": ("icp", "settled_step")})

    @field_validator("topics")
    @classmethod
    def _topic_names(cls, topics: dict[str, str]) -> dict[str, str]:
        for ours, recorded in topics.items():
            if not ours.startswith("/") or not recorded.startswith("/"):
                raise ValueError(f"topic names start with '/': {ours}: {recorded}")
        if len(set(topics.values())) != len(topics):
            raise ValueError("two of our topics are mapped to the same recorded topic")
        return topics


def validate_mapping(data: dict, source: str = "mapping config") -> MappingConfig:
    try:
        return MappingConfig.model_validate(data)
    except ValidationError as err:
        raise ConfigError(_format_errors(err, source, MappingConfig)) from None


# ----------------------------------------------------------------------------- YAML in / out


def _format_errors(err: ValidationError, source: str, model: type[BaseModel]) -> str:
    parts = []
    for e in err.errors():
        # Drop the discriminator tag pydantic inserts after "world" (e.g. world.lava-tube.x).
        loc = [str(p) for p in e["loc"] if str(p) not in WORLD_TYPES]
        key = ".".join(loc)
        msg = e["msg"].removeprefix("Value error, ")
        if e["type"] == "extra_forbidden":
            parts.append(f"unknown key '{key}'" + _did_you_mean(model, e["loc"]))
        else:
            parts.append(f"'{key}': {msg}" if key else msg)
    return f"{source}: " + "; ".join(parts) + _other_kind(err, model)


def _keys_at(model: type[BaseModel], loc: tuple) -> list[str]:
    """The keys the section at ``loc`` (a pydantic error location, its last part the key) takes."""
    annotation: object = model
    for part in loc[:-1]:
        annotation = _section_type(annotation, part)
        if annotation is None:
            return []
    annotation = _section_type(annotation, None)
    return list(annotation.model_fields) if isinstance(annotation, type) and issubclass(annotation, BaseModel) else []


def _section_type(annotation, part):
    """What ``part`` of a value of type ``annotation`` is (None: ``annotation`` itself, unwrapped)."""
    while True:
        origin, args = get_origin(annotation), get_args(annotation)
        if origin is Annotated:
            annotation = args[0]
        elif origin is Union:
            options = [a for a in args if a is not type(None)]
            tagged = [
                a
                for a in options
                if isinstance(a, type)
                and issubclass(a, BaseModel)
                and "type" in a.model_fields
                and a.model_fields["type"].default == part
            ]
            if tagged:  # a discriminated union: its tag is this part of the location
                return tagged[0]
            annotation = options[0]
        else:
            break
    if part is None:
        return annotation
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        field = annotation.model_fields.get(str(part))
        return None if field is None else field.annotation
    if get_origin(annotation) is dict:
        return get_args(annotation)[1]
    return None


def _did_you_mean(model: type[BaseModel], loc: tuple) -> str:
    close = difflib.get_close_matches(str(loc[-1]), _keys_at(model, loc), n=1, cutoff=0.6)
    return f" (did you mean '{close[0]}'?)" if close else ""


def _other_kind(err: ValidationError, model: type[BaseModel]) -> str:
    """A hint where the unknown top-level keys are the other configuration's: a simulation
    configuration given to `map`, or a mapping configuration to `simulate`."""
    unknown = {str(e["loc"][0]) for e in err.errors() if e["type"] == "extra_forbidden" and len(e["loc"]) == 1}
    other = MappingConfig if model is SimulationConfig else SimulationConfig
    if not unknown or not unknown <= set(other.model_fields):
        return ""
    if model is MappingConfig:
        return (
            " — this looks like a simulation configuration; `map` takes a mapping configuration "
            "(see `platoon-slam config dump --mapping`)"
        )
    return (
        " — this looks like a mapping configuration (give it to `map --config`); `simulate` takes a "
        "simulation configuration (see `platoon-slam config dump`)"
    )


def validate(data: dict, source: str = "config") -> SimulationConfig:
    """Build a SimulationConfig from a plain dict, raising ConfigError that names the key."""
    try:
        return SimulationConfig.model_validate(data)
    except ValidationError as err:
        raise ConfigError(_format_errors(err, source, SimulationConfig)) from None


def load(path: Path) -> SimulationConfig:
    """Read and validate a YAML configuration file."""
    return validate(read_yaml(path), str(path))


def read_yaml(path: Path) -> dict:
    """The raw mapping of a YAML configuration file (validated by the caller)."""
    from .formats.text import read_text

    try:
        data = yaml.safe_load(read_text(path, "configuration", ConfigError)) or {}
    except yaml.YAMLError as err:
        raise ConfigError(f"{path}: not valid YAML ({err})") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a mapping of sections at the top level")
    return data


def merge(base: dict, override: dict) -> dict:
    """Recursive dict merge: override's leaves win."""
    out = dict(base)
    for key, value in override.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = merge(out[key], value)
        else:
            out[key] = value
    return out


def to_dict(config: BaseModel) -> dict:
    return config.model_dump(mode="json")


def dump(config: BaseModel, comments: bool = False) -> str:
    """YAML text that `load` reads back to an equal configuration; with ``comments``, each key
    under its description (with its unit), as `config dump` prints it."""
    if not comments:
        return yaml.safe_dump(to_dict(config), sort_keys=False)
    return "\n".join(_commented(config, to_dict(config), "")) + "\n"


def _commented(model: BaseModel, data: dict, pad: str) -> list[str]:
    lines = []
    for name, field in type(model).model_fields.items():
        if field.description:
            text = " ".join(field.description.split())
            lines += [f"{pad}# {line}" for line in textwrap.wrap(text, max(40, 98 - len(pad)))]
        value = getattr(model, name)
        if isinstance(value, BaseModel):
            lines += [f"{pad}{name}:", *_commented(value, data[name], pad + "  ")]
        elif isinstance(value, dict) and value and all(isinstance(v, BaseModel) for v in value.values()):
            lines.append(f"{pad}{name}:")
            for key, entry in value.items():
                lines += [f"{pad}  {key}:", *_commented(entry, data[name][key], pad + "    ")]
        else:
            text = yaml.safe_dump(data[name], default_flow_style=True, width=float("inf"))
            lines.append(f"{pad}{name}: {text.removesuffix('...' + chr(10)).strip()}")
    return lines
