"""The head's step of the shape-based controller: torques -> shape force -> admittance (eqs. 7-8)."""
from __future__ import annotations

import numpy as np

from head_planner.core.admittance import Admittance, admittance_step
from head_planner.core.params import ShapeParams
from head_planner.shape_force import shape_forces
from head_planner.shape_state import ShapeState, with_phase


def _comply(value, rate, nominal, force, gains: Admittance, dt: float, bounds=None):
    """One eq. (7) step of a parameter about its nominal; a bound stops it and its rate."""
    deviation, rate = admittance_step(np.asarray(value) - nominal, np.asarray(rate), force, gains, dt)
    value = nominal + deviation
    if bounds is not None and (value.min() < bounds[0] or value.max() > bounds[1]):
        clipped = np.clip(value, *bounds)
        rate = np.where(clipped != value, 0.0, rate)
        value = clipped
    return value, rate


def head_step(
    state: ShapeState, params: ShapeParams, joint_s: np.ndarray, joint_torque: np.ndarray, t: float, dt: float
) -> ShapeState:
    """Advance the shape state from state.t to t = state.t + dt under measured torques.

    joint_torque is τext, the torque the environment applies to each active joint
    (N·m); a NaN (a silent module) contributes no shape force.
    """
    wave, compliant = params.wave, params.compliant
    changes = {}
    if compliant:
        tau = np.asarray(joint_torque, dtype=float)
        tau = np.where(np.isfinite(tau), tau, 0.0)
        force = shape_forces(state, joint_s, tau, with_omega_s="omega_s" in compliant)
    if "amplitude" in compliant:
        changes["amplitude"], changes["amplitude_rate"] = _comply(
            state.amplitude, state.amplitude_rate, wave.amplitude, force.amplitude,
            params.amplitude_gains, dt, params.amplitude_bounds)
    if "omega_s" in compliant:
        changes["omega_s"], changes["omega_s_rate"] = _comply(
            state.omega_s, state.omega_s_rate, wave.omega_s, force.omega_s,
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
