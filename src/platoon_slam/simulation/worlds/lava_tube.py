"""Procedural lava tubes like the Pisgah tube of the paper (Sec. 4.3).

A tube is a sequence of cross-sections ("stations") along a meandering centreline. Each section
is a sand floor under a superelliptic roof whose near-vertical walls meet the floor; the roof is
roughened by smooth noise at several scales so that every stretch has features unless a
featureless section is asked for. Optional features (side branch, skylight shaft) are joined
to the tube by a boolean union of the free-space volumes (manifold3d); rocks are separate
closed meshes on the floor. Everything is vectorised over stations, so a 1 km tube takes seconds.
"""

from __future__ import annotations

from typing import Any

import logging

import numpy as np
import trimesh
from scipy.ndimage import gaussian_filter, gaussian_filter1d
from scipy.special import ndtr

from ...config import LavaTubeWorld
from ...errors import WorldError
from .base import MaterialPatch, World

log = logging.getLogger(__name__)

ARC_POINTS = 64  # roof points per section, wall foot to wall foot
FLOOR_POINTS = 20  # interior floor points per section
# Roughness scales (wavelength m, amplitude m) at roughness = 1: metre-scale bulges down to
# decimetre knobs, the "irregular features that are difficult to characterize".
ROUGHNESS_SCALES = ((4.0, 0.08), (1.2, 0.04), (0.4, 0.02), (0.12, 0.007))
PATH_CORRIDOR = 0.6  # half-width kept free of rocks larger than pebbles (the robots' track)


def _smooth_1d(rng: np.random.Generator, n: int, sigma_cells: float) -> np.ndarray:
    """Standardised Gaussian-correlated noise (zero mean, unit std)."""
    x = gaussian_filter1d(rng.standard_normal(n), max(sigma_cells, 1e-3), mode="reflect")
    std = x.std()
    return (x - x.mean()) / std if std > 0 else np.zeros(n)


def _smooth_2d(rng, shape, sigmas) -> np.ndarray:
    x = gaussian_filter(rng.standard_normal(shape), sigmas, mode="reflect")
    std = x.std()
    return x / std if std > 0 else np.zeros(shape)


def _ramp_mask(s: np.ndarray, start: float, length: float, ramp: float = 1.5) -> np.ndarray:
    """1 inside [start, start+length], 0 outside, with smooth ramps of ``ramp`` metres."""
    up = np.clip((s - (start - ramp)) / ramp, 0.0, 1.0)
    down = np.clip(((start + length + ramp) - s) / ramp, 0.0, 1.0)
    m = np.minimum(up, down)
    return 0.5 - 0.5 * np.cos(np.pi * m)


def _centreline(cfg: LavaTubeWorld, rng, s, ds, straight_mask, kappa_max, start_heading=0.0):
    """Heading as smoothed noise with curvature clipped below what the widest section allows."""
    n = len(s)
    target = np.radians(cfg.meander_deg) * _smooth_1d(rng, n, cfg.bend_wavelength / 4.0 / ds)
    kappa = np.clip(np.gradient(target, ds), -kappa_max, kappa_max) * (1.0 - straight_mask)
    heading = start_heading + np.concatenate([[0.0], np.cumsum(0.5 * (kappa[1:] + kappa[:-1]) * ds)])
    xy = np.zeros((n, 2))
    step = np.column_stack([np.cos(heading), np.sin(heading)])
    xy[1:] = np.cumsum(0.5 * (step[1:] + step[:-1]) * ds, axis=0)
    return xy, heading


def _roughness_field(rng, n, ds, arc_spacing, amplitude) -> tuple[np.ndarray, float]:
    """Multi-scale displacement (n, ARC_POINTS) and its bound, tapered to 0 at the wall feet."""
    field = np.zeros((n, ARC_POINTS))
    bound = 0.0
    for wavelength, amp in ROUGHNESS_SCALES:
        sig = (wavelength / 4.0 / ds, wavelength / 4.0 / arc_spacing)
        field += amplitude * amp * np.clip(_smooth_2d(rng, (n, ARC_POINTS), sig), -2.0, 2.0)
        bound += 2.0 * amplitude * amp
    t = np.linspace(0.0, np.pi, ARC_POINTS)
    return field * np.sqrt(np.sin(t))[None, :], bound


