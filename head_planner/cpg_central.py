"""The centralized CPG's head-side step (eq. 13): one offset for the whole body."""
from __future__ import annotations

import math

import numpy as np

from head_planner.core.admittance import admittance_step
from head_planner.core.cpg import CentralFeedback, signed_torque
from head_planner.core.params import CPGParams


def central_feedback_step(
    state: CentralFeedback, params: CPGParams, eps0: float, torques: np.ndarray, angles: np.ndarray, dt: float
) -> CentralFeedback:
    """Eq. (13): the global offset ε driven by the mean signed torque of the live joints.

    The forcing is -g τ̄ (ε shrinks when the environment bends the joints further); the
    sign and where it yields are derived in head_planner.core.cpg's docstring.
    """
    signed = [signed_torque(tau, th) for tau, th in zip(torques, angles) if math.isfinite(tau)]
    mean = float(np.mean(signed)) if signed else 0.0
    if params.feedback != "central":
        return CentralFeedback(eps0, 0.0, mean)
    force = -params.offset_feedback_gain * mean
    deviation, rate = admittance_step(state.offset - eps0, state.offset_rate, force, params.offset_gains, dt)
    offset = float(np.clip(eps0 + deviation, *params.offset_bounds))
    return CentralFeedback(offset, float(rate), mean)

