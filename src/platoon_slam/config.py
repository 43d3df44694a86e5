"""Typed configuration: pydantic sections, YAML in and out, unknown keys rejected by name.

Every model forbids extra keys, so a typo such as ``lenght`` is an error that names the key
rather than a silently ignored value.
"""

from __future__ import annotations

import difflib
import functools
import logging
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
    model_config = ConfigDict(extra="forbid", frozen=True)


def _moved(data, where: str, moves: dict[str, tuple[str, ...]]):
    """A configuration written before its keys moved (``moves``: old key -> new path below the
    same section), read as it is now; each old key is logged. A new key given too wins."""
    if not isinstance(data, dict) or not set(data) & set(moves):
        return data
    data = dict(data)
    for old in [key for key in data if key in moves]:
        value, path = data.pop(old), moves[old]
        node = data
        for part in path[:-1]:
            node[part] = dict(node.get(part) or {})
            node = node[part]
        node.setdefault(path[-1], value)
        log.warning("%s.%s is now %s.%s: read as that", where, old, where, ".".join(path))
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
        node = data
        for part in path[:-1]:
            node[part] = dict(node.get(part) or {})
            node = node[part]
        node.setdefault(path[-1], value)
        log.warning("%sgraph.%s is now %s%s: read as that", where, old, where, ".".join(path))
    data["graph"] = graph
    return data


def _check_range(name: str, pair: tuple[float, float]) -> None:
    lo, hi = pair
    if not (0 < lo <= hi):
        raise ValueError(f"{name} must be [min, max] with 0 < min <= max, got [{lo}, {hi}]")


# ----------------------------------------------------------------------------- worlds


class FeaturelessSection(Section):
    """A straight stretch with smooth walls: the degenerate case for ICP along the axis."""

    start: NonNegative = 10.0  # metres along the centreline
    length: Positive = 10.0
    roughness_scale: NonNegative = 0.05  # multiplies the wall roughness inside the stretch


class Collapse(Section):
    """A breakdown pile: a mound of rubble on the floor the robots climb over."""

    at: NonNegative = 20.0
    length: Positive = 4.0
    height: Positive = 0.4
    boulders: Annotated[int, Field(ge=0)] = 25


class Skylight(Section):
    """An opening in the ceiling with a shaft to the surface: rays escape through it."""

    at: NonNegative = 16.0
    length: Positive = 2.0
    width_fraction: Annotated[float, Field(gt=0, lt=1)] = 0.5  # of the local tube width
    depth: Positive = 6.0  # the shaft's height above the ceiling (Pisgah: 6 m to the surface)


class Branch(Section):
    """A side passage leaving the main tube; the robots stay in the main tube."""

    at: NonNegative = 12.0
    angle_deg: Annotated[float, Field(ge=20, le=90)] = 45.0
    side: Literal["left", "right"] = "left"
    length: Positive = 8.0
    width: Positive = 1.8
    height: Positive = 1.5


class LavaTubeWorld(Section):
    """A procedural lava tube like Pisgah's (paper Sec. 4.3)."""

    type: Literal["lava-tube"] = "lava-tube"
    seed: Optional[NonNegativeInt] = None  # defaults to the run's seed
    length: Positive = 32.0
    width_range: tuple[float, float] = (2.0, 4.0)
    # Floor-to-roof height anywhere in a cross-section; the roof curves down to the walls,
    # so the low end of the range is reached at the sides.
    height_range: tuple[float, float] = (0.30, 3.0)
    clearance: Positive = 0.9  # least floor-to-roof height on the centreline (robots pass)
    floor_elevation_change: NonNegative = 0.5  # peak to peak of the undulation about the slope
    slope_deg: Annotated[float, Field(ge=-30, le=30)] = 0.0  # mean floor grade (positive: uphill)
    max_pitch_deg: Annotated[float, Field(gt=0, le=45)] = 20.0
    meander_deg: NonNegative = 30.0  # amplitude of the centreline's heading variation
    bend_wavelength: Positive = 14.0  # metres between bends
    roughness: NonNegative = 1.0  # multiplies the multi-scale wall roughness
    rocks_per_metre: NonNegative = 1.5
    station_spacing: Annotated[float, Field(gt=0.01, le=1.0)] = 0.1
    featureless: Optional[FeaturelessSection] = None
    collapse: Optional[Collapse] = None
    skylight: Optional[Skylight] = None
    branch: Optional[Branch] = None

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
    seed: Optional[NonNegativeInt] = None
    size_x: Positive = 21.96
    size_y: Positive = 17.86
    width: Positive = 2.0
    height: Positive = 3.0
    door_spacing: Positive = 4.0  # metres between door recesses along the walls
    pillar_spacing: Positive = 6.0

    @model_validator(mode="after")
    def _check(self) -> "HallwayWorld":
        if self.width >= min(self.size_x, self.size_y):
            raise ValueError(f"width {self.width} leaves no inner block in the loop")
        return self


