"""Extreme values from a foreign session, and restarted senders, over real Zenoh on loopback.

A "world" child streams EncoderReading frames at 200 Hz and a "module" child module 4's
MotorCommand; the test process is the hub and runs the real receiving code of both ends
(a module's ``SimulatedHardware.accept`` behind the encoder Decoder, the world's MotorCommand
Decoder), fed by an ``Inbox`` like the processes'. An "attack" child, a session of its own,
publishes an EncoderReading with tick 2^64-1 and stamp 1e9 and a MotorCommand with seq
2^64-1, once with a random incarnation and once with the victim's own (copied from the
stream, as a replayed recording would have it). Each receiver must be back on its
legitimate sender within 0.5 s, and a restarted world (new incarnation, ticks and seq from
0) must be followed within 0.5 s of its first frame.
"""
import argparse
import os
import subprocess
import sys
import time

import pytest

from deploy.launching.graph import NODE_ENV
from modules.hardware import ENCODERS, SimulatedHardware, encoder_decoder
from transport import keys, rejections, session as ts
from transport.inbox import Inbox
from transport.messages import EncoderReading, MotorCommand, decode
from transport.testing import kill_group, read_line, wait_for

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
N = 6

CHILD = r'''
import argparse, time
import zenoh
from transport import keys, session as ts
from transport.messages import INCARNATION, EncoderReading, MotorCommand, decode, encode, new_incarnation

p = ts.add_config_arguments(argparse.ArgumentParser())
p.add_argument("--job", required=True)
p.add_argument("--modules", type=int, default=6)
args = p.parse_args()
robot, n = args.robot, args.modules
end = time.monotonic() + 40.0


def frame(inc, seq, tick, stamp):
    return EncoderReading(robot=robot, inc=inc, stamp=stamp, seq=seq, tick=tick, t=tick * 0.005, n_modules=n,
                          motor_angle=(0.1,) * n, output_angle=(0.1,) * n)


def command(inc, seq, stamp):
    return MotorCommand(robot=robot, inc=inc, index=4, stamp=stamp, seq=seq, tick=0, t=stamp, motor_angle=0.3,
                        mode="position")


with ts.open_session(ts.config_from_args(args)) as s:
    if args.job == "world":
        pub = ts.declare_control_publisher(s, keys.world_encoders(robot))
        print("ready", INCARNATION, flush=True)
        k = 0
        while time.monotonic() < end:
            k += 1
            pub.put(encode(frame(INCARNATION, k, k - 1, time.monotonic())))
            time.sleep(0.005)
    elif args.job == "module":
        pub = ts.declare_control_publisher(s, keys.module_command(robot, 4))
        print("ready", INCARNATION, flush=True)
        k = 0
        while time.monotonic() < end:
            k += 1
            pub.put(encode(command(INCARNATION, k, time.monotonic())))
            time.sleep(0.005)
    elif args.job == "attack":
        enc = ts.declare_control_publisher(s, keys.world_encoders(robot))
        cmd = ts.declare_control_publisher(s, keys.module_command(robot, 4))
        seen = {}
        subs = [s.declare_subscriber(keys.world_encoders(robot), zenoh.handlers.RingChannel(1)),
                s.declare_subscriber(keys.module_command(robot, 4), zenoh.handlers.RingChannel(1))]
        print("ready", flush=True)
        while len(seen) < 2 and time.monotonic() < end:  # the victims' incarnations, as a recording has them
            for cls, sub in zip((EncoderReading, MotorCommand), subs):
                sample = sub.try_recv()
                if sample is not None:
                    seen[cls] = decode(sample.payload.to_bytes(), cls).inc
            time.sleep(0.01)
        input()  # the test says when
        for inc in (new_incarnation(), seen[EncoderReading]):
            enc.put(encode(frame(inc, 2**64 - 1, 2**64 - 1, 1e9)))
        for inc in (new_incarnation(), seen[MotorCommand]):
            cmd.put(encode(command(inc, 2**64 - 1, 1e9)))
        print("sent", time.monotonic(), flush=True)
        while time.monotonic() < end:
            time.sleep(0.05)
'''


def session_config(*argv):
    parser = ts.add_config_arguments(argparse.ArgumentParser())
    return ts.config_from_args(parser.parse_args(list(argv)))


@pytest.fixture
def spawn():
    procs = []

    def start(*argv):
        env = {**NODE_ENV, **os.environ, "PYTHONUNBUFFERED": "1"}
        proc = subprocess.Popen([sys.executable, "-c", CHILD, *argv], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True, env=env, cwd=ROOT, start_new_session=True)
        procs.append(proc)
        try:
            line = read_line(proc, 20.0)
            assert line.startswith("ready"), line
        except (TimeoutError, EOFError):
            kill_group(proc)
            pytest.fail(f"child did not start: {proc.stderr.read()[-2000:]}")
        return proc, line

    yield start
    for proc in procs:
        kill_group(proc)


