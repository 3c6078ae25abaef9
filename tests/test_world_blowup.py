"""A trial that leaves physics is stopped, flagged unstable, and scored as stuck."""

from sim_world.loop import in_process_source, run_loop
from sim_world.pegs import PegParams
from sim_world.trial import TrialConfig, initial_conditions, make_named_controller


def run(kick_newtons: float):
    config = TrialConfig(controller="serpenoid", seed=4, duration=3.0, pegs=PegParams(kind="none"))
    init = initial_conditions(config.seed, config.position_jitter)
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
