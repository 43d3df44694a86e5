"""Pose updates of the platoon, Eqs. (1)-(4) of the paper, as exact SE(2) compositions.

Step 1 (Eqs. 1-2): the lead's new pose from the follower's previous pose and the panel seen
after the lead moved:              T_world_lead(t) = T_world_follower(t-1) @ T_F_L
Step 2 (Eqs. 3-4): the follower's new pose from the lead's pose and the panel seen after the
follower moved:                    T_world_follower(t) = T_world_lead(t) @ inv(T_F_L')

With the laser at the follower's origin and the panel at the lead's, step 1 is Eq. (2) to the
letter. Eq. (4) as printed differs in two places (docs/method.md): its state vector writes
t_F / t_L for theta, and Eq. (3) uses theta_L for the bearing, where the follower's own new
heading theta_F = theta_L - phi' belongs (the bearing alpha' is measured in the follower's
frame). The composition above is the corrected form; ``paper_eq4`` keeps the printed one so
the difference can be shown.
"""

from __future__ import annotations

import math

import numpy as np

from ..geometry import se2
from .measurement import PaperMeasurement


def step1_lead(T_world_follower: np.ndarray, T_F_L: np.ndarray) -> np.ndarray:
    """Eqs. (1)-(2): the lead at cycle t."""
    return T_world_follower @ T_F_L


def step2_follower(T_world_lead: np.ndarray, T_F_L_prime: np.ndarray) -> np.ndarray:
    """Eqs. (3)-(4), corrected: the follower at cycle t."""
    return T_world_lead @ se2.inverse(T_F_L_prime)


def paper_eq2(follower: np.ndarray, m: PaperMeasurement) -> np.ndarray:
    """Eqs. (1)-(2) as printed: [x_L, y_L, theta_L] from [x_F, y_F, theta_F]_{t-1}."""
    x, y, th = follower
    beta = m.alpha + th - math.pi / 2  # Eq. (1)
    return np.array([x + m.rho * math.cos(beta), y + m.rho * math.sin(beta), th + m.phi])


def paper_eq4(lead: np.ndarray, m: PaperMeasurement) -> np.ndarray:
    """Eqs. (3)-(4) as printed (beta' uses theta_L)."""
    x, y, th = lead
    beta = m.alpha + th - math.pi / 2  # Eq. (3) as printed
    return np.array([x - m.rho * math.cos(beta), y - m.rho * math.sin(beta), th - m.phi])


def paper_eq4_corrected(lead: np.ndarray, m: PaperMeasurement) -> np.ndarray:
    """Eqs. (3)-(4) with the follower's own heading theta_F = theta_L - phi' in beta'."""
    x, y, th_lead = lead
    th = th_lead - m.phi
    beta = m.alpha + th - math.pi / 2
    return np.array([x - m.rho * math.cos(beta), y - m.rho * math.sin(beta), th])
