"""The head/module split: module-side setpoints, dead reckoning, and `snake shape`."""
import json
import math
import subprocess
import sys

import numpy as np
import pytest

from head_planner.controller import controller_params, make_controller
from head_planner.head import head_step
from head_planner.core.module_side import joint_setpoint
from head_planner.shape import shape_function
from head_planner.shape_state import initial_shape_state

CONTROLLERS = ["amp", "amp-wave-phase", "central", "decentral", "gaussian-amp"]


def forced_state(name, joint_s, seed, steps=300):
    params = controller_params(name, initial_phase=0.5)
    state = initial_shape_state(params, joint_s, 0.0)
    rng = np.random.default_rng(seed)
    for k in range(1, steps + 1):
        state = head_step(state, params, joint_s, rng.normal(0, 2.0, len(joint_s)), k * 0.005, 0.005)
    return params, state


@pytest.mark.parametrize("name", CONTROLLERS)
def test_module_setpoints_equal_the_head_shape(name, joint_s):
    for seed in range(5):
        params, state = forced_state(name, joint_s, seed)
        module = np.array([joint_setpoint(state, params, s, state.t) for s in joint_s])
        np.testing.assert_allclose(module, shape_function(state, joint_s), atol=1e-12, rtol=0)
        # anywhere along the body, not only at joints
        s_any = np.linspace(0, 1, 23)
        np.testing.assert_allclose([joint_setpoint(state, params, s, state.t) for s in s_any],
                                   shape_function(state, s_any), atol=1e-12, rtol=0)


@pytest.mark.parametrize("name", ["amp-wave-phase", "gaussian-amp", "decentral", "central"])
def test_dead_reckoning_equals_unforced_broadcasts(name, joint_s):
    """A module that hears nothing for 0.6 s computes what the unforced head would have sent."""
    params = controller_params(name, initial_phase=0.5)
    last = initial_shape_state(params, joint_s, 1.0)
    head = last
    # used once on time first, as a module does: nothing it caches may leak into the reckoned states
    np.testing.assert_allclose([joint_setpoint(last, params, s, last.t) for s in joint_s],
                               shape_function(last, joint_s), atol=1e-12, rtol=0)
    for k in range(1, 121):
        t = 1.0 + k * 0.005
        head = head_step(head, params, joint_s, np.zeros(len(joint_s)), t, 0.005)
        reckoned = [joint_setpoint(last, params, s, t) for s in joint_s]
        np.testing.assert_allclose(reckoned, shape_function(head, joint_s), atol=1e-12, rtol=0)


def test_dead_reckoning_keeps_the_phase_rate(joint_s):
    params, state = forced_state("amp-wave-phase", joint_s, 3)
    later = state.t + 8.0
    from head_planner.shape_state import advance_state
    moved = advance_state(state, params, later)
    assert moved.temporal_phase == pytest.approx(state.temporal_phase + 8.0 * state.phase_rate, abs=1e-12)
    # every window keeps its own parameters, matched by its phase index
    before = dict(zip(range(state.first_index, state.first_index + state.n_windows), state.omega_s))
    after = dict(zip(range(moved.first_index, moved.first_index + moved.n_windows), moved.omega_s))
    common = set(before) & set(after)
    assert common and all(before[k] == after[k] for k in common)
    assert abs(state.phase_rate) * 8.0 > 2 * math.pi and set(after) != set(before)  # windows born and retired


@pytest.mark.parametrize("name", CONTROLLERS)
def test_in_process_controller_is_the_composition(name, joint_s):
    ctrl = make_controller(name, joint_s, initial_phase=0.5)
    params = controller_params(name, initial_phase=0.5)
    rng = np.random.default_rng(1)
    dt = 0.005
    state = initial_shape_state(params, joint_s, 0.0)
    for k in range(200):
        t = k * dt
        tau = rng.normal(0, 1.5, len(joint_s))
        out = ctrl.step(np.zeros(len(joint_s)), tau, t, dt)
        expected = [joint_setpoint(state, params, s, t) for s in joint_s]  # last broadcast
        state = head_step(state, params, joint_s, tau, t + dt, dt)  # next broadcast
        assert out.tolist() == expected  # bit for bit


def run_snake(*args):
    return subprocess.run([sys.executable, "-m", "snake_cli", *args], capture_output=True, text=True, timeout=120)


def test_shape_bench_writes_the_record(tmp_path):
    out = tmp_path / "shape.json"
    plot = tmp_path / "shape.png"
    result = run_snake("shape", "--controller", "amp-wave-phase", "--duration", "3", "--rate", "100",
                       "--push", "4:3:1:2", "--json", str(out), "--plot", str(plot))
    assert result.returncode == 0, result.stderr
    record = json.loads(out.read_text())
    assert len(record["t"]) == 301 and len(record["theta_d"][0]) == 9
    assert {"start", "end", "omega_s", "amplitude"} <= set(record["windows"][0][0])
    assert min(record["n_windows"]) >= 3
    deviation = np.array(record["phase"]) - (record["initial_phase"] + record["omega_t"] * np.array(record["t"]))
    assert deviation.min() < -0.01  # the push held the wave back
    assert plot.stat().st_size > 10_000


@pytest.mark.parametrize("args, message", [
    (["--controller", "snail"], "invalid choice"),
    (["--push", "4:3:2"], "JOINT:TORQUE:T0:T1"),
    (["--push", "12:3:1:2"], "out of range"),
    (["--rate", "0"], "--rate"),
])
def test_shape_bench_rejects_bad_arguments(args, message):
    result = run_snake("shape", "--duration", "0.1", *args)
    assert result.returncode == 2
    assert message in result.stderr


def test_shape_bench_without_push_is_a_free_run(tmp_path):
    from head_planner.shape_bench import DEMO_PUSH, main
    out = tmp_path / "free.json"
    assert main(["--duration", "1", "--rate", "100", "--json", str(out)]) == 0
    record = json.loads(out.read_text())
    assert record["pushes"] == []
    assert record["excursions"]["phase_deviation_max"] == 0.0
    demo = tmp_path / "demo.json"
    assert main(["--duration", "1", "--rate", "100", "--demo-push", "--json", str(demo)]) == 0
    assert json.loads(demo.read_text())["pushes"] == [vars(DEMO_PUSH)]