def _section_uv(width, height, exponent, disp, floor_v):
    """Cross-section points (n, K, 2) in (u left, v up): roof arc then floor, one ring each."""
    t = np.linspace(0.0, np.pi, ARC_POINTS)[None, :]
    p = 2.0 / exponent[:, None]
    cos_t, sin_t = np.cos(t), np.sin(t)
    u = 0.5 * width[:, None] * np.sign(cos_t) * np.abs(cos_t) ** p
    v = height[:, None] * np.abs(sin_t) ** p
    arc = np.stack([u, v], axis=-1)
    # Outward normals from the ring's tangent (rotate the tangent by -90 degrees).
    tangent = np.gradient(arc, axis=1)
    normal = np.stack([tangent[..., 1], -tangent[..., 0]], axis=-1)
    normal /= np.maximum(np.linalg.norm(normal, axis=-1, keepdims=True), 1e-12)
    arc = arc + disp[..., None] * normal
    fu = np.linspace(-0.5, 0.5, FLOOR_POINTS + 2)[1:-1][None, :] * width[:, None]
    floor = np.stack([fu, floor_v], axis=-1)
    return np.concatenate([arc, floor], axis=1)


def _tube_mesh(centre, heading, uv) -> trimesh.Trimesh:
    """Sweep sections along the centreline and close both ends with fans: a closed volume."""
    n, k, _ = uv.shape
    left = np.column_stack([-np.sin(heading), np.cos(heading), np.zeros(n)])
    verts = centre[:, None, :] + uv[..., :1] * left[:, None, :] + uv[..., 1:] * np.array([0, 0, 1.0])
    verts = verts.reshape(-1, 3)
    i, j = np.meshgrid(np.arange(n - 1), np.arange(k), indexing="ij")
    a = i * k + j
    b = i * k + (j + 1) % k
    c, d = a + k, b + k
    faces = np.concatenate([np.stack([a, b, d], -1).reshape(-1, 3), np.stack([a, d, c], -1).reshape(-1, 3)])
    ring = np.arange(k)
    caps: list = []
    for station, flip in ((0, False), (n - 1, True)):
        centre_idx = len(verts) + len(caps)
        idx = station * k + ring
        tri = np.column_stack([np.full(k, centre_idx), np.roll(idx, -1), idx])
        faces = np.vstack([faces, tri[:, ::-1] if flip else tri])
        caps.append(verts[idx].mean(axis=0))
    mesh = trimesh.Trimesh(np.vstack([verts, caps]), faces, process=False)
    if mesh.volume < 0:
        mesh.invert()
    return mesh


def _rock(rng, radius) -> trimesh.Trimesh:
    rock = trimesh.creation.icosphere(subdivisions=1, radius=1.0)
    verts = rock.vertices * (1.0 + 0.18 * rng.standard_normal((len(rock.vertices), 1)))
    verts = verts * radius * np.array([1.0 + 0.3 * rng.random(), 1.0 + 0.3 * rng.random(), 0.65])
    yaw = rng.uniform(0, 2 * np.pi)
    c, s_ = np.cos(yaw), np.sin(yaw)
    verts = verts @ np.array([[c, -s_, 0], [s_, c, 0], [0, 0, 1]]).T
    return trimesh.Trimesh(verts, rock.faces, process=False)


def _union(meshes: list[trimesh.Trimesh]) -> trimesh.Trimesh:
    try:
        return trimesh.boolean.union(meshes, engine="manifold")
    except Exception as err:  # manifold3d reports geometry it cannot join
        raise WorldError(f"world features cannot be joined to the tube ({err})") from None


