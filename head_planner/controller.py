"""The named controllers of the paper's comparison, and their in-process composition.

`InProcessController.step` is exactly the head step followed by each module's
own update, the split the distributed system runs across processes. The catalogue
of names and parameters is head_planner.core.presets.
"""
from __future__ import annotations

import bisect
import math
from typing import Sequence

import numpy as np

from head_planner.core.cpg import (
    CentralFeedback, NeighborPhase, Oscillator, initial_oscillators, nominal_offset, uniform_spacing,
)
from head_planner.cpg_central import central_feedback_step
from head_planner.head import head_step
from head_planner.core.module_side import cpg_joint_update, joint_setpoints, memoized_plain
from head_planner.core.params import CPGParams, ShapeParams
from head_planner.core.presets import CONTROLLER_NAMES, controller_params  # noqa: F401 (re-exported)
from head_planner.shape_state import ShapeState, initial_shape_state
from head_planner.windows import windows_on_body


def _fold_extremes(low: float, high: float, values: tuple) -> tuple[float, float]:
    """(min(low, values.min()), max(high, values.max())) as numpy would give it: a NaN among
    the values makes numpy's min and max NaN, which leaves low and high as they are."""
    if any(map(math.isnan, values)):
        return low, high
    return min(low, min(values)), max(high, max(values))


