"""The module's input-age policy, driven by hand (time is an argument)."""
import math

from deploy.graph import RunOptions, build_graph, from_json, to_json
from modules.policy import (
    ALL_SILENT_FACTOR, PITCH_COMMAND_PERIOD, REOPEN_MAX_WAIT, Deadlines, hold_angle, module_status,
    pitch_command_due, reopen_input,
)
from modules.sea import SeaParams
from sim_world.params import RobotParams

D = Deadlines(shape_late=0.0075, shape_grace=0.25, encoder_timeout=0.05)


def test_late_shape_dead_reckons_then_safe_stops():
    assert module_status(math.inf, 0.0, D) == "starting"
    assert module_status(0.0, 0.0, D) == "ok"
    assert module_status(0.1, 0.0, D) == "dead_reckoning"
    assert module_status(0.26, 0.0, D) == "safe_stop"
    assert module_status(0.0, 0.06, D) == "stale_encoders"
    assert module_status(math.inf, 0.0, D, needs_shape=False) == "ok"  # a pitch module


def test_a_hold_keeps_the_angle_latched_when_it_began():
    latched = hold_angle("safe_stop", "dead_reckoning", None, 0.3, 0.5)
    assert latched == 0.3
    assert hold_angle("safe_stop", "safe_stop", latched, 0.9, 0.5) == 0.3  # pushed later: still 0.3
    assert hold_angle("stale_encoders", "ok", None, 0.3, 0.5) == 0.5  # angle unknown: last command
    assert hold_angle("ok", "safe_stop", 0.3, 0.9, 0.5) is None


def test_module_actuator_figures_match_the_world():
    robot = RobotParams()
    assert SeaParams() == SeaParams(k_spring=robot.k_spring, joint_limit=robot.joint_limit)


def test_the_graph_round_trips_and_names_one_node_per_module():
    graph = build_graph(RunOptions(modules=6, controller="cpg-decentral"))
    assert from_json(to_json(graph)) == graph
    modules = graph.by_role("module")
    assert [n.command[:4] for n in modules] == [("snake", "module", "--index", str(i)) for i in range(6)]
    assert "module/i-2/neighbor" in modules[2].inputs and "head/shape" not in modules[1].inputs


def test_a_pitch_module_sends_a_changed_command_at_once_and_an_unchanged_one_at_its_period():
    assert pitch_command_due(("position", 0.0), None, 4.0)  # the first
    last = ("position", 0.0, 4.0)
    assert not pitch_command_due(("position", 0.0), last, 4.0 + 0.5 * PITCH_COMMAND_PERIOD)
    assert pitch_command_due(("position", 0.0), last, 4.0 + 1.01 * PITCH_COMMAND_PERIOD)
    assert pitch_command_due(("hold", 0.0), last, 4.01)  # a safe stop goes out at once
    assert pitch_command_due(("position", 0.02), last, 4.01)
    assert PITCH_COMMAND_PERIOD < 0.25  # inside the world's stale-command limit (sim_world.process)


def test_a_session_is_reopened_for_a_silent_input_once_heard_at_doubling_waits():
    fresh = {"encoders": 0.01}
    assert reopen_input({**fresh, "shape": math.inf}, 100.0, 2.0, 0) is None  # never heard: starting up
    assert reopen_input({**fresh, "shape": 1.9}, 100.0, 2.0, 0) is None
    assert reopen_input({**fresh, "shape": 2.1}, 2.1, 2.0, 0) == "shape"  # one sender lost, the other heard
    assert reopen_input({**fresh, "shape": 10.0}, 1.0, 2.0, 0) is None  # just reopened
    assert reopen_input({**fresh, "shape": 10.0}, 7.9, 2.0, 2) is None  # third try: 8 s after the second
    assert reopen_input({**fresh, "shape": 10.0}, 8.1, 2.0, 2) == "shape"
    assert reopen_input({**fresh, "shape": 100.0}, REOPEN_MAX_WAIT + 0.1, 2.0, 10) == "shape"  # the wait stops growing
    # every input silent: the module's own link, which Zenoh restores itself; wait longer
    silent = 2.0 * ALL_SILENT_FACTOR
    assert reopen_input({"encoders": silent - 0.1, "shape": silent - 0.1}, 100.0, 2.0, 0) is None
    assert reopen_input({"encoders": silent + 0.1, "shape": silent + 0.2}, 100.0, 2.0, 0) == "encoders"
