"""What a module computes from the head's broadcast: its own joint's setpoint.

The same functions run inside a module process and inside the in-process
controller, so both give the same numbers.
"""
from __future__ import annotations

import math

from head_planner.cpg import CentralFeedback, NeighborPhase, Oscillator, oscillator_step
from head_planner.params import CPGParams, ShapeParams
from head_planner.shape import edge_phases
from head_planner.shape_state import ShapeState, advance_state


def joint_setpoint(state: ShapeState, params: ShapeParams, s: float, t: float) -> float:
    """θd at arc length s and time t, dead-reckoning the wave if the state is older than t."""
    return shape_at(advance_state(state, params, t), s)


def shape_at(state: ShapeState, s: float) -> float:
    """h(s) at one arc length: shape_function for a single joint, in scalar arithmetic.

    A module evaluates one point; plain floats beat numpy's per-call overhead here.
    """
    edges, omega, amp = state.edges.tolist(), state.omega_s.tolist(), state.amplitude.tolist()
    if state.basis == "gaussian":
        psi = state.gaussian_width * (edges[1] - edges[0])
        weights = [math.exp(-0.5 * ((s - 0.5 * (a + b)) / psi) ** 2) for a, b in zip(edges[:-1], edges[1:])]
        total = sum(weights)
        amplitude = sum(w * a for w, a in zip(weights, amp)) / total
        return state.offset + amplitude * math.sin(omega[0] * s - state.temporal_phase)
    m = state.steepness
    laws = edge_phases(state).tolist()
    rising = [0.5 * (1.0 + math.tanh(0.5 * m * (s - e))) for e in edges]
    phase = amplitude = 0.0
    for j in range(len(omega)):
        window = rising[j] - rising[j + 1]
        if window != 0.0:
            phase += window * (laws[j] + omega[j] * (s - edges[j]))
            amplitude += window * amp[j]
    return state.offset + amplitude * math.sin(phase)


def cpg_joint_update(
    osc: Oscillator,
    params: CPGParams,
    eps0: float,
    central: CentralFeedback,
    torque: float,
    angle: float,
    previous: NeighborPhase | None,
    following: NeighborPhase | None,
    dt: float,
) -> tuple[Oscillator, float, NeighborPhase]:
    """A CPG module's step: its oscillator, from its own torque and its neighbours' phases."""
    return oscillator_step(osc, params, eps0, torque, angle, previous, following, central, dt)
