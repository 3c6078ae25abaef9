"""`snake status` and `snake replay --follow-head` with a CPG head, whose broadcasts are
CpgFeedback on head/cpg (a shape-based head's are ShapeState on head/shape).

- status: a CpgFeedback published on head/cpg shows in the snapshot and the table;
- replay: a recording of module feedback, replayed with --follow-head beside a stand-in CPG
  head that broadcasts on head/cpg only, goes out paced by that head (no follow timeouts).
"""
from __future__ import annotations

import argparse
import json
import time

from deploy.recording.replay import head_broadcast_keys
from deploy.recording.status import StatusModel, render
from systemrun import finish, start
from transport import keys, messages as m, session as ts


def _config(*argv):
    return ts.config_from_args(ts.add_config_arguments(argparse.ArgumentParser()).parse_args(list(argv)))


def _cpg(robot: str, seq: int, tick: int) -> m.CpgFeedback:
    return m.CpgFeedback(robot=robot, sender="head", inc=m.INCARNATION, epoch=3, stamp=time.monotonic(), seq=seq,
                         tick=tick, t=tick * 0.005, cpg_offset=0.25, cpg_offset_rate=-0.5, mean_signed_torque=0.125)


def _feedback(robot: str, index: int, tick: int) -> m.ModuleFeedback:
    return m.ModuleFeedback(robot=robot, inc=m.INCARNATION, stamp=1.0 + tick * 0.005, seq=tick + 1, index=index,
                            tick=tick, t=tick * 0.005, output_angle=0.1, motor_angle=0.1, torque=0.0, setpoint=0.1,
                            status="ok", shape_seq=tick, shape_epoch=3, loop_rate_hz=200.0)


def test_the_replay_follows_both_broadcast_keys():
    assert head_broadcast_keys("r") == (keys.head_shape("r"), keys.head_cpg("r"))


def test_status_shows_a_cpg_heads_broadcast():
    robot = "statuscpg"
    with ts.open_session(_config("--serve-hub", "--hub", ts.free_tcp_endpoint(), "--robot", robot)) as s:
        model = StatusModel(s, robot, 2, 0.5)
        try:
            pub = ts.declare_control_publisher(s, keys.head_cpg(robot))
            deadline, snap = time.monotonic() + 5.0, None
            seq = 0
            while time.monotonic() < deadline:
                seq += 1
                pub.put(m.encode(_cpg(robot, seq, 40)))
                time.sleep(0.05)
                model.poll(time.monotonic())
                snap = model.snapshot(time.monotonic())
                if snap["cpg"] is not None:
                    break
        finally:
            model.close()
    assert snap is not None and snap["cpg"] is not None, snap
    c = snap["cpg"]
    assert (c["sender"], c["epoch"], c["tick"], c["cpg_offset"]) == ("head", 3, 40, 0.25)
    assert snap["shape"] is None
    assert "cpg tick 40" in render(snap)


def test_replay_follows_a_cpg_head(tmp_path):
    from deploy.recording.mcap_io import McapLog

    robot, hub, ticks = "replaycpg", ts.free_tcp_endpoint(), 3
    path = tmp_path / "cpg.mcap"
    log = McapLog(path)
    for k in range(ticks):
        for i in (0, 2):
            log.add(keys.module_feedback(robot, i), m.encode(_feedback(robot, i, k)), (k + 1) * 5_000_000)
    log.close()
    with ts.open_session(_config("--serve-hub", "--hub", hub, "--robot", robot)) as s:
        token = s.liveliness().declare_token(keys.alive(robot, "head", "head"))
        pub = ts.declare_control_publisher(s, keys.head_cpg(robot))
        replay = start("replay", str(path), "--robot", robot, "--follow-head", "--hub", hub)
        seq = 0
        while replay.poll() is None and seq < 600:  # the stand-in head has broadcast every tick
            seq += 1
            pub.put(m.encode(_cpg(robot, seq, ticks)))
            time.sleep(0.05)
        code, out, err = finish(replay, 30)
        token.undeclare()
    assert code == 0, err[-2000:]
    report = json.loads(out.strip().splitlines()[-1])["replayed"]
    assert report["follow_timeouts"] == 0 and report["head_tick"] == ticks, report
    assert report["sent"] == 2 * ticks, report
