"""The pure parts of fault handling: stamp-based ages, safe stop hold/limp, epochs, event lines."""
import logging
import math

import pytest

from modules import core
from modules.policy import Deadlines, command_mode
from modules.process import Received
from transport.runtime import log_event, parse_events
from transport.staleness import Baselines, DelayBaseline


def test_delay_baseline_sees_a_backlog_as_old_and_tolerates_drift():
    b = DelayBaseline()
    for k in range(100):  # on time: sent at k*5 ms, arrives 0.3 ms later, sender clock 1000 s ahead
        now = 0.005 * k
        b = b.seen(1000.0 + now - 0.0003, now)
        assert b.excess(1000.0 + now - 0.0003, now) == pytest.approx(0.0, abs=1e-12)
    # a resumed reader drains messages sent 2 s ago: arrival says fresh, the stamp says 2 s late
    now = 2.5
    old_stamp = 1000.0 + 0.5 - 0.0003
    b = b.seen(old_stamp, now)
    assert b.excess(old_stamp, now) == pytest.approx(2.0, abs=1e-3)
    assert now - b.effective_arrival(old_stamp, now) == pytest.approx(2.0, abs=1e-3)
    # a clock running 50 ppm slow (inside the allowed drift) never looks late
    c = DelayBaseline(drift=1e-4)
    for k in range(2000):
        now = 0.01 * k
        stamp = now * (1 - 5e-5)
        c = c.seen(stamp, now)
    assert c.excess(stamp, now) < 1e-4


def test_baselines_are_per_sender_and_forgettable():
    bs = Baselines()
    assert bs.arrival("a", 10.0, 1.0) == 1.0
    assert bs.arrival("b", 500.0, 1.0) == 1.0  # another sender, another clock
    assert bs.arrival("a", 10.0, 3.0) == pytest.approx(1.0, abs=1e-3)  # "a"'s old stamp: arrived on time at 1 s
    bs.forget("a")
    assert bs.arrival("a", 10.0, 3.0) == 3.0


def spec(stop_mode):
    return core.make_spec(0, 6, "amp-wave-phase", deadlines=Deadlines(0.0075, 0.25, 0.05), stop_mode=stop_mode)


@pytest.mark.parametrize("stop_mode", ["hold", "limp"])
def test_safe_stop_holds_or_goes_limp_and_never_commands_past_the_limit(stop_mode):
    s = spec(stop_mode)
    state = core.State()
    # no shape state ever: starting (hold, whatever the stop mode)
    inputs = core.Inputs(t=0.0, shape_t=0.0, motor=0.1, output=0.12, shape=None, shape_age=math.inf, encoder_age=0.0)
    state, out = core.update(s, state, inputs)
    assert (out.status, out.mode) == ("starting", "hold")
    assert command_mode("safe_stop", stop_mode) == stop_mode
    assert command_mode("stale_encoders", stop_mode) == stop_mode
    assert command_mode("dead_reckoning", stop_mode) == "position"
    # stale encoders at a joint pushed past its range: the command stays within the limit
    state = core.State(status="ok", last_command=1.5)
    inputs = core.Inputs(t=1.0, shape_t=1.0, motor=1.9, output=2.5, shape=None, shape_age=math.inf, encoder_age=1.0)
    state, out = core.update(s, state, inputs)
    assert out.status == "stale_encoders" and out.mode == stop_mode
    assert abs(out.motor_angle) <= 1.57


def test_bad_stop_mode_or_deadlines_are_refused():
    with pytest.raises(ValueError):
        spec("floppy")
    with pytest.raises(ValueError):
        core.make_spec(0, 6, "amp-wave-phase", deadlines=Deadlines(0.5, 0.25, 0.05))


class Msg:
    def __init__(self, epoch, tick=0, sender="h", inc=1):
        self.epoch, self.tick, self.sender, self.inc = epoch, tick, sender, inc


def test_modules_obey_only_the_highest_epoch():
    rx = Received()
    assert rx.add_shape(Msg(1), 0.0) == "new_epoch"
    assert rx.add_shape(Msg(1), 0.1) is None
    assert rx.add_shape(Msg(2, sender="standby"), 0.2) == "new_epoch"
    assert rx.add_shape(Msg(1), 0.3) == "old_epoch"  # the old head, healed: ignored
    assert rx.newest_shape[0].epoch == 2 and rx.old_epoch == 1


def test_events_round_trip_through_a_log(caplog):
    log = logging.getLogger("faults-test")
    with caplog.at_level(logging.INFO, logger="faults-test"):
        log_event(log, "takeover", 12.5, epoch=2)
        log.info("an ordinary line")
    events = parse_events(caplog.text)
    assert events == [{"t": 12.5, "event": "takeover", "epoch": 2}]


def test_time_in_status_sums_the_intervals_and_counts_an_open_one_to_the_end():
    from deploy.faultlab.faults import time_in_status

    ev = [{"event": "status", "status": "ok", "t": 0.0}, {"event": "status", "status": "safe_stop", "t": 1.0},
          {"event": "epoch", "t": 1.1}, {"event": "status", "status": "ok", "t": 1.3},
          {"event": "status", "status": "safe_stop", "t": 2.0}, {"event": "status", "status": "ok", "t": 9.0}]
    assert abs(time_in_status(ev, "safe_stop", 2.5) - 0.8) < 1e-12  # the change at 9 s is after the end
    assert time_in_status(ev, "dead_reckoning", 2.5) == 0.0


