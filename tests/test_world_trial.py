"""Trials: sleeve premise, progress among pegs, the start, determinism, the controller API, loads, metrics."""
import dataclasses

import numpy as np
import pytest

from head_planner.controller import make_controller
from sim_world.metrics import MetricParams, arc_length, jam_runs, smooth_path
from sim_world.params import RobotParams, WorldParams, body_length
from sim_world.pegs import PegParams
from sim_world.trial import TrialConfig, initial_conditions, make_named_controller, run_trial, start_phase, \
    trial_config

BODY = body_length(RobotParams())


def test_without_pegs_the_serpenoid_makes_almost_no_progress():
    config = TrialConfig(controller="serpenoid", seed=3, pegs=PegParams(kind="none"), duration=25.0)
    result = run_trial(config)
    assert result.cycles == pytest.approx(10.0)
    net = np.linalg.norm(result.trajectory_xy[-1] - result.trajectory_xy[0])
    assert result.distance_m / BODY / result.cycles < 0.05
    assert net / BODY / result.cycles < 0.05


def test_on_the_slick_board_the_serpenoid_glides():
    results = [run_trial(trial_config(s, board="slick", controller="serpenoid", duration=20.0)) for s in range(6)]
    progressed = [r.seed for r in results if r.escaped or r.cycles_per_meter < 5.0]
    assert len(progressed) >= 4, [(r.seed, round(r.cycles_per_meter, 2)) for r in results]
    gliders = [r for r in results if r.escaped]
    assert all(r.distance_m > 1.0 and r.cycles_per_meter < 3.0 for r in gliders) and gliders


def test_same_seed_same_trial_to_the_last_digit():
    config = TrialConfig(controller="amp-wave-phase", seed=5, duration=4.0)

    def numbers(result):
        out = result.to_json()
        out.pop("wall_time_s")
        return out

    assert numbers(run_trial(config)) == numbers(run_trial(config))
    other = numbers(run_trial(dataclasses.replace(config, seed=6)))
    assert other["trajectory"] != numbers(run_trial(config))["trajectory"]


def test_the_start_is_randomized_in_pose_phase_and_shape_and_not_fitted_to_the_pegs():
    inits = [initial_conditions(TrialConfig(seed=s)) for s in range(40)]
    a0, w0 = np.pi / 4, 3 * np.pi
    assert all(np.hypot(*i.center) <= 0.05 for i in inits)
    for values, nominal in (([i.amplitude for i in inits], a0), ([i.omega_s for i in inits], w0)):
        assert min(values) >= 0.75 * nominal and max(values) <= 1.25 * nominal
        assert min(values) < 0.85 * nominal and max(values) > 1.15 * nominal  # off-nominal starts
    assert np.ptp([i.phase for i in inits]) > 5.0 and np.ptp([i.heading for i in inits]) > 5.0
    # the seed alone draws the start: every board gets the same one, the launcher the same phase
    for name in ("slick", "regular"):
        assert initial_conditions(trial_config(7, board=name)) == initial_conditions(TrialConfig(seed=7))
        assert start_phase(7, board=name) == inits[7].phase


def test_the_settled_pegs_touch_but_never_penetrate_the_body_in_the_physics():
    from sim_world.trial import build_world

    touching = 0
    for seed in range(3):
        config = TrialConfig(seed=seed)
        with build_world(config, initial_conditions(config)) as world:
            client = world._client
            gaps = [p[8] for peg in world.active_pegs.values() for p in client.getClosestPoints(world.body, peg, 0.01)]
        assert min(gaps) >= 0.0
        touching += sum(g < 1e-4 for g in gaps)
    assert touching >= 2