class _Tube:
    """Arrays of one generated tube (main or branch)."""

    def __init__(
        self,
        cfg,
        rng,
        length,
        ds,
        width_range,
        height_range,
        roughness,
        start=(0.0, 0.0, 0.0),
        start_heading=0.0,
        features=True,
    ):
        n = int(round(length / ds)) + 1
        self.s = np.linspace(0.0, length, n)
        ds = self.s[1] - self.s[0]
        feat = cfg.featureless if features else None
        self.flat = _ramp_mask(self.s, feat.start, feat.length) if feat else np.zeros(n)
        w_lo, w_hi = width_range
        h_lo, h_hi = height_range
        kappa_max = 1.0 / (0.5 * w_hi + 0.5)
        xy, self.heading = _centreline(cfg, rng, self.s, ds, self.flat, kappa_max, start_heading)
        self.xy = np.asarray(start[:2]) + xy
        # Bulk dimensions shrunk by the roughness bound, so measured sizes stay in range.
        arc_spacing = 0.5 * np.pi * (0.5 * (w_lo + w_hi) + 0.5 * (h_lo + h_hi)) / ARC_POINTS
        disp, bound = _roughness_field(rng, n, ds, arc_spacing, roughness)
        scale = 1.0 - self.flat * (1.0 - (feat.roughness_scale if feat else 1.0))
        self.disp = disp * scale[:, None]
        w_nom = (w_lo + 2 * bound, w_hi - 2 * bound)
        h_nom = (h_lo, h_hi - bound)
        if w_nom[0] > w_nom[1] or h_nom[0] > h_nom[1]:
            raise WorldError(
                f"roughness {roughness} (±{bound:.2f} m) does not fit width_range "
                f"{list(width_range)} / height_range {list(height_range)}: widen the ranges "
                "or lower roughness"
            )
        self.width = self._in_range(rng, n, ds, 3.0, w_nom)
        self.height = self._in_range(rng, n, ds, 2.5, h_nom)
        self.exponent = 2.2 + 1.8 * ndtr(_smooth_1d(rng, n, 3.0 / ds))
        # Inside a featureless stretch the section is held at its value where the stretch begins.
        i0 = int(np.argmax(self.flat > 0.999))
        for arr in (self.width, self.height, self.exponent):
            arr[:] = arr * (1 - self.flat) + arr[i0] * self.flat
        self.bound = bound
        self.z = np.full(n, float(start[2]))

    @staticmethod
    def _in_range(rng, n, ds, corr, lo_hi):
        lo, hi = lo_hi
        return lo + (hi - lo) * ndtr(1.3 * _smooth_1d(rng, n, corr / ds))

    def floor_v(self, rng, ripple=0.01, mound=None):
        n = len(self.s)
        phase = rng.uniform(0, 2 * np.pi)
        fu = np.linspace(-0.5, 0.5, FLOOR_POINTS + 2)[1:-1]
        ripples = ripple * np.sin(2 * np.pi * self.s / 0.3 + phase)[:, None] * np.ones(FLOOR_POINTS)
        v = ripples + 0.004 * rng.standard_normal((n, FLOOR_POINTS))
        if mound is not None:
            v += mound[:, None] * (1.0 - 0.4 * (2 * fu[None, :]) ** 2)
        return v

    def mesh(self, floor_v) -> trimesh.Trimesh:
        uv = _section_uv(self.width, self.height, self.exponent, self.disp, floor_v)
        return _tube_mesh(np.column_stack([self.xy, self.z]), self.heading, uv)

    def point(self, s, u, v=0.0):
        """World point at arc length s, lateral offset u (left), height v above the floor."""
        i = int(np.clip(np.searchsorted(self.s, s), 0, len(self.s) - 1))
        left = np.array([-np.sin(self.heading[i]), np.cos(self.heading[i])])
        xy = self.xy[i] + u * left
        return np.array([xy[0], xy[1], self.z[i] + v])


def _steep_floor_remedies(cfg: LavaTubeWorld, where: float) -> str:
    """What would lower the floor's pitch, naming only the settings this tube has."""
    c = cfg.collapse
    if c is not None and c.at <= where <= c.at + c.length:
        return f"the collapse pile at {c.at:g} m is too steep: lengthen collapse.length or lower collapse.height"
    remedies = []
    if cfg.floor_elevation_change > 0:
        remedies.append(
            f"lower floor_elevation_change ({cfg.floor_elevation_change:g} m over a "
            f"{cfg.length:g} m tube) or lengthen the tube (world.length)"
        )
    if cfg.slope_deg:
        remedies.append(f"lower slope_deg ({cfg.slope_deg:g})")
    return "; ".join(remedies) or "raise max_pitch_deg"


