"""The control loop written directly on zenoh-python: the baseline `snake bench loop` runs beside ours.

`python -m deploy.loopbench.baseline {head|module|world} --hub EP --rate HZ --modules N [--index I]`,
with ``$SNAKE_BENCH_PROBE`` naming the record to write at exit (deploy.loopbench.probe's format).

Same process topology and message flow as our realtime system, nothing of our
layer (no schema, no Decoder, no Inbox, no policy, no liveliness):

- world: the same PyBullet trial loop (sim_world.trial.run_loop, so the machine
  carries the same physics load), one tick per period on the wall clock;
  publishes a msgpack encoder frame per tick, applies each module's newest
  command. Prints one JSON line once every module's command has arrived.
- head: publishes a msgpack shape state (the fields and size of our
  ShapeState with 4 windows) per tick on a fixed-rate loop; records the
  feedback it receives.
- module i: replies from its subscription callbacks: a command to each
  encoder frame (a pitch module, odd i, at most every ``PITCH_COMMAND_PERIOD``,
  as ours), and (active, even i) a feedback carrying ``shape_seq`` to
  each shape state. This is the naive event-driven loop of ZENOH.md.

Publishers are express, REAL_TIME, congestion DROP (as our control class).
Sessions: peer mode, loopback endpoints named, multicast scouting off, lease
1 s (as ours). Keys live under ``bench/<robot>/`` (never our robots' keys).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import signal
import sys
import threading
import time

import msgpack
import zenoh

from deploy.loopbench.probe import ENV, Recorder
from modules.policy import PITCH_COMMAND_PERIOD

WINDOWS = 4


def plain_config(hub: str, serve: bool, mode: str = "peer", path: str | None = None) -> zenoh.Config:
    conf = zenoh.Config.from_file(path) if path else zenoh.Config()
    conf.insert_json5("mode", json.dumps(mode))
    conf.insert_json5("scouting/multicast/enabled", "false")
    if serve or mode != "client":
        conf.insert_json5("listen/endpoints", json.dumps([hub] if serve else ["tcp/127.0.0.1:0"]))
    conf.insert_json5("connect/endpoints", json.dumps([] if serve else [hub]))
    conf.insert_json5("transport/link/tx/lease", "1000")
    return conf


def prefix(robot: str) -> str:
    return f"bench/{robot}"


def publisher(session, key: str):
    return session.declare_publisher(key, express=True, priority=zenoh.Priority.REAL_TIME,
                                     congestion_control=zenoh.CongestionControl.DROP)


class Stop:
    def __init__(self):
        self.event = threading.Event()
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, lambda *_: self.event.set())

    def __bool__(self):
        return self.event.is_set()


class Clock:
    """Fixed rate on time.monotonic; a late tick is skipped, not made up (counted)."""

    def __init__(self, period: float):
        self.period, self.missed, self.ticks = period, 0, 0
        self.next: float | None = None  # the next tick's time (set by the first wait)

    def wait(self, stop: Stop) -> float:
        now = time.monotonic()
        due = now if self.next is None else self.next
        while now < due and not stop:
            time.sleep(min(due - now, 0.1))
            now = time.monotonic()
        skipped = int((now - due) // self.period)
        self.missed += skipped
        self.ticks += 1
        self.next = due + (skipped + 1) * self.period
        return now


def shape_payload(seq: int, t: float, stamp: float, robot: str) -> bytes:
    w = WINDOWS
    return msgpack.packb({
        "_msg": "ShapeState", "_v": 1, "robot": robot, "sender": "head", "epoch": 1, "stamp": stamp, "seq": seq,
        "tick": 0, "t": t, "basis": "halfwave", "steepness": 40.0, "gaussian_width": 0.5,
        "temporal_phase": 2.513 * t, "phase_rate": 2.513, "phase_deviation": 0.0, "phase_deviation_rate": 0.0,
        "offset": 0.0, "offset_rate": 0.0, "first_index": -2,
        "edges": [-0.2 + 0.33 * j for j in range(w + 1)], "omega_s": [3 * math.pi] * w,
        "amplitude": [math.pi / 4] * w, "omega_s_rate": [0.0] * w, "amplitude_rate": [0.0] * w,
        "cpg_offset": 0.0, "cpg_offset_rate": 0.0, "mean_signed_torque": 0.0})


def run_head(args, session, rec: Recorder, stop: Stop) -> None:
    p = prefix(args.robot)
    pub = publisher(session, f"{p}/head/shape")
    rx, clock = rec.rx, time.monotonic

    def on_feedback(sample):
        rx.append((clock(), str(sample.key_expr), sample.payload.to_bytes()))

    sub = session.declare_subscriber(f"{p}/module/*/feedback", on_feedback)
    tick = Clock(1.0 / args.rate)
    seq, t0 = 0, time.monotonic()
    while not stop:
        now = tick.wait(stop)
        if stop:
            break
        seq += 1
        payload = shape_payload(seq, now - t0, now, args.robot)
        a = time.monotonic()
        pub.put(payload)
        b = time.monotonic()
        rec.tx.append((b, f"{p}/head/shape", payload, b - a))
    rec.extra.update(missed_ticks=tick.missed, ticks=tick.ticks)
    sub.undeclare()


def run_module(args, session, rec: Recorder, stop: Stop) -> None:
    p, i = prefix(args.robot), args.index
    active = i % 2 == 0
    s = (i + 0.5) / args.modules
    cmd_pub = publisher(session, f"{p}/module/{i}/command")
    fb_pub = publisher(session, f"{p}/module/{i}/feedback")
    state = {"seq": 0, "fb_seq": 0, "shape": None, "motor": 0.0, "output": 0.0, "sent": -math.inf}

    def on_encoders(sample):
        m = msgpack.unpackb(sample.payload.to_bytes())
        state["motor"], state["output"] = m["motor_angle"][i], m["output_angle"][i]
        shape = state["shape"]
        angle = 0.0
        if active and shape is not None:
            age = time.monotonic() - shape["stamp"]
            angle = shape["amplitude"][0] * math.sin(shape["omega_s"][0] * s - shape["temporal_phase"]
                                                     - shape["phase_rate"] * age)
        now = time.monotonic()
        if not active and now - state["sent"] < PITCH_COMMAND_PERIOD:
            return  # a straight joint repeats its unchanged command at PITCH_COMMAND_PERIOD, as ours
        state["sent"] = now
        state["seq"] += 1
        cmd_pub.put(msgpack.packb({"_msg": "MotorCommand", "_v": 1, "robot": args.robot, "index": i,
                                   "stamp": now, "seq": state["seq"], "tick": m["tick"], "t": m["t"],
                                   "motor_angle": max(-1.5, min(1.5, angle)), "mode": "position"}))

    def on_shape(sample):
        m = msgpack.unpackb(sample.payload.to_bytes())
        state["shape"] = m
        state["fb_seq"] += 1
        torque = 2.0 * (state["motor"] - state["output"])
        fb_pub.put(msgpack.packb({"_msg": "ModuleFeedback", "_v": 1, "robot": args.robot, "index": i,
                                  "stamp": time.monotonic(), "seq": state["fb_seq"], "tick": 0, "t": m["t"],
                                  "output_angle": state["output"], "motor_angle": state["motor"],
                                  "torque": torque, "setpoint": 0.0, "status": "ok", "shape_seq": m["seq"],
                                  "shape_epoch": 1, "loop_rate_hz": args.rate}))

    subs = [session.declare_subscriber(f"{p}/world/encoders", on_encoders)]
    if active:
        subs.append(session.declare_subscriber(f"{p}/head/shape", on_shape))
    while not stop:
        stop.event.wait(0.1)
    for sub in subs:
        sub.undeclare()


def run_world(args, session, rec: Recorder, stop: Stop) -> None:
    import numpy as np

    from head_planner.controller import controller_params
    from sim_world.params import RobotParams
    from sim_world.pegs import PegParams
    from sim_world.trial import TrialConfig, initial_conditions, run_loop

    p, n = prefix(args.robot), args.modules
    robot = RobotParams() if n == RobotParams().n_modules else RobotParams(n_modules=n)
    config = TrialConfig(controller=args.controller, seed=args.seed, duration=args.duration,
                         pegs=PegParams(kind=args.pegs), control_dt=1.0 / args.rate, robot=robot, stop_on_escape=False)
    init = initial_conditions(config)
    pub = publisher(session, f"{p}/world/encoders")
    newest: dict[int, float] = {}
    rx, clock = rec.rx, time.monotonic

    def on_command(sample):
        raw = sample.payload.to_bytes()
        rx.append((clock(), str(sample.key_expr), raw))
        m = msgpack.unpackb(raw)
        newest[m["index"]] = m["motor_angle"]

    sub = session.declare_subscriber(f"{p}/module/*/command", on_command)
    tick = Clock(config.control_dt)
    command = np.zeros(n)
    announced = [False]

    def source(k, enc):
        now = tick.wait(stop)
        if stop:
            return None
        payload = msgpack.packb({"_msg": "EncoderReading", "_v": 1, "robot": args.robot, "stamp": now, "seq": k + 1,
                                 "tick": k, "t": enc.t, "n_modules": n,
                                 "motor_angle": [float(v) for v in enc.motor],
                                 "output_angle": [float(v) for v in enc.output]})
        a = time.monotonic()
        pub.put(payload)
        b = time.monotonic()
        rec.tx.append((b, f"{p}/world/encoders", payload, b - a))
        for i, angle in list(newest.items()):
            command[i] = angle
        if not announced[0] and len(newest) == n:
            announced[0] = True
            print(json.dumps({"progress": {"t": enc.t, "tick": k, "all_commands": True}}), flush=True)
        return command

    omega_t = controller_params(args.controller, None).wave.omega_t
    run_loop(config, init, source, omega_t)
    rec.extra.update(missed_ticks=tick.missed, ticks=tick.ticks)
    sub.undeclare()


ROLES = {"head": run_head, "module": run_module, "world": run_world}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m deploy.loopbench.baseline", description=__doc__.splitlines()[0])
    ap.add_argument("role", choices=sorted(ROLES))
    ap.add_argument("--hub", required=True, help="endpoint to connect to (tcp/127.0.0.1:PORT)")
    ap.add_argument("--rate", type=float, default=200.0)
    ap.add_argument("--modules", type=int, default=18)
    ap.add_argument("--index", type=int, default=0)
    ap.add_argument("--robot", default="sea")
    ap.add_argument("--controller", default="amp-wave-phase")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--pegs", default="irregular", help="world: peg field kind")
    ap.add_argument("--duration", type=float, default=600.0, help="world: s of simulated time at most")
    ap.add_argument("--config", default=None, help="a Zenoh JSON5 file to start from")
    ap.add_argument("--zenoh-mode", choices=("peer", "client"), default="peer")
    args = ap.parse_args(argv)
    if not args.hub.startswith("tcp/127.0.0.1:"):
        print("bench_baseline: --hub must be a loopback tcp endpoint", file=sys.stderr)
        return 2
    stop = Stop()
    rec = Recorder()
    try:
        with zenoh.open(plain_config(args.hub, serve=False, mode=args.zenoh_mode, path=args.config)) as session:
            ROLES[args.role](args, session, rec, stop)
    finally:
        path = os.environ.get(ENV)
        if path:
            rec.dump(path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
