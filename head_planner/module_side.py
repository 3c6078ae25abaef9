"""What a module computes from the head's broadcast: its own joint's setpoint.

The same functions run inside a module process and inside the in-process
controller, so both give the same numbers.
"""
from __future__ import annotations

import numpy as np

from head_planner.cpg import CentralFeedback, NeighborPhase, Oscillator, oscillator_step
from head_planner.params import CPGParams, ShapeParams
from head_planner.shape import shape_function
from head_planner.shape_state import ShapeState, advance_state


def joint_setpoint(state: ShapeState, params: ShapeParams, s: float, t: float) -> float:
    """θd at arc length s and time t, dead-reckoning the wave if the state is older than t."""
    current = advance_state(state, params, t)
    return float(shape_function(current, np.array([s], dtype=float))[0])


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
