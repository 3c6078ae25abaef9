"""Controller states survive the wire bit for bit."""
import numpy as np
import pytest

from head_planner.controller import controller_params
from head_planner.core.cpg import CentralFeedback
from head_planner.head import head_step
from head_planner.core.module_side import joint_setpoint
from head_planner.shape_state import initial_shape_state
from head_planner.wire import central_feedback, cpg_message, shape_message, shape_state
from transport.messages import decode, encode
from transport import messages


@pytest.mark.parametrize("name", ["amp-wave-phase", "central", "decentral", "gaussian-amp", "serpenoid"])
def test_shape_state_round_trip_is_exact(name, joint_s):
    params = controller_params(name, initial_phase=2.0)
    state = initial_shape_state(params, joint_s, 0.0)
    rng = np.random.default_rng(2)
    for k in range(1, 200):
        state = head_step(state, params, joint_s, rng.normal(0, 2, len(joint_s)), k * 0.005, 0.005)
    msg = decode(encode(shape_message(state, "sea", "head-a", 3, 17, 12.5, tick=199)), messages.ShapeState)
    back = shape_state(msg)
    assert msg.epoch == 3 and msg.seq == 17 and msg.tick == 199
    for field in ("t", "temporal_phase", "phase_rate", "phase_deviation", "offset", "first_index"):
        assert getattr(back, field) == getattr(state, field)
    for field in ("edges", "omega_s", "amplitude", "omega_s_rate", "amplitude_rate"):
        assert getattr(back, field).tolist() == getattr(state, field).tolist()
    t = state.t + 0.002
    assert [joint_setpoint(back, params, s, t) for s in joint_s] == [joint_setpoint(state, params, s, t) for s in joint_s]


def test_cpg_feedback_round_trip():
    central = CentralFeedback(1.0471975511965979, -0.125, 0.3)
    msg = decode(encode(cpg_message(central, 3.25, "sea", "head-a", 0, 1, 3.0)), messages.CpgFeedback)
    assert central_feedback(msg) == central and msg.inc == messages.INCARNATION
    with pytest.raises(ValueError):
        central_feedback(decode(encode(shape_message(initial_shape_state(controller_params("central", initial_phase=2.0),
                                                                         [0.1, 0.2], 0.0), "sea", "h", 1, 1, 0.0)),
                                messages.ShapeState))
