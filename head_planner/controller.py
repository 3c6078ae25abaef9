"""The named controllers of the paper's comparison, and their in-process composition.

`InProcessController.step` is exactly the head step followed by each module's
own update, the split the distributed system runs across processes. The catalogue
of names and parameters is head_planner.presets.
"""
from __future__ import annotations

import math

import numpy as np

from head_planner.cpg import (
    CentralFeedback, NeighborPhase, initial_oscillators, nominal_offset, uniform_spacing,
)
from head_planner.cpg_central import central_feedback_step
from head_planner.head import head_step
from head_planner.module_side import cpg_joint_update, joint_setpoint
from head_planner.params import CPGParams, ShapeParams
from head_planner.presets import CONTROLLER_NAMES, controller_params  # noqa: F401 (re-exported)
from head_planner.shape_state import ShapeState, initial_shape_state
from head_planner.windows import windows_on_body


class InProcessController:
    """One controller for one robot, head and modules in this process."""

    def __init__(self, name: str, params: ShapeParams | CPGParams, joint_s: np.ndarray, record: bool = False):
        self.name, self.params = name, params
        self.joint_s = np.asarray(joint_s, dtype=float)
        self.is_cpg = isinstance(params, CPGParams)
        self.state: ShapeState | None = None
        self.record = record
        self._trace: dict[str, list] = {"t": [], "theta_d": [], "phase": [], "n_windows": [], "windows": []}
        if self.is_cpg:
            self.eps0 = nominal_offset(params, uniform_spacing(self.joint_s))
            self.central = CentralFeedback(self.eps0, 0.0, 0.0)
            self.oscillators = None
            self.messages: list[NeighborPhase] = []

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
            self.state = initial_shape_state(self.params, self.joint_s, t)
        setpoints = np.array([joint_setpoint(self.state, self.params, s, t) for s in self.joint_s])
        if self.record:
            self._record(t, setpoints)
        self.state = head_step(self.state, self.params, self.joint_s, torques, t + dt, dt)
        return setpoints

    def _cpg_step(self, angles: np.ndarray, torques: np.ndarray, t: float, dt: float) -> np.ndarray:
        if self.oscillators is None:
            self.oscillators = initial_oscillators(self.params, self.joint_s, t - dt)
            self.messages = [NeighborPhase(o.phase, 0.0, o.offset) for o in self.oscillators]
        n = len(self.joint_s)
        previous_messages = list(self.messages)  # Jacobi: everyone reads last tick's messages
        setpoints = np.empty(n)
        for i in range(n):
            self.oscillators[i], setpoints[i], self.messages[i] = cpg_joint_update(
                self.oscillators[i], self.params, self.eps0, self.central, float(torques[i]), float(angles[i]),
                previous_messages[i - 1] if i > 0 else None,
                previous_messages[i + 1] if i + 1 < n else None, dt)
        if self.record:
            self._record(t, setpoints)
        # the head: this tick's feedback -> the global offset the modules use next tick
        self.central = central_feedback_step(self.central, self.params, self.eps0, torques, angles, dt)
        return setpoints

    def _record(self, t: float, setpoints: np.ndarray) -> None:
        tr = self._trace
        tr["t"].append(float(t))
        tr["theta_d"].append([float(v) for v in setpoints])
        if self.is_cpg:
            tr["phase"].append(float(self.oscillators[0].phase - math.pi / 2))
            tr["n_windows"].append(len(self.joint_s))
            tr["windows"].append([])
            return
        st = self.state
        tr["phase"].append(float(st.temporal_phase))
        tr["n_windows"].append(windows_on_body(st.edges))
        tr["windows"].append([
            {"start": float(st.edges[j]), "end": float(st.edges[j + 1]),
             "omega_s": float(st.omega_s[j]), "amplitude": float(st.amplitude[j])}
            for j in range(st.n_windows) if st.edges[j + 1] > 0.0 and st.edges[j] < 1.0
        ])

    def trace(self) -> dict[str, list]:
        """Per-step internals (recorded when record=True): t, theta_d, phase, n_windows, windows."""
        return self._trace


def make_controller(name: str, joint_s: np.ndarray, initial_phase: float = 0.0,
                    overrides: dict | None = None, record: bool = False) -> InProcessController:
    """A named controller for joints at arc lengths joint_s (head first)."""
    return InProcessController(name, controller_params(name, overrides, initial_phase), joint_s, record)
