"""A trial that leaves physics is stopped, flagged unstable, and scored as stuck; no controller shakes the body."""
import numpy as np
import pytest

from head_planner.controller import CONTROLLER_NAMES

from sim_world.pegs import PegParams
from sim_world.trial import TrialConfig, in_process_source, initial_conditions, make_named_controller, run_loop


def run(kick_newtons: float):
    config = TrialConfig(controller="serpenoid", seed=4, duration=3.0, pegs=PegParams(kind="none"))
    init = initial_conditions(config)
    ctrl = make_named_controller(config, init)

    def kick(world, tick, markers):
        if tick == 100:  # a hammer blow on every piece, as a blow-up would hit them
            for link in range(-1, config.robot.n_modules):
                world.set_disturbance(link, (kick_newtons, 0.0, 0.0))

    source = in_process_source(ctrl.step, config.robot, config.control_dt)
    return run_loop(config, init, source, ctrl.omega_t, on_tick=kick)


def test_a_body_thrown_across_the_board_is_unstable():
    result = run(200.0)
    assert result.unstable and not result.escaped
    assert result.sim_time_s < 1.0  # stopped at once
    assert abs(result.cycles - 0.4 * 3.0) < 1e-9  # cycles counted to the time limit
    assert result.to_json()["unstable"] is True


def test_a_gentle_push_is_not():
    result = run(0.05)
    assert not result.unstable and result.sim_time_s == 3.0


def free_motion(controller: str, seconds: float = 3.0) -> tuple[float, float]:
    """(max piece speed m/s, max |spring torque| N*m) after the first 0.5 s, no pegs."""
    config = TrialConfig(controller=controller, seed=9, duration=seconds, pegs=PegParams(kind="none"))
    init = initial_conditions(config)
    ctrl = make_named_controller(config, init)
    seen = {"speed": 0.0, "torque": 0.0}

    def watch(world, tick, markers):
        if world.t >= 0.5:
            v = world.piece_velocities()[:, :2]
            seen["speed"] = max(seen["speed"], float(np.hypot(v[:, 0], v[:, 1]).max()))
            seen["torque"] = max(seen["torque"], max(abs(t) for t in world.last_applied_torque))

    run_loop(config, init, in_process_source(ctrl.step, config.robot, config.control_dt), ctrl.omega_t,
             on_tick=watch)
    return seen["speed"], seen["torque"]


@pytest.mark.parametrize("controller", CONTROLLER_NAMES)
def test_every_controller_is_calm_in_free_space(controller):
    # The admittance loop closes through the SEA spring: gains too light for it make the body
    # flail at 3-4 m/s with the motors at their 7 N*m limit before any peg is touched.
    # The open-loop serpenoid peaks at 0.3 m/s and 0.5 N*m here.
    speed, torque = free_motion(controller)
    assert speed < 1.0 and torque < 2.0, (controller, speed, torque)
