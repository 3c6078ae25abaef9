"""Bad input is refused before anything runs, in one line.

- ``controller_params``: an override of the wrong type (a string, null, a bool, a list
  where a number goes) or out of range (NaN, or past the ShapeState schema's range, which
  it reads from transport/messages.py) is a ValueError with a one-line reason;
- every process's CLI (`snake module|head|world|trial|launch`) reports it in one line on
  stderr, exit status 2, no traceback; `snake launch` refuses before it starts a process;
- the module clamps its motor commands to the joint limit, ±1.57 rad (NaN: the last one).
"""
from __future__ import annotations

import math
import subprocess

import pytest

from head_planner.core.presets import controller_params
from head_planner.process import broadcast_ranges, make_head_spec
from modules import core
from systemrun import ROOT, snake
from transport import messages


@pytest.mark.parametrize("overrides, says", [
    ({"steepness": "abc"}, "steepness must be a number"),
    ({"steepness": None}, "steepness must be a number"),
    ({"steepness": True}, "steepness must be a number"),
    ({"steepness": [1]}, "steepness must be a number"),
    ({"steepness": float("nan")}, "must be finite"),
    ({"wave": None}, "wave must be an object"),
    ({"wave": {"amplitude": "x"}}, "wave.amplitude must be a number"),
    ({"wave": {"nope": 1}}, "wave has no field 'nope'"),
    ({"compliant": "amplitude"}, "compliant must be a list"),
    ({"amplitude_bounds": [0, "1"]}, "amplitude_bounds must be a number"),
    ({"amplitude_bounds": [0]}, "amplitude_bounds must be a pair"),
    ({"amplitude_gains": {"mass": -1, "damping": 1, "stiffness": 1}}, "amplitude_gains: admittance needs"),
    ({"basis": 3}, "basis must be a string"),
    ({"nope": 1}, "has no parameter 'nope'"),
])
def test_a_bad_override_is_a_one_line_value_error(overrides, says):
    with pytest.raises(ValueError) as err:
        controller_params("amp-wave-phase", overrides)
    assert says in str(err.value) and "\n" not in str(err.value)


def test_overrides_must_be_an_object_and_the_controller_a_name():
    for bad in ("abc", [1], 3):
        with pytest.raises(ValueError, match="overrides must be a JSON object"):
            controller_params("amp", bad)
    with pytest.raises(ValueError, match="unknown controller"):
        controller_params(None)


def test_broadcast_ranges_are_the_schemas():
    ranges = broadcast_ranges()
    assert ranges["steepness"] == (0.0, 1e6, True) and ranges["amplitude"] == (0.0, math.pi, False)
    assert ranges["gaussian_width"][1] == 1e3 and ranges["omega_s"][:2] == (0.0, 1e3)


@pytest.mark.parametrize("overrides, field", [
    ({"steepness": 1e7}, "steepness"), ({"gaussian_width": 2e3}, "gaussian_width"),
    ({"amplitude_bounds": [0.0, 4.0]}, "amplitude"), ({"omega_s_bounds": [3.0, 2000.0]}, "omega_s"),
    ({"wave": {"offset": 7.0}}, "offset"),
])
def test_an_override_the_broadcast_cannot_carry_is_refused_at_start_up(overrides, field):
    with pytest.raises(ValueError, match=f"the range of ShapeState.{field}"):
        make_head_spec("amp-wave-phase", 18, overrides, 0.0, 200.0)
    edge = {"steepness": 1e6}  # the schema's own upper bound is accepted
    assert make_head_spec("amp-wave-phase", 18, edge, 0.0, 200.0).params.steepness == 1e6


def test_the_defaults_of_every_controller_pass():
    from head_planner.core.presets import CONTROLLER_NAMES

    for name in CONTROLLER_NAMES:
        make_head_spec(name, 18, None, 1.0, 200.0)


def test_the_module_clamps_its_command_to_the_joint_limit():
    from sim_world.params import RobotParams

    assert messages.JOINT_LIMIT == RobotParams().joint_limit == 1.57  # one limit, wire and actuator
    assert core.joint_command(1.60, 0.0) == 1.57 and core.joint_command(-1.62, 0.0) == -1.57
    assert core.joint_command(1.0, 0.0) == 1.0
    assert core.joint_command(math.nan, 0.3) == 0.3 and core.joint_command(math.inf, 0.3) == 0.3
    assert core.joint_command(1.60, 0.0, joint_limit=2.0) == 1.57  # never past the wire's limit
    spec = core.make_spec(2, 18, "serpenoid", {"wave": {"amplitude": 1.5}})
    from head_planner.core.params import ShapeParams
    assert isinstance(spec.params, ShapeParams)
    inputs = core.Inputs(t=0.0, shape_t=0.0, motor=0.0, output=0.0, shape=None, shape_age=math.inf, encoder_age=0.0)
    state = core.State(status="ok", last_command=1.9)
    _, out = core.update(spec, core.State(status="starting", hold=1.9), inputs)  # a hold latched past it
    assert abs(out.motor_angle) <= 1.57
    _, out = core.update(spec, state, inputs)
    assert abs(out.motor_angle) <= 1.57


def _run(*argv: str) -> subprocess.CompletedProcess:
    return subprocess.run(snake(*argv), cwd=ROOT, capture_output=True, text=True, timeout=120)


@pytest.mark.parametrize("argv", [
    ("module", "--index", "2", "--overrides", '{"steepness": "abc"}'),
    ("module", "--index", "2", "--overrides", "null"),
    ("module", "--index", "40"),
    ("head", "--overrides", '{"steepness": 1e7}'),
    ("head", "--overrides", '{"steepness": null}'),
    ("head", "--epoch", "-1"),
    ("head", "--mode", "realtime", "--standby", "--takeover-after", "0.5"),
    ("world", "--seed", "-1"),
    ("world", "--overrides", '{"steepness": "abc"}'),
    ("world", "--modules", "300"),
    ("trial", "--controller", "amp", "--overrides", '{"steepness": null}'),
    ("trial", "--controller", "amp", "--seed", "-1"),
    ("trial", "--mode", "lockstep", "--controller", "nope"),
    ("launch", "--controller", "nope"),
    ("launch", "--overrides", '{"steepness": 1e7}'),
    ("launch", "--overrides", '{"steepness": "abc"}'),
    ("launch", "--seed", "-1"),
    ("launch", "--modules", "1"),
    ("launch", "--board", "nope"),
])
def test_every_cli_refuses_bad_input_in_one_line_with_status_2(argv):
    proc = _run(*argv)
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr
    errors = [line for line in proc.stderr.splitlines() if "error:" in line]
    assert len(errors) == 1 and errors[0].startswith(f"snake {argv[0]}: error: "), proc.stderr
    assert proc.stdout == ""


def test_launch_checks_before_it_starts_anything():
    proc = _run("launch", "--controller", "nope")
    assert proc.returncode == 2 and len(proc.stderr.splitlines()) == 1, proc.stderr  # no status lines, no nodes
