"""What a module computes from the head's broadcast: its own joint's setpoint (no numpy).

The same functions run inside a module process and inside the in-process
controller, so both give the same numbers. A module computer imports this
without numpy: the broadcast state is held as plain floats (PlainShapeState),
and one point of the shape is cheaper in scalar arithmetic anyway.
"""
from __future__ import annotations

import bisect
import math
from dataclasses import dataclass, fields
from functools import lru_cache
from typing import Sequence

from head_planner.core.cpg import CentralFeedback, NeighborPhase, Oscillator, oscillator_step
from head_planner.core.params import CPGParams, ShapeParams, TRAVELLING_BASES, window_births, window_padding
from head_planner.core.window_edges import edge_phases, head_window, maintain_windows, travelling_edges

#: Time differences below this are float rounding of the same tick, not elapsed time (s).
CLOCK_RESOLUTION = 1e-9
#: Per-window columns of a state; a window born in dead reckoning takes window_births.
WINDOW_COLUMNS = ("omega_s", "amplitude", "omega_s_rate", "amplitude_rate")


@dataclass(frozen=True)
class PlainShapeState:
    """head_planner.shape_state.ShapeState in plain floats and tuples (the same fields)."""

    t: float
    basis: str
    steepness: float
    gaussian_width: float
    temporal_phase: float
    phase_rate: float
    phase_deviation: float
    phase_deviation_rate: float
    offset: float
    offset_rate: float
    first_index: int
    edges: tuple = ()
    omega_s: tuple = ()
    amplitude: tuple = ()
    omega_s_rate: tuple = ()
    amplitude_rate: tuple = ()

    @property
    def travelling(self) -> bool:
        return self.basis in TRAVELLING_BASES

    @property
    def edge_phases(self) -> Sequence[float]:
        """Phase at each window edge (window_edges.edge_phases)."""
        if self.basis in TRAVELLING_BASES:
            return _travelling_edge_phases(self.first_index, len(self.edges))
        return edge_phases(False, self.first_index, self.temporal_phase, self.omega_s, self.edges)


@lru_cache(maxsize=256)
def _travelling_edge_phases(first_index: int, n_edges: int) -> tuple[float, ...]:
    """kπ at the edges of travelling windows: the same for every state with these windows, and
    a module asks for them on every update (the index moves on by one per half-wave)."""
    return tuple(edge_phases(True, first_index, 0.0, (), range(n_edges)))


_FIELDS = tuple(f.name for f in fields(PlainShapeState))
_SEQUENCES = frozenset(("edges",) + WINDOW_COLUMNS)
_FLOAT_ONLY = frozenset({float})


def quick_replace(obj, changes: dict, cached: tuple = ()):
    """dataclasses.replace for a frozen dataclass without __post_init__, at a seventh of its cost.

    On a module's path twice a tick. ``cached``: cached_property names to drop (they depend on fields).
    """
    new = object.__new__(type(obj))
    values = new.__dict__
    values.update(obj.__dict__)
    for name in cached:
        values.pop(name, None)
    values.update(changes)
    return new


def plain_state(source) -> PlainShapeState:
    """The state of anything with its fields: the head's ShapeState or a validated wire message."""
    if isinstance(source, PlainShapeState):
        return source
    values = {}
    for name in _FIELDS:
        value = getattr(source, name)
        if name in _SEQUENCES:
            if type(value) is not tuple or not {*map(type, value)} <= _FLOAT_ONLY:  # a decoded message's are
                value = tuple(value.tolist() if hasattr(value, "tolist") else map(float, value))
        elif name == "basis":
            value = str(value)
        else:
            value = int(value) if name == "first_index" else float(value)
        values[name] = value
    state = object.__new__(PlainShapeState)  # every field converted: the frozen __init__ adds nothing
    state.__dict__.update(values)
    return state


def plain_from_message(msg) -> PlainShapeState:
    """plain_state of a strictly decoded ShapeState message, whose fields have the plain types
    already (floats, an int, a str, tuples of floats): no conversion, on a module's path per state."""
    state = object.__new__(PlainShapeState)
    state.__dict__.update({name: getattr(msg, name) for name in _FIELDS})
    return state


def central_feedback(msg) -> CentralFeedback:
    """The centralized CPG feedback of a CpgFeedback message."""
    if not hasattr(msg, "mean_signed_torque"):
        raise ValueError(f"a {type(msg).__name__} carries no CPG feedback")
    return CentralFeedback(msg.cpg_offset, msg.cpg_offset_rate, msg.mean_signed_torque)


