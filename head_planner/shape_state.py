"""The compact shape state that the head broadcasts and every module evaluates."""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from head_planner.params import ShapeParams, window_padding
from head_planner.windows import fixed_edges, head_window, maintain_windows, travelling_edges


#: Time differences below this are float rounding of the same tick, not elapsed time (s).
CLOCK_RESOLUTION = 1e-9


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


def _window_columns(state: ShapeState) -> dict[str, np.ndarray]:
    return {
        "omega_s": state.omega_s,
        "amplitude": state.amplitude,
        "omega_s_rate": state.omega_s_rate,
        "amplitude_rate": state.amplitude_rate,
    }


def _births(params: ShapeParams) -> dict[str, float]:
    return {"omega_s": params.wave.omega_s, "amplitude": params.wave.amplitude,
            "omega_s_rate": 0.0, "amplitude_rate": 0.0}


def with_phase(state: ShapeState, params: ShapeParams, temporal_phase: float, **changes) -> ShapeState:
    """A state at a new Ωt (and other changes) with its travelling windows re-anchored."""
    if state.basis in ("halfwave", "gaussian"):
        columns = {name: changes.get(name, value) for name, value in _window_columns(state).items()}
        first, cols, edges = maintain_windows(
            temporal_phase, state.first_index, columns, _births(params), window_padding(params)
        )
        changes.update(cols, first_index=first, edges=edges)
    return replace(state, temporal_phase=temporal_phase, **changes)


def initial_shape_state(params: ShapeParams, joint_s: np.ndarray, t: float = 0.0) -> ShapeState:
    """The unforced state at time t: every window nominal, phase on ωT t + initial phase."""
    wave = params.wave
    phase = params.initial_phase + wave.omega_t * t
    pad = window_padding(params)
    if params.travelling:
        count = 1
        first = math.floor(-phase / math.pi)
        edges = travelling_edges(phase, first, np.full(count, wave.omega_s))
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


def advance_state(state: ShapeState, params: ShapeParams, t: float) -> ShapeState:
    """Dead reckoning: carry the travelling wave to time t at its last phase rate.

    Window parameters and the offset are held; windows are born and retired as the
    wave moves, exactly as the head would do unforced.
    """
    elapsed = t - state.t
    if abs(elapsed) <= CLOCK_RESOLUTION:  # t_k + dt vs t_{k+1}: rounding, not lateness
        return state
    phase = state.temporal_phase + state.phase_rate * elapsed
    changes = {"t": t, "phase_deviation": state.phase_deviation + state.phase_deviation_rate * elapsed}
    if state.travelling and 0 <= head_window(phase, state.first_index) < state.n_windows:
        # Fast path for a module: same windows, re-anchored, while they still cover the body.
        edges = travelling_edges(phase, state.first_index, state.omega_s)
        if edges[0] <= -0.5 * window_padding(params):
            return replace(state, temporal_phase=phase, edges=edges, **changes)
    return with_phase(state, params, phase, **changes)