def test_status_at_is_the_last_change_before_the_time():
    from deploy.faultlab.faults import status_at

    ev = [{"event": "status", "status": "ok", "t": 0.5}, {"event": "epoch", "t": 0.7},
          {"event": "status", "status": "stale_encoders", "t": 1.0}]
    assert status_at(ev, 0.1) is None and status_at(ev, 0.9) == "ok" and status_at(ev, 1.5) == "stale_encoders"


def test_a_module_dropped_before_its_kill_is_detected_by_its_token():
    from deploy.faultlab.faults import analyse_fault

    head = [{"event": "module_dropped", "index": 2, "reason": "age", "t": 9.98},
            {"event": "module_token", "index": 2, "alive": False, "t": 10.024},
            {"event": "module_dropped", "index": 2, "reason": "age", "t": 12.8}]
    out = {"scenario": {"standby": False}, "events": {"head": head},
           "record": [{"t": 10.0, "action": "sigkill", "target": "m2"}]}
    res = analyse_fault({"kind": "kill", "target": 2}, out, [0, 2, 4], {})
    assert res["already_dropped"] and res["drop_reason"] == "token"
    assert abs(res["detection_ms"] - 24.0) < 1e-9


def test_a_partitioned_module_has_recovered_once_readmitted_and_working_again():
    # after the partition the head readmits module 2 at 5.1 s, but its encoders stay stale (the
    # world's link to it did not come back) until its session reopen: back to normal at 5.9 s
    from deploy.faultlab.faults import analyse_fault

    head = [{"event": "module_dropped", "index": 2, "reason": "age", "t": 3.05},
            {"event": "module_rejoined", "index": 2, "t": 5.1}]
    m2 = [{"event": "status", "status": status, "t": t} for status, t in (
        ("ok", 0.1), ("stale_encoders", 3.04), ("safe_stop", 5.3), ("stale_encoders", 5.5), ("ok", 5.9))]
    out = {"scenario": {"standby": False}, "events": {"head": head, "m2": m2},
           "record": [{"t": 3.0, "action": "link_down", "target": "m2"},
                      {"t": 5.0, "action": "link_up", "target": "m2"}]}
    res = analyse_fault({"kind": "partition", "target": 2}, out, [0, 2, 4], {2: m2})
    assert abs(res["detection_ms"] - 50.0) < 1e-6
    assert abs(res["readmitted_ms"] - 100.0) < 1e-6 and abs(res["recovery_ms"] - 900.0) < 1e-6, res
    m2[-1]["status"] = "stale_encoders"  # never working again: not recovered
    assert analyse_fault({"kind": "partition", "target": 2}, out, [0, 2, 4], {2: m2})["recovery_ms"] is None
    m2[1:] = []  # working all along (a fault it rode through): recovered when readmitted
    assert abs(analyse_fault({"kind": "partition", "target": 2}, out, [0, 2, 4], {2: m2})["recovery_ms"] - 100.0) < 1e-6


def test_a_rejoin_that_is_a_backlogs_moment_is_not_working_at_the_end():
    # after the heal a moment's backlog makes module 2 ok for 0.3 s, then nothing comes again
    from deploy.faultlab.faults import analyse_fault

    head = [{"event": "module_dropped", "index": 2, "reason": "age", "t": 3.05},
            {"event": "module_rejoined", "index": 2, "t": 5.1}]
    m2 = [{"event": "status", "status": status, "t": t} for status, t in (
        ("ok", 0.1), ("stale_encoders", 3.04), ("ok", 5.15), ("dead_reckoning", 5.4), ("stale_encoders", 5.45))]
    world = [{"event": "stopped", "t": 12.0}]
    out = {"scenario": {"standby": False}, "events": {"head": head, "m2": m2, "world": world},
           "record": [{"t": 3.0, "action": "link_down", "target": "m2"},
                      {"t": 5.0, "action": "link_up", "target": "m2"}]}
    res = analyse_fault({"kind": "partition", "target": 2}, out, [0, 2, 4], {2: m2})
    assert abs(res["recovery_ms"] - 150.0) < 1e-6 and res["working_at_end"] == 0.0, res
    m2.append({"event": "status", "status": "ok", "t": 11.5})  # working again for the last 0.5 s
    assert analyse_fault({"kind": "partition", "target": 2}, out, [0, 2, 4], {2: m2})["working_at_end"] == 0.5


def test_the_table_tells_a_blow_up_stop_from_a_jam():
    from deploy.faultlab.faults import table

    rows = [{"scenario": name, "transport": "tcp", "escaped": escaped, "unstable": unstable, "crashes": []}
            for name, escaped, unstable in (("a", True, False), ("b", False, False), ("c", False, True))]
    lines = table(rows).splitlines()
    assert lines[0].split()[:6] == ["scenario", "link", "detect", "ms", "recover", "ms"]
    assert [line.split()[4] for line in lines[1:]] == ["yes", "no", "unstable"]  # after the two "-" latencies
