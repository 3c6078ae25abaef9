"""`snake world ...`: PyBullet stands in for the robot; encoders out, motor commands in.

The trial loop is sim_world.trial.run_loop, the one `snake trial` runs; only the
command source differs:

- lockstep: publish tick k's EncoderReading (and ClockTick), wait for tick
  k's MotorCommand of every module whose token is present (``--input-timeout``
  for a module that answered last tick, 5 ms for one that did not; the
  encoders are re-sent every ``--resend`` s while waiting), apply them, step.
  Tick 0 waits until the head and every module hold a liveliness token.
- realtime: one tick per control period on the wall clock (late ticks made
  up back to back for up to ``CATCH_UP_S``, so physics keeps wall time), the newest
  command of each module. A position command made from encoders more than
  ``STALE_COMMAND_S`` old (its ``tick`` is the reading's) is refused and counted,
  as a motor driver refuses a stale setpoint; the largest |command| applied and
  the modes applied are recorded (the fault harness checks every joint stayed
  within its limits). ``--wait-for-all`` starts the clock only when every
  process holds its token, as lockstep does.
A module that stops sending keeps its motor at its last command, and a motor that
has had none yet holds its start angle, as a motor driver would. Progress goes to
stdout as one JSON object per line (the launcher's status line); the result is the
JSON `snake trial` writes.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np

from head_planner.core.joints import DEFAULT_MODULES
from sim_world.boards import DEFAULT_BOARD
from transport import keys
from transport.args import add_run_arguments, positive
from transport.inbox import Inbox
from transport.liveliness import LivelinessWatcher, declare_alive
from transport.messages import INCARNATION, JOINT_LIMIT, ClockTick, EncoderReading, MotorCommand, encode
from transport.rejections import RejectionCounter
from transport.runtime import FixedRate, StopFlag, exit_within, log_event, setup_logging
from transport.session import ConfigError, Decoder, add_config_arguments, config_from_args, \
    declare_control_publisher, open_session

PROGRESS_PERIOD = 0.5  # s of wall time between progress lines
STALE_COMMAND_S = 0.25  # realtime: a position command from encoders older than this is refused
CATCH_UP_S = 0.25  # realtime: the world makes up ticks this late back to back; later, it drops them
STALL_S = 0.05  # realtime: a tick this late is counted as a stall (a module's encoder timeout)


class WorldLink:
    """The world's side of the wire: encoder and clock publishers, the modules' commands, tokens."""

    def __init__(self, session, robot: str, n_modules: int, dt: float):
        self.robot, self.n, self.dt = robot, n_modules, dt
        self.counter = RejectionCounter()
        self.decoder = Decoder(robot, MotorCommand, counter=self.counter)
        self.inbox = Inbox(session)
        self.inbox.subscribe(keys.all_commands(robot), "command")
        self.watcher = LivelinessWatcher(session, robot)
        self.enc_pub = declare_control_publisher(session, keys.world_encoders(robot))
        self.clock_pub = declare_control_publisher(session, keys.world_clock(robot))
        self.seq = 0
        #: (tick, t, motor, output) of the last frame, for re-sending
        self.frame: tuple[int, float, tuple[float, ...], tuple[float, ...]] | None = None
        self.newest: dict[int, MotorCommand] = {}
        self.superseded = 0  # realtime: older samples of a key not decoded because a newer one was valid
        self.token = declare_alive(session, robot, "world", "world")

    def publish(self, tick: int, t: float, motor, output, now: float) -> None:
        self.frame = (tick, t, tuple(float(v) for v in motor), tuple(float(v) for v in output))
        self.resend(now)

    def resend(self, now: float) -> None:
        assert self.frame is not None, "re-sends follow a publish"
        tick, t, motor, output = self.frame
        self.seq += 1
        self.enc_pub.put(encode(EncoderReading(robot=self.robot, inc=INCARNATION, stamp=now, seq=self.seq, tick=tick, t=t,
                                               n_modules=self.n, motor_angle=motor, output_angle=output)))
        self.clock_pub.put(encode(ClockTick(robot=self.robot, inc=INCARNATION, stamp=now, seq=self.seq, tick=tick, t=t, dt=self.dt)))

    def collect(self, timeout: float, newest_only: bool = False) -> list[MotorCommand]:
        """The commands that came (waiting at most ``timeout`` s for the first).

        ``newest_only`` (realtime, where the newest command wins): per key, decode from the
        newest sample back to the first valid one and count the older ones as superseded,
        so a backlog after a stall or a flood costs one decode per key, not one per sample.
        """
        first = self.inbox.get(timeout)
        now = time.monotonic()
        self.watcher.poll(now)
        deliveries = ([first] if first is not None else []) + self.inbox.drain()
        if newest_only and len(deliveries) > 1:
            return self._newest_valid(deliveries, now)
        got = []
        for d in deliveries:
            msg = self.decoder.decode(d.raw, now)
            if msg is not None and msg.index < self.n:
                self.newest[msg.index] = msg
                got.append(msg)
        return got

    def _newest_valid(self, deliveries: list, now: float) -> list[MotorCommand]:
        by_key: dict[str, list] = {}
        for d in deliveries:
            by_key.setdefault(d.raw.key, []).append(d)
        got = []
        for samples in by_key.values():
            for k in range(len(samples) - 1, -1, -1):
                msg = self.decoder.decode(samples[k].raw, now)
                if msg is not None and msg.index < self.n:
                    self.newest[msg.index] = msg
                    got.append(msg)
                    self.superseded += k
                    break
        return got

    def present(self) -> tuple[set[int], bool]:
        """(modules holding a token, some head holds one)."""
        return set(self.watcher.alive_modules()) & set(range(self.n)), bool(self.watcher.alive("head"))

    def close(self) -> None:
        self.inbox.close()
        self.watcher.close()
        self.token.undeclare()


def apply(command: np.ndarray, msg: MotorCommand, output_angle: float) -> None:
    """A module's command into the world's command vector: position/hold track it, limp follows the
    joint (within the joint limit: a pushed joint can sit a little past it)."""
    if msg.mode == "limp":
        command[msg.index] = min(max(output_angle, -JOINT_LIMIT), JOINT_LIMIT)
    else:
        command[msg.index] = msg.motor_angle


def held_start_pose(command: np.ndarray | None, enc) -> np.ndarray:
    """The command vector; before any command, every motor holds where it stands, as a driver does.

    (Zeros would snap a body started in its wave toward straight, against its pegs.)
    """
    return np.array(enc.motor, dtype=float) if command is None else command


class LockstepSource:
    """Tick k's commands, waited for; see the module docstring."""

    def __init__(self, link: WorldLink, stop: StopFlag, input_timeout: float, resend: float):
        self.link, self.stop = link, stop
        self.input_timeout, self.resend = input_timeout, resend
        self.command: np.ndarray | None = None  # held_start_pose at tick 0
        self.missed: set[int] = set()
        self.waits: list[float] = []  # s from publishing tick k to the last command of tick k

    def __call__(self, tick: int, enc):
        link = self.link
        start = time.monotonic()
        link.publish(tick, enc.t, enc.motor, enc.output, start)
        got: dict[int, MotorCommand] = {}
        last_sent, timeout = start, 0.0
        while not self.stop:
            for msg in link.collect(timeout):
                if msg.tick == tick:
                    got[msg.index] = msg
            now = time.monotonic()
            alive, _ = link.present()
            waiting = [m for m in alive if m not in got]
            if not waiting:
                break
            budget = max(0.005 if m in self.missed else self.input_timeout for m in waiting)
            if now - start >= budget:
                break
            if now - last_sent >= self.resend:
                link.resend(now)
                last_sent = now
            timeout = min(0.1, max(0.0, min(last_sent + self.resend, start + budget) - now))
        if self.stop:
            return None
        self.waits.append(time.monotonic() - start)
        self.missed = {m for m in range(link.n) if m not in got}
        self.command = held_start_pose(self.command, enc)
        for msg in got.values():
            apply(self.command, msg, float(enc.output[msg.index]))
        return self.command


