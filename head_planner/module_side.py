"""What a module computes from the head's broadcast: its own joint's setpoint.

The same functions run inside a module process and inside the in-process
controller, so both give the same numbers.
"""
from __future__ import annotations

import bisect
import math

from head_planner.cpg import CentralFeedback, NeighborPhase, Oscillator, oscillator_step
from head_planner.params import CPGParams, ShapeParams
from head_planner.shape import edge_phases
from head_planner.shape_state import ShapeState, advance_state


def joint_setpoint(state: ShapeState, params: ShapeParams, s: float, t: float) -> float:
    """θd at arc length s and time t, dead-reckoning the wave if the state is older than t."""
    return shape_at(advance_state(state, params, t), s)


_TANH_SATURATION = 19.1  # math.tanh(x) == 1.0 for x > 19.06


def _scalar_view(state: ShapeState) -> tuple:
    """The state's arrays as plain floats, memoized on the (immutable) state.

    The in-process controller evaluates one state at every joint; converting once
    saves most of a module's cost.
    """
    view = state.__dict__.get("_scalar_view")
    if view is None:
        view = (state.edges.tolist(), state.omega_s.tolist(), state.amplitude.tolist(),
                edge_phases(state).tolist() if state.basis != "gaussian" else None)
        object.__setattr__(state, "_scalar_view", view)
    return view


def shape_at(state: ShapeState, s: float) -> float:
    """h(s) at one arc length: shape_function for a single joint, in scalar arithmetic.

    A module evaluates one point; plain floats beat numpy's per-call overhead here.
    """
    edges, omega, amp, laws = _scalar_view(state)
    if state.basis == "gaussian":
        psi = state.gaussian_width * (edges[1] - edges[0])
        weights = [math.exp(-0.5 * ((s - 0.5 * (a + b)) / psi) ** 2) for a, b in zip(edges[:-1], edges[1:])]
        total = sum(weights)
        amplitude = sum(w * a for w, a in zip(weights, amp)) / total
        return state.offset + amplitude * math.sin(omega[0] * s - state.temporal_phase)
    half_m = 0.5 * state.steepness
    # Beyond |m(s - e)/2| > 19.1, tanh is exactly ±1 in double precision: only the
    # edges near s need evaluating, the windows away from s contribute exactly zero.
    reach = _TANH_SATURATION / half_m
    lo, hi = bisect.bisect_left(edges, s - reach), bisect.bisect_right(edges, s + reach)
    rising = [0.5 * (1.0 + math.tanh(half_m * (s - e))) for e in edges[lo:hi]]
    rising = [1.0] + rising + [0.0]  # the edges just before lo and at hi
    phase = amplitude = 0.0
    for j in range(max(lo - 1, 0), min(hi, len(omega))):
        window = rising[j - lo + 1] - rising[j - lo + 2]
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
