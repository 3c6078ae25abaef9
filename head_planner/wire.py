"""Between the controller core's states and the transport's ShapeState message.

One message carries either a shape-based state or the centralized CPG's feedback
(basis "cpg"); floats go as float64, so a state survives the wire bit for bit.
"""
from __future__ import annotations

from head_planner.core.cpg import CentralFeedback
from head_planner.core.module_side import central_feedback, plain_state  # noqa: F401 (central_feedback re-exported)
from head_planner.shape_state import ShapeState, from_plain
from transport import messages


def shape_message(state: ShapeState, robot: str, sender: str, epoch: int, seq: int, stamp: float,
                  tick: int = 0) -> messages.ShapeState:
    """The wire form of a shape-based state."""
    return messages.ShapeState(
        robot=robot, sender=sender, epoch=epoch, stamp=stamp, seq=seq, tick=tick, t=state.t,
        basis=state.basis, steepness=state.steepness, gaussian_width=state.gaussian_width,
        temporal_phase=state.temporal_phase, phase_rate=state.phase_rate,
        phase_deviation=state.phase_deviation, phase_deviation_rate=state.phase_deviation_rate,
        offset=state.offset, offset_rate=state.offset_rate, first_index=state.first_index,
        edges=tuple(state.edges.tolist()), omega_s=tuple(state.omega_s.tolist()),
        amplitude=tuple(state.amplitude.tolist()), omega_s_rate=tuple(state.omega_s_rate.tolist()),
        amplitude_rate=tuple(state.amplitude_rate.tolist()),
        cpg_offset=0.0, cpg_offset_rate=0.0, mean_signed_torque=0.0,
    )


def cpg_message(central: CentralFeedback, t: float, robot: str, sender: str, epoch: int, seq: int,
                stamp: float, tick: int = 0) -> messages.ShapeState:
    """The wire form of the centralized CPG's feedback (eq. 13); shape fields neutral."""
    return messages.ShapeState(
        robot=robot, sender=sender, epoch=epoch, stamp=stamp, seq=seq, tick=tick, t=t, basis="cpg",
        steepness=1.0, gaussian_width=1.0, temporal_phase=0.0, phase_rate=0.0, phase_deviation=0.0,
        phase_deviation_rate=0.0, offset=0.0, offset_rate=0.0, first_index=0, edges=(0.0, 1.0),
        omega_s=(1.0,), amplitude=(0.0,), omega_s_rate=(0.0,), amplitude_rate=(0.0,),
        cpg_offset=central.offset, cpg_offset_rate=central.offset_rate,
        mean_signed_torque=central.mean_signed_torque,
    )


def shape_state(msg: messages.ShapeState) -> ShapeState:
    """The controller-core state of a (validated) shape-based message; a module uses plain_state."""
    if msg.basis == "cpg":
        raise ValueError("a CPG message carries no shape state")
    return from_plain(plain_state(msg))
