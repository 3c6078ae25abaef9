"""Between the controller core's states and the transport's ShapeState message.

A shape-based head broadcasts ShapeState, a centralized CPG head CpgFeedback;
floats go as float64, so a state survives the wire bit for bit.
"""
from __future__ import annotations

from head_planner.core.cpg import CentralFeedback
from head_planner.core.module_side import central_feedback, plain_state  # noqa: F401 (central_feedback re-exported)
from head_planner.shape_state import ShapeState, from_plain
from transport import messages


def shape_message(state: ShapeState, robot: str, sender: str, epoch: int, seq: int, stamp: float,
                  tick: int = 0, inc: int = messages.INCARNATION) -> messages.ShapeState:
    """The wire form of a shape-based state."""
    return messages.ShapeState(
        robot=robot, sender=sender, inc=inc, epoch=epoch, stamp=stamp, seq=seq, tick=tick, t=state.t,
        basis=state.basis, steepness=state.steepness, gaussian_width=state.gaussian_width,
        temporal_phase=state.temporal_phase, phase_rate=state.phase_rate,
        phase_deviation=state.phase_deviation, phase_deviation_rate=state.phase_deviation_rate,
        offset=state.offset, offset_rate=state.offset_rate, first_index=state.first_index,
        edges=tuple(state.edges.tolist()), omega_s=tuple(state.omega_s.tolist()),
        amplitude=tuple(state.amplitude.tolist()), omega_s_rate=tuple(state.omega_s_rate.tolist()),
        amplitude_rate=tuple(state.amplitude_rate.tolist()),
    )


def cpg_message(central: CentralFeedback, t: float, robot: str, sender: str, epoch: int, seq: int,
                stamp: float, tick: int = 0, inc: int = messages.INCARNATION) -> messages.CpgFeedback:
    """The wire form of the centralized CPG's feedback (eq. 13)."""
    return messages.CpgFeedback(
        robot=robot, sender=sender, inc=inc, epoch=epoch, stamp=stamp, seq=seq, tick=tick, t=t,
        cpg_offset=central.offset, cpg_offset_rate=central.offset_rate,
        mean_signed_torque=central.mean_signed_torque,
    )


def shape_state(msg: messages.ShapeState) -> ShapeState:
    """The controller-core state of a (validated) shape-based message; a module uses plain_state."""
    return from_plain(plain_state(msg))