class SandpitWorld(Section):
    """An open, flat sand area for calibration experiments (Sec. 4.2)."""

    type: Literal["sandpit"] = "sandpit"
    seed: Optional[NonNegativeInt] = None
    size: Positive = 20.0
    ripple_amplitude: NonNegative = 0.005
    path_length: Positive = 10.0  # a straight run along +x through the middle ...
    # ... or, given (x, y) sides in metres, a closed rectangular loop around the middle (Sec. 4.2's error growth)
    rectangle: Optional[tuple[Positive, Positive]] = None

    @model_validator(mode="after")
    def _check(self) -> "SandpitWorld":
        if self.rectangle is not None and max(self.rectangle) > self.size - 4.0:
            raise ValueError(f"rectangle {list(self.rectangle)} does not fit a {self.size} m pit with 2 m to spare")
        return self


class MeshWorld(Section):
    """A user's own mesh (PLY/OBJ/STL) as a world."""

    type: Literal["mesh"] = "mesh"
    seed: Optional[NonNegativeInt] = None
    path: Optional[Path] = None
    scale: Positive = 1.0  # multiply vertex coordinates (e.g. 0.01 for a mesh in cm)
    start: Optional[tuple[float, float, float]] = None  # x, y, initial yaw (rad); default: computed
    waypoints: Optional[list[tuple[float, float]]] = None  # default: computed along free space
    floor_material: Material = "rock"
    grid_resolution: Annotated[float, Field(gt=0.02, le=1.0)] = 0.2
    # The floor-to-roof room and the half width a robot needs to pass (m); default: the
    # platform's (`robot_passage`), so a lower robot passes a lower crawlway.
    passage_height: Optional[Positive] = None
    passage_half_width: Optional[Positive] = None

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

    length: Positive = 0.64  # vendor footprint 640 x 538 x 176 mm
    width: Positive = 0.538
    body_height: Positive = 0.176
    track_width: Positive = 0.45  # between track centre lines
    sprocket_radius: Positive = 0.0825
    encoder_ticks_per_rev: Annotated[int, Field(gt=0)] = 2048
    speed: Positive = 0.3  # m/s
    turn_rate: Positive = 0.5  # rad/s
    laser_mount: tuple[float, float, float] = (0.12, 0.0, 0.28)  # tilt axis in base_link
    imu_mount: tuple[float, float, float] = (0.0, 0.0, 0.10)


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
    angle_increment_deg: Positive = 360.0 / 1024.0
    range_min: Positive = 0.02
    range_max: Positive = 4.0
    scan_time: Positive = 0.1
    # "urg04lx": random noise fitted to real URG-04LX logs, sigma = 1.0 mm + 1.2 mm per metre;
    # "datasheet": the accuracy bound (10 mm below 1 m, 1 % of range above) taken as 1 sigma;
    # "percent": sigma = noise_percent % of range (the paper's "3% error"); "none": exact.
    noise: Literal["urg04lx", "datasheet", "percent", "none"] = "urg04lx"
    noise_percent: NonNegative = 3.0
    range_resolution: NonNegative = 0.001  # the sensor reports whole millimetres
    dropout_probability: Probability = 0.0027  # invalid readings on smooth surfaces (real logs)
    max_incidence_deg: Annotated[float, Field(gt=0, le=90)] = 82.0  # grazing beams return nothing
    # At a depth step inside the beam footprint the return may mix both surfaces or be lost;
    # the defaults reproduce the rates in real URG-04LX logs (docs/simulation.md).
    mixed_pixel_probability: Probability = 0.15
    edge_dropout_probability: Probability = 0.04
    mixed_pixel_edge: Positive = 0.05  # depth jump within one beam footprint that mixes returns
    beam_footprint_deg: NonNegative = 0.25  # half-width of the beam footprint in the scan plane

    @model_validator(mode="after")
    def _check(self) -> "LaserConfig":
        if self.range_min >= self.range_max:
            raise ValueError(f"range_min {self.range_min} must be below range_max {self.range_max}")
        return self


