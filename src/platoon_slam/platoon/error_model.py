"""The panel measurement's error as a function of separation and relative angle (paper Sec.
4.2 fits a 4th-order polynomial to its sand-pit measurements; so do we, and the graph takes
each panel factor's standard deviations from it).

The model gives RMS errors: of the position (the norm of the x, y error) and of the heading,
each a full polynomial of total order ``order`` in the separation rho (m) and the absolute
relative heading theta (rad), evaluated inside the calibrated ranges only (a 4th-order
polynomial must not be extrapolated) and never below its floor.
"""

from __future__ import annotations

import math

import numpy as np

from ..config import GraphConfig, PanelErrorModel, PanelNoiseConfig
from ..geometry import se2


def terms(rho, theta, order: int) -> np.ndarray:
    """The monomials rho^i theta^j, i + j <= order, as columns (in a fixed order)."""
    rho, theta = np.atleast_1d(rho), np.atleast_1d(theta)
    return np.column_stack([rho**i * theta**j for i in range(order + 1) for j in range(order + 1 - i)])


def fit(
    rho: np.ndarray, theta: np.ndarray, position_rms: np.ndarray, heading_rms_deg: np.ndarray, order: int = 4
) -> PanelErrorModel:
    """Least-squares polynomials through per-cell RMS errors of a calibration grid."""
    A = terms(rho, theta, order)
    position = np.linalg.lstsq(A, position_rms, rcond=None)[0]
    heading = np.linalg.lstsq(A, heading_rms_deg, rcond=None)[0]
    return PanelErrorModel(
        order=order,
        separation_range=(float(rho.min()), float(rho.max())),
        angle_range=(float(theta.min()), float(theta.max())),
        position=position.tolist(),
        heading_deg=heading.tolist(),
        floor_m=float(0.5 * position_rms.min()),
        floor_deg=float(0.5 * heading_rms_deg.min()),
    )


def sigmas(model: PanelErrorModel, T_follower_lead: np.ndarray) -> tuple[float, float]:
    """(per-axis position sigma in m, heading sigma in rad) for one panel measurement."""
    x, y, heading = se2.to_xytheta(T_follower_lead)
    rho = float(np.clip(math.hypot(x, y), *model.separation_range))
    theta = float(np.clip(abs(heading), *model.angle_range))
    A = terms(rho, theta, model.order)[0]
    position = max(float(A @ np.asarray(model.position)), model.floor_m)
    heading_deg = max(float(A @ np.asarray(model.heading_deg)), model.floor_deg)
    return position / math.sqrt(2.0), math.radians(heading_deg)  # the norm's RMS spread over x and y


def panel_sigmas(panel: PanelNoiseConfig, T_follower_lead: np.ndarray) -> tuple[float, float]:
    """The graph's (per-axis position, heading) sigmas for one panel measurement: from the
    calibrated model where there is one, else the configured constants."""
    if panel.error_model is not None:
        return sigmas(panel.error_model, T_follower_lead)
    return panel.sigma_m, math.radians(panel.sigma_deg)


def _compose_jacobians(A: np.ndarray, B: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Jacobians of [x, y, theta](A @ B) with respect to A's and B's [x, y, theta]."""
    c, s = A[0, 0], A[1, 0]
    xb, yb = B[0, 2], B[1, 2]
    J_A = np.array([[1.0, 0.0, -s * xb - c * yb], [0.0, 1.0, c * xb - s * yb], [0.0, 0.0, 1.0]])
    J_B = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return J_A, J_B


def _inverse_jacobian(T: np.ndarray) -> np.ndarray:
    """Jacobian of [x, y, theta](T^-1) with respect to T's [x, y, theta]."""
    c, s = T[0, 0], T[1, 0]
    x, y = T[0, 2], T[1, 2]
    return np.array([[-c, -s, s * x - c * y], [s, -c, c * x + s * y], [0.0, 0.0, -1.0]])


def measurement_covariance(cfg: GraphConfig, T_follower_lead: np.ndarray) -> np.ndarray:
    """diag(position sigma^2 per axis, twice, heading sigma^2) of one panel measurement."""
    position, heading = panel_sigmas(cfg.panel, T_follower_lead)
    return np.diag([position**2, position**2, heading**2])


def propagate(cfg: GraphConfig, steps: list[tuple[np.ndarray, np.ndarray]]) -> list[np.ndarray]:
    """The lead's pose covariance after each cycle of the platoon chain (Eqs. 1-4 alone), from
    the panel error model: ``steps`` are (T_follower_lead of step 1, of step 2) per cycle,
    from a start known exactly. Step 1: lead = follower @ m1; step 2: follower = lead @ m2^-1.
    First-order propagation: the paper's predicted error growth (Sec. 4.2, Fig. 9)."""
    P_follower, T_follower = np.zeros((3, 3)), np.eye(3)
    out = []
    for m1, m2 in steps:
        J_A, J_B = _compose_jacobians(T_follower, m1)
        P_lead = J_A @ P_follower @ J_A.T + J_B @ measurement_covariance(cfg, m1) @ J_B.T
        T_lead = T_follower @ m1
        inverse = se2.inverse(m2)
        J_A, J_B = _compose_jacobians(T_lead, inverse)
        J_m2 = J_B @ _inverse_jacobian(m2)
        P_follower = J_A @ P_lead @ J_A.T + J_m2 @ measurement_covariance(cfg, m2) @ J_m2.T
        T_follower = T_lead @ inverse
        out.append(P_lead)
    return out
