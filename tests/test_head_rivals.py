"""Other heads' broadcasts at a head (head_planner.rivals): forged and extreme epochs hold nobody.

- pure: a standby that hears one forged broadcast of epoch 2^64-1 beside the live head does
  not take over while that head speaks, forgets the forged stream after FORGET_AFTER, and
  then claims the live head's epoch + 1; a burst makes an active head step down only while
  it speaks; claims never pass the wire's range; invented streams are bounded;
- real sessions: a `snake head --standby` beside a stand-in head streaming at 100 Hz and its
  witness modules' feedback; one forged 2^64-1 broadcast; the standby stays a standby,
  and when the stand-in stops it takes over with epoch 2.
"""
from __future__ import annotations

import argparse
import math
import os
import signal
import subprocess
import threading
import time
from types import SimpleNamespace

from head_planner import rivals
from head_planner.rivals import FORGET_AFTER, MAX_STREAMS, Heads, claim, hear, newest, rival, takeover_reason
from modules.policy import Deadlines
from systemrun import start
from transport import keys, messages as m, session as ts
from transport.runtime import parse_events

U64 = 2**64 - 1
LIMIT = 0.15  # the standby's default --takeover-after
WITNESSES_OK = (0.01, 0.01, 0.01)
NOBODY_GONE: frozenset[str] = frozenset()


def _b(sender: str, inc: int, epoch: int, t: float = 0.0):
    return SimpleNamespace(sender=sender, inc=inc, epoch=epoch, t=t)


def _stream(heads: Heads, sender: str, inc: int, epoch: int, t0: float, t1: float, period: float = 0.01) -> Heads:
    k = 0
    while t0 + k * period <= t1:
        heads = hear(heads, _b(sender, inc, epoch, t0 + k * period), t0 + k * period, t0 + k * period)
        k += 1
    return heads


def test_the_forget_window_is_the_modules_epoch_silence():
    assert FORGET_AFTER == Deadlines().epoch_silence


def test_a_standby_does_not_follow_a_forged_saturated_epoch_past_its_silence():
    heads = _stream(Heads(), "head", 7, 1, 0.0, 0.5)
    heads = hear(heads, _b("rogue", 99, U64), 0.5, 0.5)  # one forged broadcast
    t = 0.5
    while t < 0.5 + FORGET_AFTER + 0.2:  # the live head goes on: nobody takes over
        t += 0.01
        heads = hear(heads, _b("head", 7, 1, t), t, t)
        assert takeover_reason(heads, t + 0.005, LIMIT, NOBODY_GONE, WITNESSES_OK) is None, t
        if t - 0.5 > FORGET_AFTER:
            assert rivals.top_epoch(heads, t) == 1 and ("rogue", 99) not in heads.streams
    # the live head dies: its token goes, and the standby claims the epoch after it, not 2^64-1
    now = t + 0.01
    assert takeover_reason(heads, now, LIMIT, frozenset({"head"}), WITNESSES_OK) == "token"
    assert claim(1, heads, now) == 2
    assert newest(heads, now).msg.sender == "head"


def test_a_takeover_while_a_forged_epoch_is_live_starts_from_the_live_heads_state_and_saturates():
    heads = _stream(Heads(), "head", 7, 1, 0.0, 0.5)
    heads = hear(heads, _b("rogue", 99, U64, t=123.0), 0.3, 0.3)
    # the head that spoke last is the live one; its token goes
    assert takeover_reason(heads, 0.51, LIMIT, frozenset({"head"}), WITNESSES_OK) == "token"
    assert newest(heads, 0.51).msg.sender == "head"
    assert claim(1, heads, 0.51) == U64  # the modules still obey 2^64-1: the claim they take
    assert claim(U64, heads, 0.51) == U64  # never past the wire's range


def test_age_takeover_needs_every_head_quiet_and_the_witnesses_heard():
    heads = _stream(Heads(), "head", 7, 1, 0.0, 1.0)
    assert takeover_reason(heads, 1.0 + LIMIT, LIMIT, NOBODY_GONE, WITNESSES_OK) is None
    assert takeover_reason(heads, 1.0 + LIMIT + 0.01, LIMIT, NOBODY_GONE, WITNESSES_OK) == "age"
    cut_off = (math.inf, 0.5, 0.01)  # most witnesses unheard: this standby is the one cut off
    assert takeover_reason(heads, 1.2, LIMIT, NOBODY_GONE, cut_off) is None
    # a lower epoch that still speaks keeps a silent higher one from being taken over
    heads = hear(Heads(), _b("other", 3, 5), 0.0, 0.0)
    heads = _stream(heads, "head", 7, 1, 0.0, 0.5)
    assert takeover_reason(heads, 0.5, LIMIT, NOBODY_GONE, WITNESSES_OK) is None
    assert takeover_reason(Heads(), 5.0, LIMIT, NOBODY_GONE, WITNESSES_OK) is None  # nobody to follow


def test_an_active_head_steps_down_for_a_speaking_rival_stream_the_robot_follows_only():
    one = hear(Heads(), _b("rogue", 99, U64), 0.0, 0.0)
    assert rival(one, 1, 0.001, LIMIT, {1, U64}) is None  # one broadcast is a stray
    burst = hear(one, _b("rogue", 99, U64), 0.001, 0.001)
    assert rival(burst, 1, 0.002, LIMIT, {1, U64}).msg.sender == "rogue"
    assert rival(burst, 1, 0.002, LIMIT, {1}) is None  # no module follows it: the robot cannot hear it
    assert rival(burst, 1, 0.001 + LIMIT + 0.01, LIMIT, {U64}) is None  # gone quiet: no rival
    spread = hear(hear(Heads(), _b("a", 1, 9), 0.0, 0.0), _b("b", 2, 9), 0.001, 0.001)
    assert rival(spread, 1, 0.002, LIMIT, {9}) is None  # two one-message streams are not a head
    assert rival(_stream(Heads(), "s", 3, 2, 0.0, 0.1), 2, 0.1, LIMIT, {2}) is None  # not higher
    strays = hear(one, _b("rogue", 99, U64), 0.39, 0.39)  # the same stream's second message, 0.39 s on
    assert rival(strays, 1, 0.39, LIMIT, {U64}) is None  # two strays far apart are no rival