class ServoConfig(Section):
    """Tilt servo under the laser; positive tilt raises the scan plane (joint axis -y)."""

    sweep_min_deg: float = -30.0
    sweep_max_deg: float = 90.0
    step_deg: Positive = 5.0  # paper Sec. 4.4
    resolution_deg: Positive = 300.0 / 1024.0  # a Dynamixel-class 10-bit servo
    backlash_deg: NonNegative = 0.1  # 1 sigma of the true angle about the commanded one
    speed_dps: Positive = 60.0
    settle_time: NonNegative = 0.2
    panel_scan_tilt_deg: float = 0.0

    @model_validator(mode="after")
    def _check(self) -> "ServoConfig":
        if self.sweep_min_deg > self.sweep_max_deg:
            raise ValueError("sweep_min_deg must not exceed sweep_max_deg")
        return self


class ImuConfig(Section):
    """9-DoF IMU (SparkFun Razor class); its AHRS yaw drifts underground."""

    rate: Annotated[float, Field(gt=0, le=200)] = 10.0  # also the odometry and ground-truth rate
    roll_pitch_bias_deg: NonNegative = 0.5  # constant per run, per axis (1 sigma)
    roll_pitch_noise_deg: NonNegative = 0.3
    yaw_drift_deg_per_min: NonNegative = 1.0  # 1 sigma of a constant drift rate
    yaw_random_walk_deg: NonNegative = 0.05  # per sqrt(s)
    gyro_bias_dps: NonNegative = 0.2
    gyro_noise_dps: NonNegative = 0.1
    accel_noise: NonNegative = 0.05  # m/s^2


class SlipConfig(Section):
    """Terrain-dependent slip of tracks (fractions; yaw terms in degrees per metre)."""

    slip_mean: Annotated[float, Field(ge=0, lt=1)]
    slip_sigma: NonNegative
    yaw_bias_deg_per_m: float
    yaw_sigma_deg_per_m: NonNegative
    turn_slip_mean: Annotated[float, Field(ge=0, lt=1)]
    turn_slip_sigma: NonNegative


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
    height: Positive = 0.30
    centre_height: Positive = 0.28  # above base_link: the follower's laser height
    offset_x: float = -0.34  # behind base_link, just past the rear of the body
    # A panel on a real mast is not rigid: it sways, and each scan of it catches it at a random
    # offset from its nominal mount (1 sigma, independent between scans). 0 = rigid.
    # `configs/paper.yaml` sets values that give the paper's ~2 cm relative-position error.
    sway_m: NonNegative = 0.0
    sway_deg: NonNegative = 0.0


class PlatoonConfig(Section):
    """The 3-step platoon cycle (paper Sec. 3.1)."""

    robots: Annotated[int, Field(ge=2, le=8)] = 2
    lead_step: Positive = 0.85  # distance the lead moves in step 1 (37 scans in 32 m, Sec. 4.3)
    follow_gap: Positive = 1.0  # centre-to-centre distance behind the robot ahead after step 2
    max_separation: Positive = 2.5  # paper Sec. 4.2: error stays ~2 cm below this
    max_relative_angle_deg: Positive = 30.0
    cycles: Optional[Annotated[int, Field(ge=1)]] = None  # default: as far as the path goes


