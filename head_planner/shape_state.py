"""The compact shape state that the head broadcasts and every module evaluates."""
from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np

from head_planner.core.module_side import (CLOCK_RESOLUTION, WINDOW_COLUMNS, PlainShapeState, advance_plain, plain_state,
                                           quick_replace)
from head_planner.core.params import ShapeParams, window_births, window_padding
from head_planner.core.window_edges import maintain_windows, travelling_edges
from head_planner.windows import fixed_edges


@dataclass(frozen=True)
class ShapeState:
    """Everything needed to evaluate the shape at any s and to dead-reckon it forward.

    Arrays are per window (W) and edges (W+1); treat them as read-only.
    """

    t: float  # controller time of this state (s)
    basis: str
    steepness: float  # m of eq. (11)
    gaussian_width: float  # ψ as a fraction of a window's length (eq. 10)
    temporal_phase: float  # Ωt (rad)
    phase_rate: float  # dΩt/dt (rad/s)
    phase_deviation: float  # Ωt - ωT t - initial phase (rad), deviation form of eq. (7)
    phase_deviation_rate: float  # rad/s
    offset: float  # κ (rad)
    offset_rate: float  # rad/s
    first_index: int  # phase index k of window 0: it spans φ in [kπ, (k+1)π]
    edges: np.ndarray = field(repr=False)
    omega_s: np.ndarray = field(repr=False)  # ωs,j (rad per body length)
    amplitude: np.ndarray = field(repr=False)  # A_j (rad)
    omega_s_rate: np.ndarray = field(repr=False)
    amplitude_rate: np.ndarray = field(repr=False)

    @property
    def n_windows(self) -> int:
        return len(self.omega_s)

    @property
    def travelling(self) -> bool:
        return self.basis in ("halfwave", "gaussian")


_FIELD_NAMES = frozenset(f.name for f in fields(ShapeState))


def with_phase(state: ShapeState, params: ShapeParams, temporal_phase: float, **changes) -> ShapeState:
    """A state at a new Ωt (and other changes) with its travelling windows re-anchored."""
    if state.basis in ("halfwave", "gaussian"):
        columns = {name: _float_list(changes.get(name, getattr(state, name))) for name in WINDOW_COLUMNS}
        first, cols, edges = maintain_windows(
            temporal_phase, state.first_index, columns, window_births(params), window_padding(params)
        )
        changes.update({name: np.array(v) for name, v in cols.items()}, first_index=first, edges=np.array(edges))
    else:
        changes.update({name: np.asarray(changes[name], dtype=float) for name in WINDOW_COLUMNS if name in changes})
    changes["temporal_phase"] = temporal_phase
    if not changes.keys() <= _FIELD_NAMES:
        raise TypeError(f"ShapeState has no fields {sorted(changes.keys() - _FIELD_NAMES)}")
    # dataclasses.replace without its __init__ (nothing to check: no __post_init__), dropping the
    # old state's memo of its plain form (module_side.memoized_plain)
    return quick_replace(state, changes, ("_plain",))


def _float_list(values) -> list:
    """A window column as a list of floats (a list as it is: the head's own columns are lists of floats)."""
    return values if type(values) is list else np.asarray(values).tolist()


def initial_shape_state(params: ShapeParams, joint_s: np.ndarray, t: float = 0.0) -> ShapeState:
    """The unforced state at time t: every window nominal, phase on ωT t + initial phase."""
    wave = params.wave
    phase = params.initial_phase + wave.omega_t * t
    pad = window_padding(params)
    if params.travelling:
        count = 1
        first = math.floor(-phase / math.pi)
        edges = np.array(travelling_edges(phase, first, [wave.omega_s] * count))
    else:
        edges = fixed_edges(np.asarray(joint_s, dtype=float), params.basis, pad)
        count, first = len(edges) - 1, 0
    state = ShapeState(
        t=t, basis=params.basis, steepness=params.steepness, gaussian_width=params.gaussian_width,
        temporal_phase=phase, phase_rate=wave.omega_t, phase_deviation=0.0, phase_deviation_rate=0.0,
        offset=wave.offset, offset_rate=0.0, first_index=first, edges=edges,
        omega_s=np.full(count, wave.omega_s), amplitude=np.full(count, wave.amplitude),
        omega_s_rate=np.zeros(count), amplitude_rate=np.zeros(count),
    )
    return with_phase(state, params, phase)


def from_plain(plain: PlainShapeState) -> ShapeState:
    """The head's (array) form of a plain state."""
    values = {f.name: getattr(plain, f.name) for f in fields(ShapeState)}
    arrays: dict[str, Any] = {name: np.array(v) if isinstance(v, tuple) else v for name, v in values.items()}
    return ShapeState(**arrays)


def advance_state(state: ShapeState, params: ShapeParams, t: float) -> ShapeState:
    """Dead reckoning (module_side.advance_plain) of a head state: the standby head's takeover."""
    if abs(t - state.t) <= CLOCK_RESOLUTION:
        return state
    return from_plain(advance_plain(plain_state(state), params, t))
