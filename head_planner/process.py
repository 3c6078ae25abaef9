"""`snake head ...`: the head process. Feedback in, the controller's head step, ShapeState out.

The math is the controller core's (head_planner.head.head_step, cpg.central_feedback_step);
this file only decides when to run it and with which torques:

- lockstep: the broadcast for tick k+1 is made from the feedback of tick k
  of every live active module (a module whose token is gone is not waited
  for; one that stays silent past ``--input-timeout`` is left out, NaN, and
  then waited for only briefly until it answers again). Tick 0's broadcast is
  the initial state, at the time of the world's first ClockTick. While
  waiting, the last broadcast is re-sent every ``--resend`` s.
- realtime: a fixed-rate loop, the newest feedback of each module if it is
  younger than ``--feedback-timeout``, else NaN (no shape force).

HeadStatus goes out at about 10 Hz (alive modules, degraded, windows, rejections).
"""
from __future__ import annotations

import argparse
import logging
import sys
import time
from dataclasses import dataclass

import numpy as np

from deploy.args import add_run_arguments, positive
from head_planner import wire
from head_planner.body import active_joint_arc_lengths, active_joint_indices
from head_planner.controller import controller_params
from head_planner.cpg import CentralFeedback, central_feedback_step, nominal_offset, uniform_spacing
from head_planner.head import head_step
from head_planner.params import CPGParams, ShapeParams
from head_planner.shape_state import ShapeState, initial_shape_state
from head_planner.windows import windows_on_body
from transport import keys, messages
from transport.inbox import Inbox
from transport.liveliness import LivelinessWatcher, declare_alive
from transport.messages import ClockTick, HeadStatus, ModuleFeedback
from transport.rejections import RejectionCounter
from transport.runtime import FixedRate, StopFlag, setup_logging
from transport.schema import encode
from transport.session import ConfigError, Decoder, add_config_arguments, config_from_args, \
    declare_control_publisher, declare_status_publisher, open_session

FEEDBACK, CLOCK = "feedback", "clock"
STATUS_PERIOD = 0.1  # s


# -- pure head logic ----------------------------------------------------------------
@dataclass(frozen=True)
class HeadSpec:
    controller: str
    params: ShapeParams | CPGParams
    n_modules: int
    joint_s: np.ndarray  # arc lengths of the active joints
    active: tuple[int, ...]  # their module indices
    dt: float

    @property
    def is_cpg(self) -> bool:
        return isinstance(self.params, CPGParams)


def make_head_spec(controller: str, n_modules: int, overrides: dict | None, initial_phase: float,
                   rate: float) -> HeadSpec:
    """Raises ValueError for a controller, override or robot size that cannot be."""
    if not 2 <= n_modules <= messages.MAX_MODULES:
        raise ValueError(f"--modules must be 2..{messages.MAX_MODULES}, got {n_modules}")
    params = controller_params(controller, overrides, initial_phase)
    return HeadSpec(controller, params, n_modules, active_joint_arc_lengths(n_modules),
                    tuple(int(i) for i in active_joint_indices(n_modules)), 1.0 / rate)


@dataclass(frozen=True)
class HeadState:
    """What the head broadcasts next: the shape state, or the CPG's central feedback at time t."""

    t: float
    shape: ShapeState | None = None
    central: CentralFeedback | None = None


def cpg_eps0(spec: HeadSpec) -> float:
    return nominal_offset(spec.params, uniform_spacing(spec.joint_s))


def initial_state(spec: HeadSpec, t0: float) -> HeadState:
    """The broadcast of the first tick, as the in-process controller starts."""
    if spec.is_cpg:
        return HeadState(t0, central=CentralFeedback(cpg_eps0(spec), 0.0, 0.0))
    return HeadState(t0, shape=initial_shape_state(spec.params, spec.joint_s, t0))


def step(spec: HeadSpec, state: HeadState, torques: np.ndarray, angles: np.ndarray, t: float, dt: float) -> HeadState:
    """The broadcast for t + dt from the feedback of time t (NaN torque: a missing module)."""
    if spec.is_cpg:
        central = central_feedback_step(state.central, spec.params, cpg_eps0(spec), torques, angles, dt)
        return HeadState(t + dt, central=central)
    return HeadState(t + dt, shape=head_step(state.shape, spec.params, spec.joint_s, torques, t + dt, dt))


def to_message(state: HeadState, robot: str, sender: str, epoch: int, seq: int, stamp: float,
               tick: int) -> messages.ShapeState:
    if state.central is not None:
        return wire.cpg_message(state.central, state.t, robot, sender, epoch, seq, stamp, tick)
    return wire.shape_message(state.shape, robot, sender, epoch, seq, stamp, tick)