class SimulationConfig(Section):
    seed: NonNegativeInt = 0
    world: WorldConfig = Field(default_factory=LavaTubeWorld)
    platform: PlatformConfig = Field(default_factory=PlatformConfig)
    laser: LaserConfig = Field(default_factory=LaserConfig)
    servo: ServoConfig = Field(default_factory=ServoConfig)
    imu: ImuConfig = Field(default_factory=ImuConfig)
    slip: dict[Material, SlipConfig] = Field(default_factory=_default_slip)
    panel: PanelConfig = Field(default_factory=PanelConfig)
    platoon: PlatoonConfig = Field(default_factory=PlatoonConfig)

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

    width_tolerance: Positive = 0.04  # tight: a 0.35 m pillar face must not pass for the panel
    jump: Positive = 0.04  # a range step above jump + jump_fraction * range breaks a run
    jump_fraction: NonNegative = 0.03
    max_rms: Positive = 0.012  # straightness: RMS distance of the points to their line
    min_points: Annotated[int, Field(ge=3)] = 4
    max_gap: Annotated[int, Field(ge=0)] = 2  # invalid beams a run may bridge
    max_range: Positive = 4.0
    gate: Positive = 0.5  # candidates further than this from the predicted position are refused
    wide_gate: Positive = 1.2  # ... unless none is nearer: then this far, and no further
    # A detection is refused when the turn it implies (against the last accepted measurement)
    # is off the two gyros' by more than this many of their combined sigmas.
    max_turn_sigmas: Positive = 5.0


class ICPConfig(Section):
    """Robust point-to-line ICP between consecutive horizontal slices (paper Sec. 3.3)."""

    max_distance: Positive = 0.5
    min_distance: Positive = 0.08
    iterations: Annotated[int, Field(ge=1)] = 60
    tolerance: Positive = 1e-4  # stop when the update is below this (m and rad)
    settled_step: Positive = 1e-3  # a last update below this counts as settled (creeping along a corridor)
    huber: Positive = 0.03
    normal_neighbours: Annotated[int, Field(ge=3)] = 8
    min_inliers: Annotated[int, Field(ge=3)] = 30
    min_fitness: Probability = 0.5  # below this the ICP result is not used (logged)
    max_correction: Positive = 0.3  # an ICP result further than this (m) from its seed is refused
    max_correction_deg: Positive = 10.0


class Registration3DConfig(Section):
    """Scan-to-scan registration of whole lead sweeps, for the 6-DoF graph (see registration/icp3d.py)."""

    voxel: Positive = 0.10  # source points (m)
    target_voxel: Positive = 0.05  # target points, whose normals need the denser cloud (m)
    normal_radius: Positive = 0.50  # neighbours for a normal: wider than the gap between scan lines (m)
    min_planarity: Probability = 0.05  # middle / largest eigenvalue; below it the points form a line
    max_curvature: Probability = 1.0  # smallest eigenvalue / their sum; above it, an edge or corner
    max_normal_angle_deg: Annotated[float, Field(gt=0, le=90)] = 30.0  # a pair beyond it is two surfaces
    max_distance: Positive = 0.5  # first correspondence gate (m), shrinking as the fit tightens
    inlier_distance: Positive = 0.10  # a point this close to the target surface is an inlier (m)
    huber: Positive = 0.05
    iterations: Annotated[int, Field(ge=1)] = 40
    tolerance: Positive = 5e-4  # stop when the update is below this (m and rad)
    settled_step: Positive = 3e-3  # a last update below this counts as settled (creeping on a weak axis)
    min_points: Annotated[int, Field(ge=6)] = 200
    min_fitness: Probability = 0.5  # below this the result is not used (logged)
    max_correction: Positive = 0.3  # a result further than this (m) from its seed is refused
    max_correction_deg: Positive = 10.0
    dead_reckoning_factor: Positive = 3.0  # ... times this when the seed was dead-reckoned (no panel)
    # Where the previous sweep is missing (its servo stuck), the registration to the one two back
    # is the step's only one, and overlaps less (fitness 0.44-0.6 where consecutive sweeps give
    # 0.7 in the simulated tube). Alongside a first registration it keeps min_fitness: at 0.35
    # there too, a 200 m tube's faulty runs ended 1.16 m off on average instead of 1.09.
    skip_min_fitness: Probability = 0.35
    # Directions with less information than this times the strongest keep the seed's value.
    weak_ratio: Positive = 1e-4