def test_invented_streams_are_bounded_and_the_speaking_head_kept():
    heads = Heads()
    for k in range(10 * MAX_STREAMS):
        heads = hear(heads, _b("head", 7, 1), k * 1e-4, k * 1e-4)
        heads = hear(heads, _b(f"r{k}", k, U64), k * 1e-4, k * 1e-4)
    assert len(heads.streams) <= MAX_STREAMS and ("head", 7) in heads.streams


def test_a_reordered_older_broadcast_is_not_the_newest():
    heads = hear(Heads(), _b("head", 7, 1, t=2.0), 2.0, 2.0)
    heads = hear(heads, _b("head", 7, 1, t=1.0), 1.0, 2.01)
    s = heads.streams[("head", 7)]
    assert s.msg.t == 2.0 and s.heard == 2


# -- real sessions ---------------------------------------------------------------------------
def _config(*argv):
    return ts.config_from_args(ts.add_config_arguments(argparse.ArgumentParser()).parse_args(list(argv)))


def _feedback(robot: str, index: int, seq: int, now: float) -> m.ModuleFeedback:
    return m.ModuleFeedback(robot=robot, inc=m.INCARNATION, stamp=now, seq=seq, index=index, tick=0, t=now,
                            output_angle=0.1, motor_angle=0.1, torque=0.0, setpoint=0.1, status="ok",
                            shape_seq=seq, shape_epoch=1, loop_rate_hz=100.0)


def test_a_standby_head_keeps_to_the_live_head_after_a_forged_saturated_epoch():
    from head_planner.process import initial_state, make_head_spec, to_message

    robot, n, hub = "rivals", 6, ts.free_tcp_endpoint()
    spec = make_head_spec("amp-wave-phase", n, None, 0.0, 100.0)
    a = spec.active
    witnesses = sorted({a[0], a[len(a) // 2], a[-1]})
    with ts.open_session(_config("--serve-hub", "--hub", hub, "--robot", robot)) as s:
        shape_pub = ts.declare_control_publisher(s, keys.head_shape(robot))
        fb_pubs = {i: ts.declare_control_publisher(s, keys.module_feedback(robot, i)) for i in witnesses}
        standby = start("head", "--standby", "--mode", "realtime", "--rate", "100", "--modules", str(n),
                        "--robot", robot, "--hub", hub, "--id", "standby")
        lines: list[str] = []
        reader = threading.Thread(target=lambda: lines.extend(standby.stderr), daemon=True)
        reader.start()
        try:
            state, seq = initial_state(spec, 0.0), 0

            def pump(until: float, head: bool) -> None:
                nonlocal seq
                while time.monotonic() < until:
                    now = time.monotonic()
                    seq += 1
                    if head:
                        shape_pub.put(m.encode(to_message(state, robot, "head", 1, seq, now, 0)))
                    for i, pub in fb_pubs.items():
                        pub.put(m.encode(_feedback(robot, i, seq, now)))
                    time.sleep(0.01)

            up = time.monotonic() + 30
            while time.monotonic() < up and not any('"event": "up"' in ln for ln in lines):
                pump(time.monotonic() + 0.1, head=True)
            assert any('"event": "up"' in ln for ln in lines), "".join(lines)[-3000:]
            pump(time.monotonic() + 1.0, head=True)
            now = time.monotonic()
            forged = m.replace(to_message(state, robot, "rogue", U64, 1, now, 0), inc=m.new_incarnation())
            shape_pub.put(m.encode(forged))
            forged_at = time.monotonic()
            pump(forged_at + FORGET_AFTER + 0.5, head=True)
            stopped_at = time.monotonic()
            pump(stopped_at + 1.0, head=False)  # the stand-in head stops; the witnesses go on
        finally:
            standby.send_signal(signal.SIGTERM)
            try:
                standby.wait(15)
            except subprocess.TimeoutExpired:
                os.killpg(standby.pid, signal.SIGKILL)
            reader.join(5)
    events = parse_events("".join(lines))
    assert any(e["event"] == "heard_epoch" and e["epoch"] == U64 for e in events), events
    takeovers = [e for e in events if e["event"] == "takeover"]
    assert takeovers, events[-20:]
    first = takeovers[0]
    assert first["t"] > stopped_at, (first, forged_at, stopped_at)  # not while the live head spoke
    assert first["epoch"] == 2 and first["followed"] == "head", first
    assert first["t"] - stopped_at < 0.5, first


def test_a_standby_takes_over_from_a_head_dead_longer_than_its_stream_is_remembered():
    heads = Heads()
    for k in range(10):
        heads = hear(heads, _b("h1", 1, 1), 0.01 * k, 0.01 * k)
    late = 0.09 + FORGET_AFTER + 1.0  # the standby judged nothing for a while (a stall, stale witnesses)
    assert newest(heads, late) is not None and newest(heads, late).msg.sender == "h1"
    assert takeover_reason(heads, late, LIMIT, frozenset(), (0.0, 0.0, 0.0)) == "age"
    assert claim(0, heads, late) == 1  # nothing live: its own epoch + 1 (the modules fall back to it)