def joint_inputs(spec: HeadSpec, feedback: dict[int, ModuleFeedback]) -> tuple[np.ndarray, np.ndarray]:
    """Torques and angles of the active joints, NaN where a module's feedback is missing."""
    torques = np.full(len(spec.active), np.nan)
    angles = np.full(len(spec.active), np.nan)
    for j, m in enumerate(spec.active):
        fb = feedback.get(m)
        if fb is not None:
            torques[j], angles[j] = fb.torque, fb.output_angle
    return torques, angles


def n_windows(state: HeadState) -> int:
    return int(windows_on_body(state.shape.edges)) if state.shape is not None else 0


# -- the process ----------------------------------------------------------------------
class HeadProcess:
    def __init__(self, session, spec: HeadSpec, args, log: logging.Logger):
        self.spec, self.args, self.log = spec, args, log
        self.robot, self.sender, self.epoch = args.robot, args.id, args.epoch
        self.counter = RejectionCounter()
        self.inbox = Inbox(session)
        # Only the active joints' feedback (each received message costs ~0.2 ms of CPU here);
        # pitch modules are known alive by their tokens. The clock only until the first tick.
        for m in spec.active:
            self.inbox.subscribe(keys.module_feedback(self.robot, m), FEEDBACK)
        self.inbox.subscribe(keys.world_clock(self.robot), CLOCK)
        self.feedback_decoder = Decoder(self.robot, ModuleFeedback, counter=self.counter)
        self.clock_decoder = Decoder(self.robot, ClockTick, counter=self.counter)
        self.watcher = LivelinessWatcher(session, self.robot, "module")
        self.shape_pub = declare_control_publisher(session, keys.head_shape(self.robot))
        self.status_pub = declare_status_publisher(session, keys.head_status(self.robot))
        self.seq = {"shape": 0, "status": 0}
        self.last_feedback: dict[int, tuple[ModuleFeedback, float]] = {}  # index -> (msg, arrival)
        self.clock: ClockTick | None = None
        self.state: HeadState | None = None
        self.last_broadcast: messages.ShapeState | None = None
        self.next_status = 0.0
        self.token = declare_alive(session, self.robot, "head", self.sender)

    def collect(self, timeout: float) -> list[ModuleFeedback]:
        """Wait up to ``timeout`` s for input, then decode all that waits; returns the new feedback."""
        first = self.inbox.get(timeout)
        now = time.monotonic()
        self.watcher.poll(now)
        got = []
        for d in ([first] if first is not None else []) + self.inbox.drain():
            if d.tag == CLOCK:
                msg = self.clock_decoder.decode(d.raw, now)
                if msg is not None and (self.clock is None or msg.tick >= self.clock.tick):
                    self.clock = msg
                continue
            msg = self.feedback_decoder.decode(d.raw, now)
            if msg is not None and msg.index < self.spec.n_modules:
                self.last_feedback[msg.index] = (msg, now)
                got.append(msg)
        return got

    def broadcast(self, tick: int, now: float) -> None:
        self.seq["shape"] += 1
        self.last_broadcast = to_message(self.state, self.robot, self.sender, self.epoch, self.seq["shape"],
                                         now, tick)
        self.shape_pub.put(encode(self.last_broadcast))

    def resend(self, now: float) -> None:
        if self.last_broadcast is not None:
            self.seq["shape"] += 1
            msg = self.last_broadcast
            self.last_broadcast = messages.ShapeState(**{**msg.__dict__, "seq": self.seq["shape"], "stamp": now})
            self.shape_pub.put(encode(self.last_broadcast))

    def gone(self) -> frozenset[int]:
        """Modules whose token was seen and is gone now."""
        return frozenset(int(p.ident) for p in self.watcher.table.values() if not p.alive)

    def status(self, now: float, fresh_within: float) -> None:
        if now < self.next_status or self.state is None:
            return
        self.next_status = now + STATUS_PERIOD
        live = set(self.watcher.alive_modules())
        active = set(self.spec.active)
        alive = tuple(sorted(i for i in live if i < self.spec.n_modules and (
            i not in active or (i in self.last_feedback and now - self.last_feedback[i][1] <= fresh_within))))
        rejected = dict(self.counter.by_reason())
        if self.inbox.overflow:
            rejected["overflow"] = self.inbox.overflow
        self.seq["status"] += 1
        self.status_pub.put(encode(HeadStatus(
            robot=self.robot, sender=self.sender, epoch=self.epoch, active=True, stamp=now,
            seq=self.seq["status"], t=self.state.t, alive=alive, degraded=len(alive) < self.spec.n_modules,
            n_windows=n_windows(self.state), rejected=rejected)))

    def close(self) -> None:
        self.inbox.close()
        self.watcher.close()
        self.token.undeclare()