def generate(cfg: LavaTubeWorld, seed: int) -> World:
    rng = np.random.default_rng([seed, 0x7AB])
    tube = _Tube(cfg, rng, cfg.length, cfg.station_spacing, cfg.width_range, cfg.height_range, cfg.roughness)
    s, n = tube.s, len(tube.s)
    ds = s[1] - s[0]

    # Floor elevation: smooth, peak-to-peak exactly the allowed change (paper: <= 0.5 m).
    base = gaussian_filter1d(rng.standard_normal(n), 1.2 * cfg.bend_wavelength / 4 / ds, mode="reflect")
    span = base.max() - base.min()
    tube.z = cfg.floor_elevation_change * (base - base.min()) / span if span > 0 else np.zeros(n)
    tube.z += s * np.tan(np.radians(cfg.slope_deg))
    tube.z -= tube.z[0]

    mound = np.zeros(n)
    if cfg.collapse is not None:
        c = cfg.collapse
        inside = (s >= c.at) & (s <= c.at + c.length)
        mound[inside] = c.height * 0.5 * (1 - np.cos(2 * np.pi * (s[inside] - c.at) / c.length))
    # The centreline must keep `clearance` above the (possibly raised) floor.
    tube.height = np.maximum(tube.height, cfg.clearance + mound + tube.bound)
    path_z = tube.z + mound
    pitch = np.degrees(np.arctan(np.abs(np.gradient(path_z, ds))))
    if pitch.max() > cfg.max_pitch_deg:
        raise WorldError(
            f"floor pitch reaches {pitch.max():.1f} deg, above max_pitch_deg {cfg.max_pitch_deg}: "
            + _steep_floor_remedies(cfg, s[np.argmax(pitch)])
        )

    parts = [tube.mesh(tube.floor_v(rng, mound=mound))]
    if cfg.branch is not None:
        parts.append(_branch_mesh(cfg, rng, tube))
    if cfg.skylight is not None:
        parts.append(_skylight_shaft(cfg.skylight, tube, rng))
    shell = _union(parts) if len(parts) > 1 else parts[0]
    if cfg.skylight is not None:
        shell = _open_shaft_top(shell)

    rocks, patches = _scatter_rocks(cfg, rng, tube, mound)
    if cfg.collapse is not None:
        rocks += _collapse_boulders(cfg.collapse, rng, tube, mound)
        for sc in np.arange(cfg.collapse.at, cfg.collapse.at + cfg.collapse.length, 0.5):
            p = tube.point(sc, 0.0)
            patches.append(MaterialPatch(p[0], p[1], 1.0, "rock"))
    mesh: Any = trimesh.util.concatenate([shell, *rocks]) if rocks else shell  # a Trimesh

    centreline = np.column_stack([tube.xy, path_z])
    facts = {
        "width_m": [float(tube.width.min() - 2 * tube.bound), float(tube.width.max() + 2 * tube.bound)],
        "centre_height_m": [float(tube.height.min()), float(tube.height.max() + tube.bound)],
        "floor_elevation_change_m": float(tube.z.max() - tube.z.min()),
        "rocks": len(rocks),
    }
    spec = {"type": "lava-tube", "seed": seed, **cfg.model_dump(mode="json", exclude={"seed", "type"})}
    log.info("lava tube: %.1f m, %d faces, %d rocks", cfg.length, len(mesh.faces), len(rocks))
    return World("lava-tube", mesh, centreline, False, "sand", spec, patches, facts)


def _branch_mesh(cfg, rng, tube: _Tube) -> trimesh.Trimesh:
    b = cfg.branch
    i = int(np.searchsorted(tube.s, b.at))
    sign = 1.0 if b.side == "left" else -1.0
    heading = tube.heading[i] + sign * np.radians(b.angle_deg)
    start = np.array([*tube.xy[i], tube.z[i]])
    h = max(b.height, 0.6)
    branch = _Tube(
        cfg,
        rng,
        b.length,
        cfg.station_spacing,
        (b.width, b.width + 0.8),
        (h * 0.6, h),
        0.4 * cfg.roughness,
        start=start,
        start_heading=heading,
        features=False,
    )
    branch.z = np.full(len(branch.s), tube.z[i]) + np.linspace(0, 0.2, len(branch.s))
    return branch.mesh(branch.floor_v(rng))