class PanelErrorModel(Section):
    """The panel measurement's RMS error as polynomials in separation (m) and |relative
    heading| (rad), fitted in the simulated sand pit (`platoon-slam calibrate`; see
    platoon/error_model.py). Coefficients follow error_model.terms."""

    order: Annotated[int, Field(ge=0, le=6)] = 4
    separation_range: tuple[float, float]
    angle_range: tuple[float, float]
    position: list[float]  # RMS of the position error's norm (m)
    heading_deg: list[float]
    floor_m: Positive
    floor_deg: Positive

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

    # From the calibrated error model (default: the one `platoon-slam calibrate` fits for the
    # default simulated laser and panel), or the constants below if null.
    error_model: Optional[PanelErrorModel] = Field(default_factory=lambda: _default_panel_error_model())
    sigma_m: Positive = 0.01  # per axis; the sand-pit benchmark measures 5 mm rigid, 2 cm swaying
    sigma_deg: Positive = 0.5
    sigma_z_m: Positive = 0.10  # the planar panel measurement says little about height
    sigma_tilt_deg: Positive = 5.0  # ... or about the robots' relative roll and pitch


class ImuNoiseConfig(Section):
    """The IMUs as the 6-DoF graph and the heading gate take them (graph.imu)."""

    sigma_deg: Positive = 0.3  # roll/pitch noise of one IMU reading
    # Both robots stand still during the sweep: the median of its n readings is good to
    # 1.25 sigma / sqrt(n), but no better than this floor (vibration, correlated noise).
    sigma_floor_deg: Positive = 0.05
    bias_sigma_deg: Positive = 0.5  # prior on each IMU's constant roll/pitch bias (estimated)
    gyro_sigma_deg: Positive = 0.5  # a turn between cycles (the simulated yaw drift is 1 degree a minute)


class OdometryFactorConfig(Section):
    """Wheel odometry (distance) and gyro (turn) between cycles as weak factors (6-DoF graph):
    optional, never required; on sand the tracks slip 25 +- 10 %, hence the wide sigma."""

    enabled: bool = False
    sigma_fraction: Positive = 0.3  # of the distance travelled, per axis


class LoopClosureConfig(Section):
    """Loop closure (paper Sec. 4.1: a new scan that also registers to an earlier one)."""

    enabled: bool = True
    radius_m: Positive = 2.0  # candidates: earlier lead poses this close in the estimate
    min_separation: Annotated[int, Field(ge=2)] = 15  # ... and at least this many cycles back
    min_fitness: Probability = 0.2  # the two scans may overlap only in part
    # Candidate pairs (earlier, later: positions in the mapped cycles, as summary.json's
    # loop_closures number them) proposed from elsewhere (place recognition, an operator);
    # each is verified like the graph's own, seeded with the estimate, and refused if wrong.
    candidates: list[tuple[NonNegativeInt, NonNegativeInt]] = Field(default_factory=list)
    # Added to a closure's covariance: its registration's own bias, which no residual shows
    # (accepted hallway closures were off by 2-22 mm and up to 0.18 degrees over 5 seeds).
    sigma_floor_m: Positive = 0.01
    sigma_floor_deg: Positive = 0.1
    max_rmse_m: Positive = 0.01  # the 2D registration's RMSE
    # Where the estimate's 3-sigma uncertainty is wider than ICP's reach, ICP also starts from a
    # grid over it (this step, up to this radius) and the tightest settled result is taken.
    search_step_m: Positive = 0.25
    search_max_m: Positive = 1.5
    max_rmse_3d_m: Positive = 0.02  # the 3D registration's point-to-plane RMSE
    # A 2D closure whose ICP pins one direction less than this times the other is refused (a
    # corridor): off for the platoon, on for real single-robot logs (ScanMappingConfig).
    min_conditioning: Probability = 0.0