def advance_plain(state: PlainShapeState, params: ShapeParams, t: float) -> PlainShapeState:
    """Dead reckoning: carry the travelling wave to time t at its last phase rate.

    Window parameters and the offset are held; windows are born and retired as the
    wave moves, exactly as the head would do unforced.
    """
    elapsed = t - state.t
    if abs(elapsed) <= CLOCK_RESOLUTION:  # t_k + dt vs t_{k+1}: rounding, not lateness
        return state
    phase = state.temporal_phase + state.phase_rate * elapsed
    changes = {"t": t, "temporal_phase": phase,
               "phase_deviation": state.phase_deviation + state.phase_deviation_rate * elapsed}
    if not state.travelling:
        return quick_replace(state, changes)
    pad = window_padding(params)
    if 0 <= head_window(phase, state.first_index) < len(state.omega_s):
        # Fast path for a module: same windows, re-anchored, while they still cover the body.
        edges = travelling_edges(phase, state.first_index, state.omega_s)
        if edges[0] <= -0.5 * pad:
            return quick_replace(state, {**changes, "edges": tuple(edges)})
    columns = {name: getattr(state, name) for name in WINDOW_COLUMNS}
    first, cols, edges = maintain_windows(phase, state.first_index, columns, window_births(params), pad)
    return quick_replace(state, {**changes, "first_index": first, "edges": tuple(edges),
                                 **{k: tuple(v) for k, v in cols.items()}})


def joint_setpoint(state, params: ShapeParams, s: float, t: float) -> float:
    """θd at arc length s and time t, dead-reckoning the wave if the state is older than t."""
    return shape_at(advance_plain(memoized_plain(state), params, t), s)


def joint_setpoints(state, params: ShapeParams, joint_s: Sequence[float], t: float) -> list[float]:
    """joint_setpoint at every arc length of joint_s (plain floats), the state made plain and advanced once."""
    return shape_at_joints(advance_plain(memoized_plain(state), params, t), joint_s)


def memoized_plain(state) -> PlainShapeState:
    """plain_state of a head state, kept on the (immutable) state: one conversion for every joint."""
    if isinstance(state, PlainShapeState):
        return state
    plain = state.__dict__.get("_plain")
    if plain is None:
        plain = plain_state(state)
        object.__setattr__(state, "_plain", plain)
    return plain


_TANH_SATURATION = 19.1  # math.tanh(x) == 1.0 for x > 19.06


def shape_at(state: PlainShapeState, s: float) -> float:
    """h(s) at one arc length (eqs. 1, 10-12): shape_function for a single joint."""
    edges, omega, amp = state.edges, state.omega_s, state.amplitude
    if state.basis == "gaussian":
        psi = state.gaussian_width * (edges[1] - edges[0])
        weights = [math.exp(-0.5 * ((s - 0.5 * (a + b)) / psi) ** 2) for a, b in zip(edges[:-1], edges[1:])]
        total = sum(weights)
        amplitude = sum(w * a for w, a in zip(weights, amp)) / total
        return state.offset + amplitude * math.sin(omega[0] * s - state.temporal_phase)
    laws = state.edge_phases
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


def shape_at_joints(state: PlainShapeState, joint_s: Sequence[float]) -> list[float]:
    """shape_at at every arc length of joint_s: the same floats, with the state's lookups done once."""
    if state.basis == "gaussian":
        return [shape_at(state, s) for s in joint_s]
    edges, omega, amp, laws, offset = state.edges, state.omega_s, state.amplitude, state.edge_phases, state.offset
    half_m = 0.5 * state.steepness
    reach = _TANH_SATURATION / half_m
    n_windows, tanh, sin = len(omega), math.tanh, math.sin
    left, right = bisect.bisect_left, bisect.bisect_right
    values = []
    for s in joint_s:
        lo, hi = left(edges, s - reach), right(edges, s + reach)
        # as shape_at: rising[i] is σ at edge lo - 1 + i, 1 before lo and 0 from hi on
        rising = [1.0, *[0.5 * (1.0 + tanh(half_m * (s - e))) for e in edges[lo:hi]], 0.0]
        first, stop = max(lo - 1, 0), min(hi, n_windows)
        k = first - lo + 1  # rising[k] is σ at edges[first]
        phase = amplitude = 0.0
        for start, end, law, w, e, a in zip(rising[k:], rising[k + 1:], laws[first:stop], omega[first:stop],
                                            edges[first:stop], amp[first:stop]):
            window = start - end
            if window != 0.0:
                phase += window * (law + w * (s - e))
                amplitude += window * a
        values.append(offset + amplitude * sin(phase))
    return values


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
