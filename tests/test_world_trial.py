"""Trials: sleeve premise, progress among pegs, determinism, the controller API, metrics."""
import dataclasses

import numpy as np
import pytest

from head_planner.controller import make_controller
from sim_world.metrics import MetricParams, arc_length, jam_runs, smooth_path
from sim_world.params import RobotParams, body_length
from sim_world.pegs import PegParams
from sim_world.trial import TrialConfig, initial_conditions, run_trial

BODY = body_length(RobotParams())


def test_without_pegs_the_serpenoid_makes_almost_no_progress():
    config = TrialConfig(controller="serpenoid", seed=3, pegs=PegParams(kind="none"), duration=25.0)
    result = run_trial(config)
    assert result.cycles == pytest.approx(10.0)
    net = np.linalg.norm(result.trajectory_xy[-1] - result.trajectory_xy[0])
    assert result.distance_m / BODY / result.cycles < 0.05
    assert net / BODY / result.cycles < 0.05


def test_among_irregular_pegs_the_serpenoid_progresses_on_most_seeds():
    results = [run_trial(TrialConfig(controller="serpenoid", seed=s, duration=20.0)) for s in range(6)]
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
