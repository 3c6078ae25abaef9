"""Real processes, real Zenoh on loopback, no mocks.

The test process is the hub (``--serve-hub`` on a free port); each child is
``python -c CHILD`` built on the same session factory. Children run in their
own process groups, are killed in the fixture, and every wait polls with a
deadline.
"""
import argparse
import os
import signal
import time

import pytest

from transport import keys, rejections as schema, session as ts
from transport.liveliness import LivelinessWatcher
from transport.messages import ModuleFeedback, ShapeState
from transport.testing import kill_group, read_line, spawn_python, wait_for

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

CHILD = r'''
import argparse, sys, time
from transport import keys, liveliness, session as ts
from transport.messages import ModuleFeedback, ShapeState
from transport.messages import INCARNATION, encode, pack, to_wire

p = ts.add_config_arguments(argparse.ArgumentParser())
p.add_argument("--job", required=True)
args = p.parse_args()
robot = args.robot
end = time.monotonic() + 30.0  # never outlive a crashed test by long


def feedback(index, seq, robot=robot):
    return ModuleFeedback(robot=robot, inc=INCARNATION, index=index, stamp=time.monotonic(), seq=seq, tick=0, t=0.1,
                          output_angle=0.2, motor_angle=0.25, torque=-0.5, setpoint=0.2, status="ok",
                          shape_seq=1, shape_epoch=1, loop_rate_hz=200.0)


with ts.open_session(ts.config_from_args(args)) as s:
    if args.job == "token":
        token = liveliness.declare_alive(s, robot, "module", 3)
        print("ready", flush=True)
        while time.monotonic() < end:
            time.sleep(0.05)
    elif args.job == "feedback":
        pubs = {i: ts.declare_control_publisher(s, keys.module_feedback(robot, i)) for i in range(3, 8)}
        foreign = ts.declare_control_publisher(s, keys.module_feedback("other", 3))
        print("ready", flush=True)
        seq = 0
        while time.monotonic() < end:
            seq += 1
            pubs[3].put(encode(feedback(3, seq)))                      # valid
            pubs[4].put(b"\xc1 not msgpack")                           # malformed
            pubs[5].put(encode(feedback(6, seq)))                      # index differs from key
            bad = to_wire(feedback(7, seq)); bad["torque"] = float("nan")
            pubs[7].put(pack(bad))                                     # NaN
            pubs[6].put(encode(feedback(6, seq, robot="other")))       # wrong robot in payload
            foreign.put(encode(feedback(3, seq, robot="other")))       # other robot's key
            time.sleep(0.01)
    elif args.job == "shape":
        pub = ts.declare_control_publisher(s, keys.head_shape(robot))
        print("ready", flush=True)
        seq = 0
        while time.monotonic() < end:
            seq += 1
            pub.put(encode(ShapeState(
                robot=robot, sender="h", inc=INCARNATION, epoch=1, stamp=time.monotonic(), seq=seq, tick=0, t=seq * 0.002,
                basis="halfwave", steepness=40.0, gaussian_width=0.5, temporal_phase=0.1 * seq,
                phase_rate=3.0, phase_deviation=0.0, phase_deviation_rate=0.0, offset=0.0,
                offset_rate=0.0, first_index=0, edges=(0.0, 0.5), omega_s=(9.4,), amplitude=(0.7,),
                omega_s_rate=(0.0,), amplitude_rate=(0.0,))))
            time.sleep(0.002)
    elif args.job == "hub":
        print("ready", flush=True)
        while time.monotonic() < end:
            time.sleep(0.05)
'''


def alive_modules_become(watch, expected, timeout):
    """Poll the watcher until its live modules equal ``expected``."""
    def check():
        watch.poll(time.monotonic())
        return watch.alive_modules() == expected
    wait_for(check, timeout)


def session_config(*argv):
    parser = ts.add_config_arguments(argparse.ArgumentParser())
    return ts.config_from_args(parser.parse_args(list(argv)))


@pytest.fixture
def hub():
    return ts.free_tcp_endpoint()


@pytest.fixture
def spawn():
    procs = []

    def start(*argv):
        proc = spawn_python(CHILD, argv, cwd=ROOT)
        procs.append(proc)
        try:
            assert read_line(proc, 20.0) == "ready"
        except (TimeoutError, EOFError):
            kill_group(proc)
            pytest.fail(f"child did not start: {proc.stderr.read()[-2000:]}")
        return proc

    yield start
    for proc in procs:
        kill_group(proc)
        proc.stdout.close()
        proc.stderr.close()