class Receivers:
    """The module's encoder path and the world's command path, with the times each followed whom."""

    def __init__(self, session):
        self.inbox = Inbox(session)
        self.hw = SimulatedHardware(session, self.inbox, "sea", 0, N, encoder_decoder("sea"))
        self.commands = ts.Decoder("sea", MotorCommand)
        self.inbox.subscribe(keys.all_commands("sea"), "command")
        self.frames: list[tuple[float, int, int, float]] = []  # (arrival, inc, tick, age) of accepted frames
        self.accepted_commands: list[tuple[float, int]] = []  # (arrival, inc)
        self.first_seen: dict[int, float] = {}  # world incarnation -> first arrival of a frame

    def pump(self, until: float) -> None:
        while time.monotonic() < until:
            d = self.inbox.get(0.01)
            if d is None:
                continue
            now = time.monotonic()
            if d.tag == ENCODERS:
                try:
                    inc = decode(d.raw.payload, EncoderReading).inc
                    self.first_seen.setdefault(inc, now)
                except Exception:  # noqa: BLE001
                    pass
                if self.hw.accept(d, now):
                    r = self.hw.peek()
                    self.frames.append((now, self.hw._ticks.inc, r.tick, now - r.fresh_at))
            else:
                msg = self.commands.decode(d.raw, now)
                if msg is not None:
                    self.accepted_commands.append((now, msg.inc))


def longest_gap(times, start, end):
    inside = [t for t in times if start <= t <= end]
    points = [start] + inside + [end]
    return max(b - a for a, b in zip(points, points[1:]))


def test_extreme_values_from_a_foreign_session_lock_nobody_out(spawn):
    hub = ts.free_tcp_endpoint()
    with ts.open_session(session_config("--serve-hub", "--hub", hub)) as s:
        rx = Receivers(s)
        _, world_line = spawn("--job", "world", "--hub", hub, "--modules", str(N))
        _, module_line = spawn("--job", "module", "--hub", hub)
        world_inc, module_inc = int(world_line.split()[1]), int(module_line.split()[1])
        attacker, _ = spawn("--job", "attack", "--hub", hub)
        rx.pump(time.monotonic() + 1.5)
        assert rx.frames and rx.accepted_commands
        attacker.stdin.write("go\n")
        attacker.stdin.flush()
        sent = float(read_line(attacker, 10.0).split()[1])
        rx.pump(time.monotonic() + 2.0)
        end = time.monotonic()

        legit_frames = [t for t, inc, tick, _ in rx.frames if inc == world_inc and tick < 2**32]
        legit_cmds = [t for t, inc in rx.accepted_commands if inc == module_inc]
        frame_gap = longest_gap(legit_frames, sent, end)
        cmd_gap = longest_gap(legit_cmds, sent, end)
        print(f"longest gap in the world's frames after the attack: {frame_gap * 1e3:.0f} ms; "
              f"in module 4's commands: {cmd_gap * 1e3:.0f} ms")
        assert frame_gap <= 0.5 and cmd_gap <= 0.5
        # a stamp of 1e9 did not make the real frames look late
        late = [age for t, inc, tick, age in rx.frames if t > sent + 0.5 and inc == world_inc]
        assert late and max(late) < 0.05, max(late)
        # the refusals were counted (and so shown in a status), not silent
        assert rx.commands.counter.counts[(keys.module_command("sea", 4), rejections.REPLAYED)] >= 1
        assert rx.hw.decoder.counter.by_reason().get(rejections.REPLAYED, 0) >= 1


def test_a_restarted_world_is_followed_within_half_a_second(spawn):
    hub = ts.free_tcp_endpoint()
    with ts.open_session(session_config("--serve-hub", "--hub", hub)) as s:
        rx = Receivers(s)
        world, line = spawn("--job", "world", "--hub", hub, "--modules", str(N))
        rx.pump(time.monotonic() + 1.0)
        assert rx.frames and rx.frames[-1][2] > 50
        kill_group(world)
        _, line2 = spawn("--job", "world", "--hub", hub, "--modules", str(N))
        new_inc = int(line2.split()[1])
        wait_for(lambda: (rx.pump(time.monotonic() + 0.05), new_inc in rx.first_seen)[1], 10.0)
        rx.pump(time.monotonic() + 1.0)
        first_accepted = next(t for t, inc, _, _ in rx.frames if inc == new_inc)
        delay = first_accepted - rx.first_seen[new_inc]
        print(f"restarted world followed {delay * 1e3:.0f} ms after its first frame")
        assert delay <= 0.5
        assert rx.hw.peek().tick < 1000  # ticks from 0 again


def test_source_info_is_not_set_on_an_ordinary_put():
    """Why keys are not bound to sessions: a plain put carries no SourceInfo to check."""
    import zenoh

    hub = ts.free_tcp_endpoint()
    with ts.open_session(session_config("--serve-hub", "--hub", hub)) as s:
        sub = s.declare_subscriber(keys.world_encoders("sea"), zenoh.handlers.RingChannel(1))
        pub = ts.declare_control_publisher(s, keys.world_encoders("sea"))
        pub.put(b"x")
        sample = wait_for(sub.try_recv, 5.0)
        assert sample.source_info is None
