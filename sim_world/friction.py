"""The sleeve: isotropic, regularized Coulomb friction with the ground (pure numpy).

The world is planar and has no ground body: PyBullet ground contact costs ~10x the
rest of a step (SIM-NOTES), so each rigid piece gets this force at its centre of mass
instead, with the normal load of gravity, m g, in the horizontal plane.
"""
from __future__ import annotations

import numpy as np


def coulomb_friction(velocity_xy: np.ndarray, mass: np.ndarray, mu: float, g: float, eps: float) -> np.ndarray:
    """F = -mu m g v / sqrt(|v|^2 + eps^2) per piece, shape (n, 2).

    Regularized so the force is smooth through v = 0: below eps (m/s) it acts like
    viscous damping of rate mu g / eps, which the explicit step must resolve
    (stable while mu g dt / eps < 2).
    """
    v = np.asarray(velocity_xy, dtype=float)
    speed = np.sqrt(np.einsum("ij,ij->i", v, v) + eps * eps)
    return -(mu * g * np.asarray(mass) / speed)[:, None] * v
