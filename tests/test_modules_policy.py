"""The module's input-age policy, driven by hand (time is an argument)."""
import math

from deploy.launching.graph import RunOptions, build_graph, from_json, to_json
from modules.policy import (
    PITCH_COMMAND_PERIOD, REOPEN_MAX_WAIT, RETURN_FOR, STEADY_FOR, Deadlines, ReopenWatch, hold_angle, module_status,
    pitch_command_due,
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


def test_a_session_is_reopened_for_a_sender_lost_while_another_is_heard_steadily():
    assert STEADY_FOR == 0.5 and RETURN_FOR == 0.2  # the times below
    w = ReopenWatch(2.0)  # the head last heard at 98.0
    assert w.check({"encoders": 0.01, "shape": math.inf}, 100.0) is None  # never heard: starting up
    assert w.check({"encoders": 0.01, "shape": 2.3}, 100.3) is None  # encoders steady only 0.3 s
    assert w.check({"encoders": 0.01, "shape": 2.6}, 100.6) == "shape"  # one sender lost, the other steady
    assert w.check({"encoders": 0.01, "shape": 5.5}, 103.5) is None  # the second try waits 4 s
    assert w.check({"encoders": 0.01, "shape": 6.7}, 104.7) == "shape"
    for k in range(10):  # then 8, 16, 30, 30 ... s
        w.check({"encoders": 0.01, "shape": 52.0 + 40 * k}, 150.0 + 40 * k)
    assert w.check({"encoders": 0.01, "shape": 532.0}, 600.0 + REOPEN_MAX_WAIT) == "shape"
    assert w.check({"encoders": 0.01, "shape": 0.01}, 700.0) is None and w.attempts > 0  # coming back
    assert w.check({"encoders": 0.01, "shape": 0.01}, 700.25) is None and w.attempts == 0  # back: reset


def test_no_reopen_on_a_lossy_link_after_a_freeze_or_with_every_input_silent():
    w = ReopenWatch(2.0)
    for k in range(40):  # encoders with a 0.15 s gap now and then (a retransmission), the head silent
        assert w.check({"encoders": 0.15 if k % 4 == 0 else 0.01, "shape": 3.0 + 0.1 * k}, 10.0 + 0.1 * k) is None
    w = ReopenWatch(2.0)
    for k in range(80):  # the head steady, encoders back for one sample after each 0.3 s gap: lossy, not lost
        assert w.check({"encoders": 0.01 if k % 4 == 0 else 0.1 * (k % 4), "shape": 0.01}, 10.0 + 0.1 * k) is None
    w = ReopenWatch(2.0)
    w.check({"encoders": 0.01, "shape": 2.5}, 20.0)
    assert w.check({"encoders": 0.01, "shape": 3.0}, 20.5, resumed=True) is None  # frozen: steady from here
    assert w.check({"encoders": 0.01, "shape": 3.9}, 21.4) is None
    assert w.check({"encoders": 0.01, "shape": 4.3}, 21.8) is None and w.check(
        {"encoders": 0.01, "shape": 4.5}, 22.0) == "shape"
    w = ReopenWatch(2.0)  # every input silent: the module's own link, Zenoh's to restore
    assert all(w.check({"encoders": 3.0 + k, "shape": 3.0 + k}, 30.0 + k) is None for k in range(60))


def test_a_module_cut_off_and_linked_again_with_nothing_coming_reopens():
    # partitioned at 10 s: its links go at 11 s (the lease), come back at 12.5 s, and still
    # nothing comes (the peers kept its stale transport; docs/faults.md)
    link = {"up": True}
    w = ReopenWatch(2.0)
    check = lambda t: w.check({"encoders": t - 10.0, "shape": t - 10.0}, t, linked=lambda: link["up"])  # noqa: E731
    assert check(10.5) is None
    link["up"] = False
    assert all(check(11.0 + 0.1 * k) is None for k in range(15))
    link["up"] = True
    assert check(12.5) is None and check(12.9) is None  # linked 0.4 s: data may still come
    assert check(13.1) is not None
    assert check(13.2) is None  # then at doubling waits
    w = ReopenWatch(2.0)  # the same, but the healed links deliver for 0.2 s and then close
    link["up"] = True
    w.check({"encoders": 0.01, "shape": 0.01}, 10.0, linked=lambda: link["up"])
    link["up"] = False
    assert all(w.check({"encoders": 0.1 * k, "shape": 0.1 * k}, 10.0 + 0.1 * k, linked=lambda: link["up"]) is None
               for k in range(2, 21))
    link["up"] = True
    assert w.check({"encoders": 2.1, "shape": 2.1}, 12.1, linked=lambda: link["up"]) is None
    for k in range(5):  # the burst
        assert w.check({"encoders": 0.01, "shape": 0.01}, 12.2 + 0.05 * k, linked=lambda: link["up"]) is None
    assert w.check({"encoders": 0.9, "shape": 0.9}, 13.3, linked=lambda: link["up"]) is None
    assert w.check({"encoders": 1.1, "shape": 1.1}, 13.5, linked=lambda: link["up"]) is not None
    w = ReopenWatch(2.0)  # 30 % loss: a link drops now and then, never every one for a lease
    for k in range(100):
        link["up"] = k % 5 != 0
        assert w.check({"encoders": 3.0 + 0.1 * k, "shape": 3.0 + 0.1 * k}, 10.0 + 0.1 * k,
                       linked=lambda: link["up"]) is None
    w = ReopenWatch(2.0)  # a freeze: the process was away, not cut off
    link["up"] = False
    w.check({"encoders": 0.5, "shape": 0.5}, 20.0, linked=lambda: link["up"])
    w.check({"encoders": 2.0, "shape": 2.0}, 21.5, linked=lambda: link["up"])
    link["up"] = True
    assert w.check({"encoders": 2.6, "shape": 2.6}, 22.1, resumed=True, linked=lambda: link["up"]) is None
    assert w.check({"encoders": 3.2, "shape": 3.2}, 22.7, linked=lambda: link["up"]) is None


def test_a_backlog_burst_from_a_closing_link_does_not_restart_the_silence():
    # the head's lease runs out only after the cut ends: its queued broadcasts arrive at once, then
    # nothing (tests/test_faults_scenarios.py, the cut); the silence still counts from 10.0
    w = ReopenWatch(2.0)
    assert w.check({"encoders": 0.01, "shape": 0.01}, 10.0) is None
    assert w.check({"encoders": 0.01, "shape": 1.0}, 11.0) is None
    assert w.check({"encoders": 0.01, "shape": 0.002}, 12.4) is None  # the burst
    assert w.check({"encoders": 0.01, "shape": 0.05}, 12.45) is None  # fresh: maybe coming back
    assert w.check({"encoders": 0.01, "shape": 0.2}, 12.6) == "shape"  # 2.6 s since the link went
    w = ReopenWatch(2.0)  # a real return: steady for RETURN_FOR, then the silence starts afresh
    w.check({"encoders": 0.01, "shape": 0.01}, 10.0)
    w.check({"encoders": 0.01, "shape": 1.5}, 11.5)
    for k in range(4):
        assert w.check({"encoders": 0.01, "shape": 0.01}, 11.6 + 0.1 * k) is None
    assert w.check({"encoders": 0.01, "shape": 1.5}, 13.4) is None  # 1.5 s silent since 11.9


def test_an_input_silent_while_its_sender_no_longer_subscribes_reopens():
    # after a partition Zenoh may report its links all along and never declare the world's
    # subscription to the commands again (docs/faults.md)
    sub = {"up": True}
    w = ReopenWatch(2.0)
    by = {"encoders": lambda: sub["up"], "shape": lambda: True}  # the world's subscription went
    check = lambda t: w.check({"encoders": t - 10.0, "shape": t - 10.0}, t, heard_by=by)  # noqa: E731
    assert all(check(10.0 + 0.05 * k) is None for k in range(40))  # silent 2 s, still declared: wait
    sub["up"] = False
    assert all(check(12.0 + 0.05 * k) is None for k in range(10))  # unmatched for less than 0.5 s
    assert check(12.5) == "encoders"
    assert check(12.6) is None  # then at doubling waits
    gone = {"encoders": lambda: True, "shape": lambda: False}
    w = ReopenWatch(2.0)  # the head's subscription went, its broadcasts silent, the encoders steady
    got = [w.check({"encoders": 0.01, "shape": 0.05 * k}, 10.0 + 0.05 * k, heard_by=gone) for k in range(40)]
    assert got.index("shape") == 31  # silent over a lease from k = 21, unsubscribed 0.5 s since
    w = ReopenWatch(2.0)  # silent for less than a lease: a lossy link's gap
    assert all(w.check({"encoders": 0.9, "shape": 0.9}, 10.0 + 0.05 * k, heard_by=gone) is None for k in range(40))
    w = ReopenWatch(2.0)  # just resumed from a freeze: the ages alone tell nothing
    assert all(w.check({"encoders": 3.0, "shape": 3.0}, 10.0 + 0.05 * k, resumed=True, heard_by=gone) is None
               for k in range(40))


def test_the_steady_shortcut_of_reopen_watch_changes_no_decision_or_state():
    # check() skips the full pass while every input is steady and nothing is pending; driven
    # through gaps, cuts, freezes, resumes and unsubscribed senders, it must decide and remember
    # exactly what the full pass alone does
    import random

    for seed in range(40):
        rng = random.Random(seed)
        after = 2.0 if seed % 4 else 0.15  # 0.15: a lease shorter than STEADY_AGE
        fast, full = ReopenWatch(after), ReopenWatch(after)
        last = {"encoders": 10.0, "shape": 10.0}
        now, linked_up, subscribed, steady = 10.0, True, True, True
        for _ in range(1500):
            if rng.random() < 0.01:
                steady = not steady  # long steady spells, and spells of gaps, cuts and freezes
            now += 0.005 if steady else rng.choice((0.005, 0.01, 0.05, 0.3))
            for name in last:
                if steady or rng.random() < (0.9 if rng.random() < 0.7 else 0.02):
                    last[name] = now - rng.choice((0.0, 0.001, 0.08, 0.1) if steady else (0.0, 0.1, 0.2))
            if rng.random() < 0.05:
                linked_up = not linked_up
            if rng.random() < 0.03:
                subscribed = not subscribed
            ages = {name: (math.inf if rng.random() < 0.01 else now - t) for name, t in last.items()}
            resumed = not steady and rng.random() < 0.02
            by = {"encoders": lambda: subscribed, "shape": lambda: True}
            got = fast.check(dict(ages), now, resumed, lambda: linked_up, by)
            want = full._check_all(dict(ages), now, resumed, lambda: linked_up, by)
            assert got == want and vars(fast) == vars(full), (seed, after, now)
