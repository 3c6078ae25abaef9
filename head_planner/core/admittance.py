"""Second-order admittance dynamics, integrated exactly over a step.

Each compliant parameter obeys  M x'' + B x' + K x = f  (eq. 7, x the deviation
from nominal). The force is held over the step (zero-order hold), so the
discrete map below is the exact solution: stable and accurate at any loop rate,
50 Hz or 1 kHz alike, with steady state exactly f / K.
"""
from __future__ import annotations

import cmath
import math
from dataclasses import dataclass
from functools import lru_cache
from typing import TYPE_CHECKING, Any, overload

if TYPE_CHECKING:  # a float, or a numpy array of them: the step is elementwise arithmetic (no numpy at run time)
    import numpy as np


@dataclass(frozen=True)
class Admittance:
    """Diagonal entries of Mσ, Bσ, Kσ for one shape parameter (eq. 7)."""

    mass: float
    damping: float
    stiffness: float

    def __post_init__(self) -> None:
        for name in ("mass", "damping", "stiffness"):
            value = getattr(self, name)
            if not math.isfinite(value):
                raise ValueError(f"admittance {name} must be finite, got {value}")
        if self.mass <= 0 or self.stiffness <= 0 or self.damping < 0:
            raise ValueError(
                f"admittance needs mass > 0, stiffness > 0, damping >= 0; got {self}"
            )


@lru_cache(maxsize=256)
def zoh_step_matrices(gains: Admittance, dt: float) -> tuple[float, float, float, float, float, float]:
    """Exact discretization of eq. (7): (Φ11, Φ12, Φ21, Φ22, Γ1, Γ2) for state (x, x')."""
    if not dt > 0:
        raise ValueError(f"time step must be positive, got {dt}")
    m, b, k = gains.mass, gains.damping, gains.stiffness
    # A = [[0, 1], [-k/m, -b/m]]; expm(A dt) = e^{s dt} (cosh(q dt) I + sinh(q dt)/q (A - s I)).
    s = -b / (2 * m)
    q = cmath.sqrt(s * s - k / m)
    e = math.exp(s * dt)
    ch = cmath.cosh(q * dt).real
    sh = (cmath.sinh(q * dt) / q).real if abs(q) > 1e-12 else dt
    p11 = e * (ch - s * sh)
    p12 = e * sh
    p21 = e * (-k / m) * sh
    p22 = e * (ch + (-b / m - s) * sh)
    # Γ = A^{-1} (Φ - I) [0, 1/m]^T, A^{-1} = [[-b/k, -m/k], [1, 0]].
    g1 = (-b / k) * (p12 / m) + (-m / k) * ((p22 - 1) / m)
    g2 = p12 / m
    return p11, p12, p21, p22, g1, g2


@overload
def admittance_step(
    deviation: float, rate: float, force: float, gains: Admittance, dt: float
) -> tuple[float, float]: ...


@overload
def admittance_step(
    deviation: np.ndarray, rate: np.ndarray, force: float | np.ndarray, gains: Admittance, dt: float
) -> tuple[np.ndarray, np.ndarray]: ...


def admittance_step(deviation: Any, rate: Any, force: Any, gains: Admittance, dt: float) -> tuple[Any, Any]:
    """Advance eq. (7) by dt under a force held constant over the step (floats or numpy arrays)."""
    p11, p12, p21, p22, g1, g2 = zoh_step_matrices(gains, dt)
    return (
        p11 * deviation + p12 * rate + g1 * force,
        p21 * deviation + p22 * rate + g2 * force,
    )
