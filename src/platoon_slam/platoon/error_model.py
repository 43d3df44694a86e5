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

from ..config import GraphConfig, PanelErrorModel
from ..geometry import se2


def terms(rho, theta, order: int) -> np.ndarray:
    """The monomials rho^i theta^j, i + j <= order, as columns (in a fixed order)."""
    rho, theta = np.atleast_1d(rho), np.atleast_1d(theta)
    return np.column_stack([rho**i * theta**j for i in range(order + 1) for j in range(order + 1 - i)])


def fit(rho: np.ndarray, theta: np.ndarray, position_rms: np.ndarray, heading_rms_deg: np.ndarray,
        order: int = 4) -> PanelErrorModel:
    """Least-squares polynomials through per-cell RMS errors of a calibration grid."""
    A = terms(rho, theta, order)
    position = np.linalg.lstsq(A, position_rms, rcond=None)[0]
    heading = np.linalg.lstsq(A, heading_rms_deg, rcond=None)[0]
    return PanelErrorModel(order=order, separation_range=(float(rho.min()), float(rho.max())),
                           angle_range=(float(theta.min()), float(theta.max())),
                           position=position.tolist(), heading_deg=heading.tolist(),
                           floor_m=float(0.5 * position_rms.min()), floor_deg=float(0.5 * heading_rms_deg.min()))


def sigmas(model: PanelErrorModel, T_follower_lead: np.ndarray) -> tuple[float, float]:
    """(per-axis position sigma in m, heading sigma in rad) for one panel measurement."""
    x, y, heading = se2.to_xytheta(T_follower_lead)
    rho = float(np.clip(math.hypot(x, y), *model.separation_range))
    theta = float(np.clip(abs(heading), *model.angle_range))
    A = terms(rho, theta, model.order)[0]
    position = max(float(A @ np.asarray(model.position)), model.floor_m)
    heading_deg = max(float(A @ np.asarray(model.heading_deg)), model.floor_deg)
    return position / math.sqrt(2.0), math.radians(heading_deg)  # the norm's RMS spread over x and y


def panel_sigmas(cfg: GraphConfig, T_follower_lead: np.ndarray) -> tuple[float, float]:
    """The graph's (per-axis position, heading) sigmas for one panel measurement: from the
    calibrated model where there is one, else the configured constants."""
    if cfg.panel_error_model is not None:
        return sigmas(cfg.panel_error_model, T_follower_lead)
    return cfg.panel_sigma_m, math.radians(cfg.panel_sigma_deg)