def _skylight_shaft(sky, tube: _Tube, rng) -> trimesh.Trimesh:
    """A rough vertical prism from inside the tube up through the roof to the surface."""
    mid = sky.at + 0.5 * sky.length
    i = int(np.searchsorted(tube.s, mid))
    centre = tube.point(mid, 0.0)
    k = 24
    ang = np.linspace(0, 2 * np.pi, k, endpoint=False)
    radius = np.array([0.5 * sky.length, 0.5 * sky.width_fraction * tube.width[i]])
    wobble = 1.0 + 0.1 * rng.standard_normal(k)
    local = np.column_stack([radius[0] * np.cos(ang), radius[1] * np.sin(ang)]) * wobble[:, None]
    c, s_ = np.cos(tube.heading[i]), np.sin(tube.heading[i])
    ring = local @ np.array([[c, -s_], [s_, c]]).T + centre[:2]
    z0 = centre[2] + 0.5 * tube.height[i]
    z1 = centre[2] + tube.height.max() + sky.depth
    verts = np.vstack([np.column_stack([ring, np.full(k, z0)]), np.column_stack([ring, np.full(k, z1)])])
    return _prism(verts, k)


def _prism(verts: np.ndarray, k: int) -> trimesh.Trimesh:
    faces = []
    for j in range(k):
        a, b = j, (j + 1) % k
        faces += [[a, b, b + k], [a, b + k, a + k]]
    bottom_c, top_c = 2 * k, 2 * k + 1
    for j in range(k):
        a, b = j, (j + 1) % k
        faces += [[bottom_c, b, a], [top_c, a + k, b + k]]
    centres = [verts[:k].mean(axis=0), verts[k:].mean(axis=0)]
    mesh = trimesh.Trimesh(np.vstack([verts, centres]), np.array(faces), process=False)
    mesh.fix_normals()
    return mesh


def _open_shaft_top(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """Remove the lid of the shaft so that the skylight opens to the sky."""
    top = mesh.vertices[:, 2].max()
    lid = np.all(mesh.vertices[mesh.faces][:, :, 2] > top - 1e-6, axis=1)
    out = mesh.copy()
    out.update_faces(~lid)
    out.remove_unreferenced_vertices()
    return out


def _scatter_rocks(cfg, rng, tube: _Tube, mound) -> tuple[list[trimesh.Trimesh], list[MaterialPatch]]:
    count = rng.poisson(cfg.rocks_per_metre * cfg.length)
    rocks, patches = [], []
    for _ in range(count):
        s_r = rng.uniform(0.5, cfg.length - 0.5)
        i = int(np.searchsorted(tube.s, s_r))
        if tube.flat[min(i, len(tube.flat) - 1)] > 0.5:
            continue  # the featureless stretch has a clean floor
        half = 0.5 * tube.width[i] - 0.15
        u = rng.uniform(-half, half)
        near_path = abs(u) < PATH_CORRIDOR
        radius = 0.03 + 0.02 * rng.random() if near_path else min(0.06 * rng.pareto(2.5) + 0.06, 0.4)
        radius = min(radius, 0.5 * (half - abs(u)) + 0.03)
        rock = _rock(rng, radius)
        centre = tube.point(s_r, u, mound[i] - 0.35 * 0.65 * radius)
        rock.apply_translation(centre)
        rocks.append(rock)
        if near_path:
            patches.append(MaterialPatch(centre[0], centre[1], radius, "rock"))
    return rocks, patches


def _collapse_boulders(c, rng, tube: _Tube, mound) -> list[trimesh.Trimesh]:
    """Blocks fallen from the roof, on the flanks of the pile (the crest stays passable)."""
    boulders = []
    for _ in range(c.boulders):
        s_b = rng.uniform(c.at, c.at + c.length)
        i = int(np.searchsorted(tube.s, s_b))
        half = 0.5 * tube.width[i] - 0.2
        if half <= PATH_CORRIDOR + 0.1:
            continue
        u = rng.choice([-1.0, 1.0]) * rng.uniform(PATH_CORRIDOR + 0.1, half)
        radius = min(rng.uniform(0.12, 0.45), 0.6 * (half - abs(u)) + 0.1)
        rock = _rock(rng, radius)
        rock.apply_translation(tube.point(s_b, u, mound[i] - 0.2 * radius))
        boulders.append(rock)
    return boulders