@dataclasses.dataclass
class StallMeter:
    """Episodes of ticks that started more than ``threshold`` s late. The motors keep their
    commands through a stall's made-up ticks in simulated time (sim_world/experiments/loop_delay.py)."""

    threshold: float = STALL_S
    count: int = 0
    longest: float = 0.0  # s, the most any tick started late
    _late: float = 0.0

    def see(self, late: float) -> None:
        if late > self.threshold >= self._late:
            self.count += 1
        self.longest, self._late = max(self.longest, late), late


class RealtimeSource:
    """One tick per control period on the wall clock; the newest command of each module."""

    def __init__(self, link: WorldLink, stop: StopFlag, dt: float, log=None):
        self.link, self.stop, self.log = link, stop, log
        # physics time keeps up with the wall clock: late ticks are made up (up to CATCH_UP_S)
        self.clock = FixedRate(dt, catch_up=CATCH_UP_S)
        self.stale_ticks = max(1, int(round(STALE_COMMAND_S / dt)))
        self.command: np.ndarray | None = None  # held_start_pose at tick 0
        self.applied: dict[int, MotorCommand] = {}  # module -> the command in force
        self.waits: list[float] = []
        self.ages: list[float] = []  # s, age of the newest command of module 0 at each tick
        self.stale: dict[int, int] = {}  # module -> position commands refused as stale
        self._stale_logged: dict[int, float] = {}  # module -> when its last stale_command event went out
        self.max_abs_command = 0.0  # rad, largest |command| applied
        self.modes: dict[str, int] = {}  # commands applied, by mode
        self.stalls = StallMeter()

    def __call__(self, tick: int, enc):
        self.stalls.see(self.clock.wait(self.stop))
        if self.stop:
            return None
        now = time.monotonic()
        self.link.publish(tick, enc.t, enc.motor, enc.output, now)
        for msg in self.link.collect(0.0, newest_only=True):
            if msg.mode == "position" and tick - msg.tick > self.stale_ticks:
                self.stale[msg.index] = self.stale.get(msg.index, 0) + 1
                if self.log is not None and now - self._stale_logged.get(msg.index, -1e9) > 0.5:
                    self._stale_logged[msg.index] = now  # at most one line per module per 0.5 s
                    log_event(self.log, "stale_command", now, index=msg.index, lag_ticks=tick - msg.tick,
                              refused=self.stale[msg.index])
                continue
            self.applied[msg.index] = msg
            self.modes[msg.mode] = self.modes.get(msg.mode, 0) + 1
        self.command = held_start_pose(self.command, enc)
        for msg in self.applied.values():
            apply(self.command, msg, float(enc.output[msg.index]))
            self.max_abs_command = max(self.max_abs_command, abs(float(self.command[msg.index])))
        if self.link.newest:
            self.ages.append(now - min(m.stamp for m in self.link.newest.values()))
        return self.command


