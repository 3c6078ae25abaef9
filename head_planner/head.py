"""The head's step of the shape-based controller: torques -> shape force -> admittance (eqs. 7-8)."""
from __future__ import annotations

import math
from typing import Any

import numpy as np

from head_planner.core.admittance import Admittance, admittance_step, zoh_step_matrices
from head_planner.core.module_side import memoized_plain
from head_planner.core.params import ShapeParams
from head_planner.shape_force import shape_forces
from head_planner.shape_state import ShapeState, with_phase


def _comply(value, rate, nominal: float, force, gains: Admittance, dt: float,
            bounds=None) -> tuple[list[float], list[float]]:
    """One eq. (7) step of a parameter about its nominal; a bound stops it and its rate.

    Window by window in plain floats: admittance_step's and np.clip's arithmetic, operation
    for operation (a dozen windows cost numpy more in calls than in arithmetic).
    """
    p11, p12, p21, p22, g1, g2 = zoh_step_matrices(gains, dt)
    values, rates = [], []
    for v, r, f in zip(value, rate, force):
        deviation = v - nominal
        values.append(nominal + (p11 * deviation + p12 * r + g1 * f))
        rates.append(p21 * deviation + p22 * r + g2 * f)
    # numpy's min or max of values with a NaN is NaN, which no bound stops
    if bounds is not None and not any(map(math.isnan, values)):
        low, high = bounds
        if min(values) < low or max(values) > high:
            clipped = [c if c < high else high for c in (v if v > low else low for v in values)]
            rates = [0.0 if c != v else r for c, v, r in zip(clipped, values, rates)]
            values = clipped
    return values, rates


def head_step(
    state: ShapeState, params: ShapeParams, joint_s: np.ndarray, joint_torque: np.ndarray, t: float, dt: float
) -> ShapeState:
    """Advance the shape state from state.t to t = state.t + dt under measured torques.

    joint_torque is τext, the torque the environment applies to each active joint
    (N·m); a NaN (a silent module) contributes no shape force.
    """
    wave, compliant = params.wave, params.compliant
    changes: dict[str, Any] = {}
    if compliant:
        tau = np.asarray(joint_torque, dtype=float)
        tau = np.where(np.isfinite(tau), tau, 0.0)
        force = shape_forces(state, joint_s, tau, with_omega_s="omega_s" in compliant)
        plain = memoized_plain(state)  # the windows as plain floats
    if "amplitude" in compliant:
        changes["amplitude"], changes["amplitude_rate"] = _comply(
            plain.amplitude, plain.amplitude_rate, wave.amplitude, force.amplitude.tolist(),
            params.amplitude_gains, dt, params.amplitude_bounds)
    if "omega_s" in compliant:
        changes["omega_s"], changes["omega_s_rate"] = _comply(
            plain.omega_s, plain.omega_s_rate, wave.omega_s, force.omega_s.tolist(),
            params.omega_s_gains, dt, params.omega_s_bounds)
    if "offset" in compliant:
        offset, offset_rate = admittance_step(state.offset - wave.offset, state.offset_rate,
                                              float(force.offset), params.offset_gains, dt)
        changes["offset"], changes["offset_rate"] = wave.offset + offset, offset_rate
    deviation, deviation_rate = state.phase_deviation, state.phase_deviation_rate
    if "phase" in compliant:
        # Deviation form of eq. (7) about the moving nominal ωT t (EQUATIONS.md).
        deviation, deviation_rate = admittance_step(deviation, deviation_rate, float(force.temporal_phase),
                                                    params.phase_gains, dt)
    phase = params.initial_phase + wave.omega_t * t + deviation
    return with_phase(
        state, params, phase, t=t, phase_rate=wave.omega_t + deviation_rate,
        phase_deviation=deviation, phase_deviation_rate=deviation_rate, **changes,
    )