class GraphConfig(Section):
    """The fused estimate (beyond the paper): panel and ICP measurements weighed by their
    uncertainty in one factor graph (GTSAM), instead of ICP overriding the panel."""

    # 6-DoF (Pose3, point-to-plane ICP of whole sweeps, IMU roll/pitch) or 3-DoF (Pose2, ICP on the slice).
    dof: Literal[3, 6] = 6
    panel: PanelNoiseConfig = Field(default_factory=PanelNoiseConfig)
    imu: ImuNoiseConfig = Field(default_factory=ImuNoiseConfig)
    odometry: OdometryFactorConfig = Field(default_factory=OdometryFactorConfig)
    loop: LoopClosureConfig = Field(default_factory=LoopClosureConfig)
    icp_information_scale: Positive = 0.05  # ICP's J^T J / sigma^2 ignores correlated errors: deflate it
    icp_cauchy: Positive = 2.0  # Cauchy kernel on ICP factors (in sigmas): a wrong match barely pulls
    registration_information_scale: Positive = 0.05  # as icp_information_scale, for the 3D registration
    # Each robot's step between cycles is perpendicular to its mean floor normal, to within
    # the floor's roughness under the tracks (m).
    ground_sigma_m: Positive = 0.02
    # The online form (PlatoonMapper(online=True)) smooths over this many cycles, so a cycle's
    # cost stays bounded; null: iSAM2 over every pose so far, at a cost growing with the run.
    online_window: Optional[Annotated[int, Field(ge=2)]] = 50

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
    half_axle_m: Positive = 0.165
    ticks_per_revolution: Positive = 2000
    laser_offset_m: float = 0.145  # the laser ahead of the wheel axle's centre


RobotName = Annotated[str, Field(pattern=r"^[A-Za-z0-9_-]{1,64}$")]


class ScanMappingConfig(Section):
    """The single-robot 2D mode (CARMEN and URG-04LX logs; modes/single_robot.py): wheel odometry is
    the prior between consecutive scans in place of the panel, then the same ICP, loop closure
    and back-end as the platoon graph."""

    icp: ICPConfig = Field(default_factory=_scan_icp)
    graph: GraphConfig = Field(default_factory=_scan_graph)
    local_map_scans: Annotated[int, Field(ge=1)] = (
        10  # each scan registers to the last this many (CARMEN: 10 beat 3 on 5 of 8 logs)
    )
    odometry_sigma_fraction: Positive = 0.1  # of the step's length, per axis
    odometry_sigma_m: Positive = 0.05  # ... at least
    odometry_sigma_deg: Positive = 3.0  # per step, plus 10 % of the turn
    # Scale odometry made from encoder ticks through a nominal geometry (URG-04LX logs) onto
    # ICP's steps (single_robot.odometry_scale). Not CARMEN's ODOM, which its robot calibrated:
    # there it moved ATE by -8 % to +8 % on four logs, RPE over 10 m up to +60 % (aces).
    calibrate_odometry: bool = True
    loop_passes: Annotated[int, Field(ge=0)] = 3  # search, close, optimise, search again
    loop_rmse_factor: Positive = 4.0  # closure RMSE gate: this times consecutive scans' median (closure_rmse)
    max_range: Positive = 40.0  # longer returns are too sparse to register (m)
    map_voxel: Positive = 0.05
    wheels: WheelOdometryConfig = Field(default_factory=WheelOdometryConfig)  # URG-04LX logs' encoders

    @model_validator(mode="before")
    @classmethod
    def _earlier_keys(cls, data):
        return _lifted(data, "single_robot.", {"loop_max_step": ("icp", "settled_step"), "registration": None})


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
    information_scale: Positive = 0.05  # as the 6-DoF graph's registration_information_scale
    cauchy: Positive = 2.0  # kernel on registration factors (in sigmas)
    # The initial poses' steps as priors: planar estimates, so loose, and looser out of plane.
    prior_sigma_m: Positive = 0.5
    prior_sigma_z_m: Positive = 1.0
    prior_sigma_yaw_deg: Positive = 5.0
    prior_sigma_tilt_deg: Positive = 10.0
    # 3DTK files carry no IMU: the scanner's roll and pitch are taken as small (a robot on
    # roads and paths), this sigma each, absolute; null for rough ground.
    level_sigma_deg: Optional[Positive] = 3.0
    map_voxel: Positive = 0.1  # m
    consistency_gate_m: Positive = 0.2  # a point this close to the previous scan's surface agrees with it
    # Loop closure: every other scan against the nearest scan at least this many scans earlier
    # within this radius of it in the estimate; kept if the registration settles, overlaps,
    # fits tightly, pins every direction (not a corridor) and moves it at most this far.
    loop_closure: bool = True
    loop_min_separation: Annotated[int, Field(ge=1)] = 30
    loop_radius_m: Positive = 6.0
    loop_min_fitness: Probability = 0.5
    loop_max_rmse_m: Positive = 0.05
    loop_max_correction_m: Positive = 5.0  # the drift a loop may have to undo
    loop_max_correction_deg: Positive = 30.0
    loop_min_conditioning: Probability = 0.05