class InProcessController:
    """One controller for one robot, head and modules in this process."""

    #: `params` as the one kind it is: set in __init__ for a CPG or a shape-based controller only
    _cpg: CPGParams
    _shape: ShapeParams

    def __init__(self, name: str, params: ShapeParams | CPGParams, joint_s: np.ndarray, record: bool = False):
        self.name, self.params = name, params
        self.joint_s = np.asarray(joint_s, dtype=float)
        self._joint_s_list = self.joint_s.tolist()  # the module side's plain floats
        self.is_cpg = isinstance(params, CPGParams)
        self.state: ShapeState | None = None
        self.record = record
        self._trace: dict[str, list] = {"t": [], "theta_d": [], "phase": [], "n_windows": [], "windows": []}
        wave = params.wave
        # running [amplitude min, max, ωs min, max, |phase deviation| max], from the nominal wave
        self._excursions = [wave.amplitude, wave.amplitude, wave.omega_s, wave.omega_s, 0.0]
        if isinstance(params, CPGParams):
            self._cpg = params
            self.eps0 = nominal_offset(params, uniform_spacing(self.joint_s))
            self.central = CentralFeedback(self.eps0, 0.0, 0.0)
            self.oscillators: list[Oscillator] | None = None
            self.messages: list[NeighborPhase] = []
            self.spacing = uniform_spacing(self.joint_s)
            # Ωt of the mean oscillator phase: mean φ_i = Ωt + π/2 - ωs,0 mean s_i at the nominal wave
            self._mean_phase_to_omega_t = params.wave.omega_s * float(np.mean(self.joint_s)) - math.pi / 2
        else:
            self._shape = params

    @property
    def omega_t(self) -> float:
        return self.params.wave.omega_t

    def step(self, joint_angles: np.ndarray, joint_torques: np.ndarray, t: float, dt: float) -> np.ndarray:
        """One control tick at time t: every module's update, then the head's step for t + dt.

        This is the distributed dataflow: modules act on the head's last broadcast (made
        for this tick from the previous tick's feedback) while the head turns this tick's
        feedback into the broadcast for the next. Returns the active joints' setpoints (rad).
        """
        angles = np.asarray(joint_angles, dtype=float)
        torques = np.asarray(joint_torques, dtype=float)
        if len(angles) != len(self.joint_s) or len(torques) != len(self.joint_s):
            raise ValueError(f"expected {len(self.joint_s)} joint angles and torques")
        setpoints = self._cpg_step(angles, torques, t, dt) if self.is_cpg else self._shape_step(torques, t, dt)
        return setpoints

    def _shape_step(self, torques: np.ndarray, t: float, dt: float) -> np.ndarray:
        if self.state is None:
            self.state = initial_shape_state(self._shape, self.joint_s, t)
        setpoints = np.array(joint_setpoints(self.state, self._shape, self._joint_s_list, t))
        self._track_shape(self.state)
        if self.record:
            self._record(t, setpoints)
        self.state = head_step(self.state, self._shape, self.joint_s, torques, t + dt, dt)
        return setpoints

    def _cpg_step(self, angles: np.ndarray, torques: np.ndarray, t: float, dt: float) -> np.ndarray:
        if self.oscillators is None:
            self.oscillators = initial_oscillators(self._cpg, self.joint_s, t - dt)
            self.messages = [NeighborPhase(o.phase, 0.0, o.offset) for o in self.oscillators]
        oscillators = self.oscillators
        n = len(self.joint_s)
        previous_messages = list(self.messages)  # Jacobi: everyone reads last tick's messages
        setpoints = np.empty(n)
        for i in range(n):
            oscillators[i], setpoints[i], self.messages[i] = cpg_joint_update(
                oscillators[i], self._cpg, self.eps0, self.central, float(torques[i]), float(angles[i]),
                previous_messages[i - 1] if i > 0 else None,
                previous_messages[i + 1] if i + 1 < n else None, dt)
        self._track_cpg(t)
        if self.record:
            self._record(t, setpoints)
        # the head: this tick's feedback -> the global offset the modules use next tick
        self.central = central_feedback_step(self.central, self._cpg, self.eps0, torques, angles, dt)
        return setpoints

    def _record(self, t: float, setpoints: np.ndarray) -> None:
        tr = self._trace
        tr["t"].append(float(t))
        tr["theta_d"].append([float(v) for v in setpoints])
        if self.is_cpg:
            tr["phase"].append(self._cpg_temporal_phase())
            tr["n_windows"].append(len(self.joint_s))
            tr["windows"].append([])
            return
        st = self.state
        assert st is not None  # recorded after the shape step has made it
        tr["phase"].append(float(st.temporal_phase))
        tr["n_windows"].append(windows_on_body(st.edges))
        tr["windows"].append([
            {"start": float(st.edges[j]), "end": float(st.edges[j + 1]),
             "omega_s": float(st.omega_s[j]), "amplitude": float(st.amplitude[j])}
            for j in range(st.n_windows) if st.edges[j + 1] > 0.0 and st.edges[j] < 1.0
        ])

    def _track_shape(self, st: ShapeState) -> None:
        """Fold the commanded state into the excursions: windows overlapping 0 < s < 1 only."""
        ex, compliant = self._excursions, self._shape.compliant
        if "amplitude" in compliant or "omega_s" in compliant:
            plain = memoized_plain(st)  # the windows as plain floats
            edges = plain.edges  # window j spans edges[j]..edges[j+1]; sorted, so the body's are a slice
            if any(map(math.isnan, edges)):  # np.searchsorted orders NaN last, bisect does not
                lo = max(int(np.searchsorted(st.edges, 0.0, side="right")) - 1, 0)
                hi = min(int(np.searchsorted(st.edges, 1.0, side="left")), st.n_windows)
            else:
                lo, hi = max(bisect.bisect_right(edges, 0.0) - 1, 0), min(bisect.bisect_left(edges, 1.0), st.n_windows)
            if lo < hi:
                if "amplitude" in compliant:
                    ex[0], ex[1] = _fold_extremes(ex[0], ex[1], plain.amplitude[lo:hi])
                if "omega_s" in compliant:
                    ex[2], ex[3] = _fold_extremes(ex[2], ex[3], plain.omega_s[lo:hi])
        if "phase" in compliant:
            ex[4] = max(ex[4], abs(float(st.phase_deviation)))

    def _cpg_temporal_phase(self) -> float:
        """Ωt of the CPG: the mean oscillator phase, shifted so the nominal wave gives ωT t + initial phase."""
        oscillators = self.oscillators or []  # set by the first step
        return math.fsum(o.phase for o in oscillators) / len(oscillators) + self._mean_phase_to_omega_t

    def _track_cpg(self, t: float) -> None:
        """Fold the oscillators (at time t) into the excursions."""
        ex, oscillators = self._excursions, self.oscillators or []
        for o in oscillators:
            if o.amplitude < ex[0]:
                ex[0] = o.amplitude
            elif o.amplitude > ex[1]:
                ex[1] = o.amplitude
        lags: Sequence[float]
        if self._cpg.feedback == "central":
            lags = (self.central.offset,)
        elif self._cpg.feedback == "decentral":
            lags = [o.offset for o in oscillators[:-1]]  # the last joint has no next one
        else:
            lags = ()
        for eps in lags:
            ex[2], ex[3] = min(ex[2], eps / self.spacing), max(ex[3], eps / self.spacing)
        nominal = self.params.initial_phase + self.params.wave.omega_t * t
        ex[4] = max(ex[4], abs(self._cpg_temporal_phase() - nominal))

    def excursions(self) -> dict[str, float]:
        """How far the shape has been pushed off nominal so far (the compliance evidence).

        amplitude_min/max (rad) and omega_s_min/max (rad per body length) over the
        commanded shape: for shape-based controllers the windows overlapping the body
        (0 < s < 1), for CPGs the A_i and the equivalent spatial frequency ε_i / δs of
        the lags in use. phase_deviation_max (rad) is the largest |Ωt - ωT t - initial
        phase|; a CPG's Ωt is its mean oscillator phase, which the antisymmetric
        coupling keeps on ωT t (so it stays 0 up to rounding unless the oscillators are
        reset). Parameters that are not compliant report their nominal values and 0.
        """
        keys = ("amplitude_min", "amplitude_max", "omega_s_min", "omega_s_max", "phase_deviation_max")
        return dict(zip(keys, map(float, self._excursions)))

    def trace(self) -> dict[str, list]:
        """Per-step internals (recorded when record=True): t, theta_d, phase, n_windows, windows."""
        return self._trace


def make_controller(name: str, joint_s: np.ndarray, initial_phase: float = 0.0,
                    overrides: dict | None = None, record: bool = False) -> InProcessController:
    """A named controller for joints at arc lengths joint_s (head first)."""
    return InProcessController(name, controller_params(name, overrides, initial_phase), joint_s, record)