def wait_for_everyone(link: WorldLink, stop: StopFlag, timeout: float, log) -> bool:
    """Before tick 0: every module's token and a head's."""
    deadline = time.monotonic() + timeout
    while not stop and time.monotonic() < deadline:
        link.collect(0.05)
        modules, head = link.present()
        if head and len(modules) == link.n:
            return True
    modules, head = link.present()
    log.error("start-up: %d of %d modules and %s after %.0f s", len(modules), link.n,
              "the head" if head else "no head", timeout)
    return False


class Progress:
    """One JSON line per PROGRESS_PERIOD: sim time, displacement, fan-in wait, rejections."""

    def __init__(self, source, link: WorldLink, duration: float):
        self.source, self.link, self.duration = source, link, duration
        self.start_xy = None
        self.wall0 = time.monotonic()
        self.next = self.wall0

    def __call__(self, world, tick: int, markers: np.ndarray) -> None:
        now = time.monotonic()
        xy = markers.mean(axis=0)
        if self.start_xy is None:
            self.start_xy = xy
        if now < self.next:
            return
        self.next = now + PROGRESS_PERIOD
        waits = self.source.waits[-200:]
        modules, head = self.link.present()
        line = {"progress": {
            "t": world.t, "duration": self.duration, "tick": tick, "wall": now - self.wall0,
            "displacement_m": float(np.hypot(*(xy - self.start_xy))),
            "wait_ms_p50": 1e3 * float(np.median(waits)) if waits else None,
            "wait_ms_max": 1e3 * float(np.max(waits)) if waits else None,
            "modules_alive": len(modules), "head_alive": head,
            "rejected": self.link.counter.total(),
        }}
        self.source.waits[:] = waits
        print(json.dumps(line), flush=True)


def trial_config(args):
    """The TrialConfig of these flags: the same fields `snake trial` sets, so the numbers agree."""
    from sim_world.trial import trial_config as config_for

    return config_for(args.seed, args.pegs, args.spacing, args.modules, getattr(args, "board", DEFAULT_BOARD),
                      controller=args.controller,
                      duration=args.duration, overrides=args.overrides, control_dt=1.0 / args.rate,
                      stop_on_escape=not args.no_stop_on_escape)