class CooperativeConfig(Section):
    """Cooperative localisation of robots that measure each other (MR.CLAM; modes/cooperative.py)."""

    dt: Positive = 0.2  # s between poses
    odometry_sigma_fraction: Positive = 0.1  # of the interval's distance, per axis
    odometry_sigma_m: Positive = 0.005  # ... at least
    odometry_sigma_rad: Positive = 0.01  # per interval, plus 10 % of the turn
    range_sigma_m: Positive = 0.08
    bearing_sigma_rad: Positive = 0.05
    cauchy: Positive = 2.0  # kernel on measurements (in sigmas): misread barcodes, occlusions
    landmarks: bool = False  # the landmarks' surveyed positions as priors too


class MappingConfig(Section):
    """How a recording is mapped; robot names and mounting default to the simulator's."""

    method: Literal["odometry", "platoon", "platoon-icp", "graph"] = "graph"
    # Robot names become topic and file names (lead.tum): letters, digits, _ and - only, so a
    # configuration from elsewhere cannot point an output outside the output folder.
    lead: RobotName = "lead"
    follower: RobotName = "follower"
    platform: PlatformConfig = Field(default_factory=PlatformConfig)
    panel: PanelConfig = Field(default_factory=PanelConfig)
    detector: PanelDetectorConfig = Field(default_factory=PanelDetectorConfig)
    icp: ICPConfig = Field(default_factory=ICPConfig)
    registration: Registration3DConfig = Field(default_factory=Registration3DConfig)  # whole sweeps (6-DoF)
    graph: GraphConfig = Field(default_factory=GraphConfig)
    slice_band: Positive = 0.10  # half-height of the horizontal slice around the sensor (m)
    # The paper's method is planar (z = 0, "none"). "imu-pitch" adds height from the lead's
    # pitch times its step (beyond the paper); an IMU pitch bias b tilts it by b: 0.5 degrees
    # lifts an 80 m loop's end by 0.7 m, so it is not the default.
    vertical: Literal["imu-pitch", "none"] = "none"
    voxel: Positive = 0.05  # map voxel size (m)
    # The graph's map keeps every this many consecutive sweeps merged in one voxel cloud
    # (mapping/blocks.py): memory grows with the surface mapped, not with the sweeps.
    block_cycles: Annotated[int, Field(ge=1)] = 5
    self_filter_margin: NonNegative = 0.08  # drop returns this close to either robot's body
    # A sweep return whose range agrees with neither neighbour ray's to within (m, fraction of
    # the range) stands alone; a sweep with more than garbage_fraction of those has garbage in
    # it, and they are dropped (a clean simulated sweep has 0.1 %, one 40 % garbage 48 %).
    lone_tolerance: tuple[NonNegative, NonNegative] = (0.02, 0.02)
    garbage_fraction: Probability = 0.10
    # Our topic names (docs/recording.md) -> the names a real robot recorded them under, e.g.
    # {/lead/scan: /husky1/front_laser, /platoon/phase: /mission/phase}.
    topics: dict[str, str] = Field(default_factory=dict)
    single_robot: ScanMappingConfig = Field(default_factory=ScanMappingConfig)  # CARMEN, URG-04LX logs
    stop_and_go: StopAndGoConfig = Field(default_factory=StopAndGoConfig)  # folders of 3DTK scans
    cooperative: CooperativeConfig = Field(default_factory=CooperativeConfig)  # MR.CLAM
    checkpoint_every: Annotated[int, Field(ge=1)] = 50  # cycles between checkpoints (`map --resume`)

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


def dump(config: BaseModel) -> str:
    """YAML text that `load` reads back to an equal configuration."""
    return yaml.safe_dump(to_dict(config), sort_keys=False)