def test_valid_message_received_malformed_ones_rejected_and_counted(hub, spawn):
    with ts.open_session(session_config("--serve-hub", "--hub", hub)) as s:
        decoder = ts.Decoder("sea", ModuleFeedback, check_replay=False)
        with ts.Decoded(ts.latest_per_key_subscriber(s, keys.all_feedback("sea")), decoder) as feed:
            spawn("--job", "feedback", "--hub", hub)
            got = {}

            def all_seen():
                got.update(feed.take(time.monotonic()))
                reasons = {r for (_, r) in decoder.counter.counts}
                return got and {schema.MALFORMED, schema.KEY_MISMATCH, schema.NOT_FINITE,
                                schema.WRONG_ROBOT} <= reasons

            wait_for(all_seen, 15.0)
    assert set(got) == {keys.module_feedback("sea", 3)}
    msg = got[keys.module_feedback("sea", 3)]
    assert isinstance(msg, ModuleFeedback) and msg.index == 3 and msg.torque == -0.5
    by_key = decoder.counter.by_key()
    assert set(by_key) == {keys.module_feedback("sea", i) for i in (4, 5, 6, 7)}  # never the other robot's
    assert decoder.counter.counts[(keys.module_feedback("sea", 4), schema.MALFORMED)] >= 1


def test_ring_channel_gives_latest_value_not_a_backlog(hub, spawn):
    with ts.open_session(session_config("--serve-hub", "--hub", hub)) as s:
        with ts.Decoded(ts.latest_value_subscriber(s, keys.head_shape("sea")), ts.Decoder("sea", ShapeState)) as sub:
            spawn("--job", "shape", "--hub", hub)
            first = wait_for(lambda: sub.latest(time.monotonic()), 15.0)
            time.sleep(0.2)  # let ~100 messages go by; a FIFO would now hold them all
            second = wait_for(lambda: sub.latest(time.monotonic()), 5.0)
            third = wait_for(lambda: sub.latest(time.monotonic()), 5.0)
    assert second.seq - first.seq > 20  # skipped straight to the newest
    assert third.seq - second.seq < 20  # and then no backlog to work through
    assert sub.decoder.counter.total() == 0


def test_liveliness_token_seen_then_gone_after_sigkill(hub, spawn):
    with ts.open_session(session_config("--serve-hub", "--hub", hub)) as s:
        with LivelinessWatcher(s, "sea") as watch:
            proc = spawn("--job", "token", "--hub", hub)
            alive_modules_become(watch, (3,), 15.0)
            os.killpg(proc.pid, signal.SIGKILL)
            killed = time.monotonic()
            alive_modules_become(watch, (), 3.0)
            detected = time.monotonic() - killed
            gone = watch.presence("module", 3)
    assert not gone.alive and gone.since >= killed
    print(f"SIGKILL detected after {detected * 1e3:.1f} ms")
    assert detected < 1.0, f"SIGKILL seen after {detected:.3f} s"


def test_frozen_process_dropped_by_the_lease(hub, spawn):
    with ts.open_session(session_config("--serve-hub", "--hub", hub)) as s:
        with LivelinessWatcher(s, "sea", role="module") as watch:
            proc = spawn("--job", "token", "--hub", hub, "--lease-ms", "500")
            alive_modules_become(watch, (3,), 15.0)
            os.killpg(proc.pid, signal.SIGSTOP)
            frozen = time.monotonic()
            try:
                alive_modules_become(watch, (), 3.0)
                detected = time.monotonic() - frozen
            finally:
                os.killpg(proc.pid, signal.SIGCONT)
    print(f"SIGSTOP detected after {detected * 1e3:.1f} ms (lease 500 ms)")
    assert 0.2 < detected < 1.5, f"frozen peer dropped after {detected:.3f} s (lease 500 ms)"


def test_peers_link_directly_and_survive_the_hub(hub, spawn):
    hub_proc = spawn("--job", "hub", "--serve-hub", "--hub", hub)
    with ts.open_session(session_config("--hub", hub)) as s:
        with ts.Decoded(ts.latest_value_subscriber(s, keys.head_shape("sea")), ts.Decoder("sea", ShapeState)) as sub:
            spawn("--job", "shape", "--hub", hub)
            wait_for(lambda: sub.latest(time.monotonic()), 15.0)
            wait_for(lambda: len(s.info.peers_zid()) >= 2, 5.0)  # hub and publisher
            kill_group(hub_proc)
            wait_for(lambda: len(s.info.peers_zid()) == 1, 5.0)
            sub.latest(time.monotonic())
            after = wait_for(lambda: sub.latest(time.monotonic()), 3.0)
    assert isinstance(after, ShapeState)


def test_taken_listen_port_is_a_config_error(hub):
    with ts.open_session(session_config("--serve-hub", "--hub", hub)):
        with pytest.raises(ts.ConfigError, match="cannot open session"):
            with ts.open_session(session_config("--serve-hub", "--hub", hub)):
                pass