def run_lockstep(h: HeadProcess, stop: StopFlag) -> None:
    """Broadcast tick k+1 once tick k's feedback is in from every live active module (or its wait ran out)."""
    spec, args = h.spec, h.args
    while not stop and h.clock is None:  # the world's first tick sets the time of the initial state
        h.collect(0.1)
    if stop:
        return
    h.inbox.unsubscribe(CLOCK)
    k = h.clock.tick
    now = time.monotonic()
    h.state = initial_state(spec, h.clock.t)
    h.broadcast(k, now)
    h.log.info("initial state at t=%.3f s, tick %d", h.clock.t, k)
    missed: set[int] = set()
    got: dict[int, ModuleFeedback] = {}
    started, last_sent = now, now
    timeout = 0.0
    while not stop:
        for fb in h.collect(timeout):
            if fb.tick == k:
                got[fb.index] = fb
        now = time.monotonic()
        expected = [m for m in spec.active if m not in h.gone()]
        waiting = [m for m in expected if m not in got]
        budget = max((0.005 if m in missed else args.input_timeout) for m in waiting) if waiting else 0.0
        if waiting and now - started < budget:
            if now - last_sent >= args.resend:
                h.resend(now)
                last_sent = now
            h.status(now, max(1.0, args.input_timeout))
            timeout = min(0.1, max(0.0, min(last_sent + args.resend, started + budget) - now))
            continue
        missed = set(waiting)
        if waiting:
            h.log.debug("tick %d without feedback of %s", k, waiting)
        torques, angles = joint_inputs(spec, got)
        t = next(iter(got.values())).t if got else h.state.t
        h.state = step(spec, h.state, torques, angles, t, spec.dt)
        k += 1
        now = time.monotonic()
        h.broadcast(k, now)
        got = {i: fb for i, fb in got.items() if fb.tick == k}
        started = last_sent = now
        h.status(now, max(1.0, args.input_timeout))
        timeout = 0.0


def run_realtime(h: HeadProcess, stop: StopFlag) -> None:
    """Fixed rate; the newest fresh feedback of each module, NaN for the rest."""
    spec, args = h.spec, h.args
    clock = FixedRate(spec.dt)
    h.state = initial_state(spec, 0.0)
    while not stop:
        clock.wait(stop)
        if stop:
            break
        now = time.monotonic()
        if h.last_broadcast is not None:
            h.collect(0.0)
            gone = h.gone()
            fresh = {i: fb for i, (fb, at) in h.last_feedback.items()
                     if now - at <= args.feedback_timeout and i not in gone}
            torques, angles = joint_inputs(spec, fresh)
            h.state = step(spec, h.state, torques, angles, h.state.t, spec.dt)
        h.broadcast(0, now)
        h.status(now, args.feedback_timeout)


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="snake head", description="The head: module feedback -> shape state broadcast.")
    add_run_arguments(ap)
    ap.add_argument("--epoch", type=int, default=1, help="head epoch; modules obey the highest they have seen")
    ap.add_argument("--id", default="head", help="this head's process id (liveliness, ShapeState.sender)")
    ap.add_argument("--feedback-timeout", type=positive, default=0.05,
                    help="realtime: feedback older than this (s) leaves the shape force")
    add_config_arguments(ap, mode_flag="--zenoh-mode")
    return ap


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    try:
        if not 0 <= args.epoch < 2**64:
            raise ValueError(f"--epoch must be 0..2^64-1, got {args.epoch}")
        keys.alive(args.robot, "head", args.id)
        spec = make_head_spec(args.controller, args.modules, args.overrides, args.initial_phase, args.rate)
        conf = config_from_args(args)
    except (ValueError, ConfigError, keys.BadKey) as err:
        print(f"snake head: error: {err}", file=sys.stderr)
        return 2
    log = setup_logging("head", args.verbose)
    stop = StopFlag().install()
    try:
        with open_session(conf) as session:
            h = HeadProcess(session, spec, args, log)
            log.info("up: robot %s, %s, %s at %.0f Hz, epoch %d", args.robot, args.controller, args.mode,
                     args.rate, args.epoch)
            try:
                (run_lockstep if args.mode == "lockstep" else run_realtime)(h, stop)
            finally:
                h.close()
                log.info("stopped; rejected %s", h.counter.by_reason() or "nothing")
    except ConfigError as err:
        print(f"snake head: error: {err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