def test_a_trial_ends_when_the_front_half_leaves_the_outermost_peg():
    result = run_trial(trial_config(4, board="slick", controller="serpenoid", duration=20.0))
    assert result.escaped and result.sim_time_s < 20.0
    assert result.outer_radius == pytest.approx(np.hypot(*result.pegs_xy.T).max())
    front = result.snapshots[-1][1][: RobotParams().n_modules // 2]
    assert np.all(np.hypot(*front.T) > result.outer_radius)
    assert TrialConfig().duration == 120.0  # or at 2 minutes


def test_trial_config_builds_named_boards_with_overrides():
    assert trial_config(1).pegs == PegParams() and trial_config(1, board="slick").world.mu_peg == 0.02
    hex_slick = trial_config(1, "hex", 0.3, board="slick")
    assert (hex_slick.pegs.kind, hex_slick.pegs.spacing, hex_slick.world.mu_peg) == ("hex", 0.3, 0.02)
    with pytest.raises(ValueError, match="unknown board"):
        trial_config(1, board="cork")


class Excursive:
    """A real controller with an excursions() report."""

    def __init__(self, inner):
        self._inner, self.omega_t, self.step = inner, inner.omega_t, inner.step

    def excursions(self):
        return {"amplitude_min": 0.5, "amplitude_max": 1.0, "omega_s_min": 8.0, "omega_s_max": 10.0,
                "phase_deviation_max": 0.1}


def test_the_result_reports_the_loads_on_the_joints_and_the_controllers_excursions():
    config = TrialConfig(controller="serpenoid", seed=1, duration=3.0)
    plain = run_trial(config)
    loads = plain.to_json()["loads"]
    assert set(loads) == {"mean_abs_torque", "p95_abs_torque", "max_abs_torque"}
    assert 0.0 < loads["mean_abs_torque"] <= loads["p95_abs_torque"] <= loads["max_abs_torque"]
    assert loads["max_abs_torque"] <= RobotParams().peak_torque + 0.01
    expected = getattr(make_named_controller(config, initial_conditions(config)), "excursions", None)
    assert (plain.to_json()["excursions"] is None) == (expected is None)
    init = initial_conditions(config)
    ctrl = Excursive(make_named_controller(config, init))
    out = run_trial(config, controller=ctrl).to_json()
    assert out["excursions"] == ctrl.excursions() and out["loads"] == loads
    assert out["pegs"]["board"] == "paper" and out["pegs"]["mu_peg"] == WorldParams().mu_peg
    assert out["initial"]["amplitude"] == init.amplitude


class StepOnly:
    """A real controller seen only through omega_t and step, recording each call."""

    def __init__(self, inner):
        self._inner, self.calls = inner, []
        self.omega_t = inner.omega_t

    def step(self, joint_angles, joint_torques, t, dt):
        self.calls.append((np.array(joint_angles), np.array(joint_torques), t, dt))
        return self._inner.step(joint_angles, joint_torques, t, dt)


def test_the_runner_drives_the_controller_only_through_step_once_per_tick():
    config = TrialConfig(controller="amp-wave-phase", seed=2, duration=1.0)
    init = initial_conditions(config)
    joint_s = (np.arange(0, 18, 2) + 0.5) / 18
    spy = StepOnly(make_controller("amp-wave-phase", joint_s=joint_s, initial_phase=init.phase))
    wrapped = run_trial(config, controller=spy)
    assert len(spy.calls) == 200
    for tick, (angles, torques, t, dt) in enumerate(spy.calls):
        assert angles.shape == (9,) and torques.shape == (9,)
        assert dt == config.control_dt and t == pytest.approx(tick * config.control_dt, abs=1e-12)
    assert np.any(np.abs(np.array([c[1] for c in spy.calls])) > 0.05)  # real torques reach it
    # and the named controller built by the runner gives the very same trial
    direct = run_trial(config)
    np.testing.assert_array_equal(direct.trajectory_xy, wrapped.trajectory_xy)


def test_smoothing_removes_the_sway_and_jams_are_counted():
    n, per_cycle = 2000, 200
    t = np.arange(n)
    straight = np.column_stack([t * 0.3 / per_cycle, np.zeros(n)])  # 0.3 m per cycle
    sway = np.column_stack([np.zeros(n), 0.05 * np.sin(2 * np.pi * t / per_cycle)])
    smooth = smooth_path(straight + sway, per_cycle)
    assert arc_length(straight + sway) > 1.2 * arc_length(straight)
    assert arc_length(smooth) == pytest.approx(arc_length(straight), rel=0.06)
    assert jam_runs(smooth, per_cycle, MetricParams()) == (0, 0)
    stall = straight.copy()
    stall[600:1200] = stall[600]  # 3 cycles without progress
    stall[1200:] -= stall[1200] - stall[600]
    jams, cycles = jam_runs(smooth_path(stall + sway, per_cycle), per_cycle, MetricParams())
    assert jams == 1 and cycles >= 2