def parser() -> argparse.ArgumentParser:
    from sim_world.boards import BOARD_NAMES
    from sim_world.cli import seed_arg
    from sim_world.pegs import PEG_KINDS

    ap = argparse.ArgumentParser(prog="snake world", description="PyBullet world: encoders out, commands in.")
    add_run_arguments(ap, DEFAULT_MODULES)
    ap.add_argument("--seed", type=seed_arg, default=0, help="trial seed: pegs and initial conditions")
    ap.add_argument("--board", choices=BOARD_NAMES, default=DEFAULT_BOARD, help="named peg board (sim_world.boards)")
    ap.add_argument("--pegs", choices=PEG_KINDS, default=None, help="peg kind, overriding the board's")
    ap.add_argument("--spacing", type=positive, default=None, help="peg spacing, m, overriding the board's")
    ap.add_argument("--duration", type=positive, default=120.0, help="time limit, s of simulated time")
    ap.add_argument("--no-stop-on-escape", action="store_true", help="run the whole duration")
    ap.add_argument("--startup-timeout", type=positive, default=60.0,
                    help="lockstep: wait this long (s) for every process's token before tick 0")
    ap.add_argument("--wait-for-all", action="store_true",
                    help="realtime: start the clock when every process holds its token (as lockstep does)")
    ap.add_argument("--json", type=Path, default=None, help="write the trial result here (as `snake trial`)")
    ap.add_argument("--plot", type=Path, default=None, help="write a top-view PNG here")
    add_config_arguments(ap, mode_flag="--zenoh-mode")
    return ap


def main(argv: list[str] | None = None) -> int:
    from head_planner.core.presets import controller_params
    from head_planner.process import broadcast_ranges
    from sim_world.trial import initial_conditions, run_loop

    args = parser().parse_args(argv)
    try:
        from transport.messages import MAX_MODULES
        if not 2 <= args.modules <= MAX_MODULES:
            raise ValueError(f"--modules must be 2..{MAX_MODULES}, got {args.modules}")
        config = trial_config(args)
        omega_t = controller_params(args.controller, args.overrides, ranges=broadcast_ranges()).wave.omega_t
        conf = config_from_args(args)
    except (ValueError, ConfigError) as err:
        print(f"snake world: error: {err}", file=sys.stderr)
        return 2
    log = setup_logging("world", args.verbose)
    stop = StopFlag().install()
    init = initial_conditions(config)
    source: LockstepSource | RealtimeSource
    with open_session(conf) as session:
        link = WorldLink(session, args.robot, config.robot.n_modules, config.control_dt)
        try:
            if args.mode == "lockstep":
                if not wait_for_everyone(link, stop, args.startup_timeout, log):
                    return 1
                source = LockstepSource(link, stop, args.input_timeout, args.resend)
            else:
                if args.wait_for_all and not wait_for_everyone(link, stop, args.startup_timeout, log):
                    return 1
                source = RealtimeSource(link, stop, config.control_dt, log)
            log.info("up: robot %s, seed %d, %s, %s, %d modules, %.0f s", args.robot, args.seed,
                     args.controller, args.mode, config.robot.n_modules, config.duration)
            wall0 = time.perf_counter()
            log_event(log, "first_tick", mode=args.mode, seed=args.seed)
            result = run_loop(config, init, source, omega_t, wall0=wall0, on_tick=Progress(source, link, config.duration))
        finally:
            link.close()
        # logged before the session's close, which can take a while (as the head and the modules do)
        out = result.to_json()  # the keys of `snake trial`, plus one of our own
        out["distributed"] = {"mode": args.mode, "rejected": dict(link.counter.by_reason()),
                              "stopped": bool(stop)}
        if isinstance(source, RealtimeSource):
            out["distributed"].update(missed_ticks=source.clock.missed, stale_commands=source.stale,
                                      max_abs_command=source.max_abs_command, modes_applied=source.modes,
                                      superseded=link.superseded, stalls=source.stalls.count,
                                      longest_stall_s=source.stalls.longest)
        log_event(log, "stopped", rejected=out["distributed"]["rejected"],
                  **{k: out["distributed"][k]
                     for k in ("missed_ticks", "stale_commands", "max_abs_command", "superseded", "stalls",
                               "longest_stall_s")
                     if k in out["distributed"]})
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(out, indent=1))
    if args.plot is not None:
        from sim_world.plot import plot_trial

        args.plot.parent.mkdir(parents=True, exist_ok=True)
        plot_trial(result, args.plot)
    print(json.dumps({"result": {k: out[k] for k in ("cycles_per_meter", "distance_m", "escaped", "sim_time_s",
                                                     "wall_time_s")}}), flush=True)
    log.info("done: %.3f cycles/m, %.3f m, %s, %.1f s sim in %.1f s wall%s", result.cycles_per_meter,
             result.distance_m, "escaped" if result.escaped else "not escaped", result.sim_time_s,
             result.wall_time_s, " (stopped)" if stop else "")
    code = 130 if stop and stop.signal else 0
    exit_within(log, code)  # the result is out: an exit that hangs must not hold the launcher
    return code


if __name__ == "__main__":
    sys.exit(main())
