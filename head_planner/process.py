"""`snake head ...`: the head process. Feedback in, the controller's head step, ShapeState out.

The math is the controller core's (head_planner.head.head_step, cpg_central.central_feedback_step);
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

Faults (realtime; docs/faults.md): a module leaves the shape force (NaN torque) as
soon as its token is gone or its newest feedback is older than
``--feedback-timeout``, judged from the sender's stamp (a backlog read after
a freeze is old, not fresh); it rejoins after ``--rejoin-after`` s of unbroken
fresh feedback. ``--standby`` starts a standby head: it follows the other heads'
broadcast streams and, when none of them speaks any more (the one that spoke last has
lost its token, or every one is older than ``--takeover-after``), takes over from the
newest state it heard (dead-reckoned to now, head_planner.shape_state.advance_state)
with the next epoch above the live ones. An active head that hears a higher epoch's
stream speak, and a module follow it, steps down and follows. Streams silent for 0.4 s
are forgotten (head_planner.rivals). Every such change is an ``EVENT`` line in the log.

The head watches its robot (both modes, while active; ``watch_robot``): a module whose
feedback says it follows another epoch (``shape_epoch`` not the head's own), or whose
feedback is older than ``SILENT_AFTER`` (lockstep: at least ``--input-timeout``), makes
the head degraded in its HeadStatus, and each change is an ``EVENT`` line
(``module_epoch``, ``module_silent``, ``module_answering``). An exception in the loop ends
the process with one line on stderr and exit status 1.
"""
from __future__ import annotations

import argparse
import logging
import math
import sys
import time
from dataclasses import dataclass

import numpy as np

from head_planner import wire
from head_planner.body import active_joint_arc_lengths, active_joint_indices
from head_planner.core.cpg import CentralFeedback, nominal_offset, uniform_spacing
from head_planner.core.joints import DEFAULT_MODULES
from head_planner.core.params import CPGParams, ShapeParams
from head_planner.core.presets import WireRange, controller_params
from head_planner.cpg_central import central_feedback_step
from head_planner import rivals
from head_planner.head import head_step
from head_planner.shape_state import ShapeState, advance_state, initial_shape_state
from head_planner.windows import windows_on_body
from transport import keys, loop, messages
from transport.args import add_run_arguments, positive
from transport.inbox import Inbox
from transport.liveliness import LivelinessWatcher, declare_alive
from transport.messages import ClockTick, HeadStatus, ModuleFeedback
from transport.rejections import RejectionCounter
from transport.runtime import StopFlag, exit_within, log_event, setup_logging
from transport.messages import INCARNATION, encode, replace as replace_message
from transport.staleness import Baselines, Staleness
from transport.session import ConfigError, Decoder, add_config_arguments, config_from_args, \
    declare_control_publisher, declare_status_publisher, open_session

FEEDBACK, CLOCK, SHAPE = "feedback", "clock", "shape"
STATUS_PERIOD = 0.1  # s
SILENT_AFTER = 1.0  # s: a module whose feedback is this old has stopped answering (watch_robot)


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


def broadcast_ranges() -> dict[str, WireRange]:
    """The ShapeState fields' wire ranges, read from its JSON Schema (transport/messages.py declares
    them once; a list field's range is its items'), for the overrides' checks."""
    out: dict[str, WireRange] = {}
    for name, prop in messages.json_schema(messages.ShapeState)["properties"].items():
        prop = prop.get("items", prop)
        lo_open = "exclusiveMinimum" in prop
        lo, hi = prop.get("exclusiveMinimum", prop.get("minimum")), prop.get("maximum")
        if lo is not None or hi is not None:
            out[name] = (lo, hi, lo_open)
    return out


def make_head_spec(controller: str, n_modules: int, overrides: dict | None, initial_phase: float,
                   rate: float) -> HeadSpec:
    """Raises ValueError for a controller, override, rate or robot size that cannot be, and for
    overrides whose broadcast the ShapeState schema would refuse."""
    if isinstance(n_modules, bool) or not isinstance(n_modules, int) or not 2 <= n_modules <= messages.MAX_MODULES:
        raise ValueError(f"--modules must be 2..{messages.MAX_MODULES}, got {n_modules}")
    if not (isinstance(rate, (int, float)) and math.isfinite(rate) and rate > 0):
        raise ValueError(f"--rate must be a positive number of Hz, got {rate}")
    params = controller_params(controller, overrides, initial_phase, broadcast_ranges())
    return HeadSpec(controller, params, n_modules, active_joint_arc_lengths(n_modules),
                    tuple(int(i) for i in active_joint_indices(n_modules)), 1.0 / rate)


@dataclass(frozen=True)
class HeadState:
    """What the head broadcasts next: the shape state, or the CPG's central feedback at time t."""

    t: float
    shape: ShapeState | None = None
    central: CentralFeedback | None = None


def cpg_eps0(spec: HeadSpec) -> float:
    assert isinstance(spec.params, CPGParams), "a CPG head's"
    return nominal_offset(spec.params, uniform_spacing(spec.joint_s))


def initial_state(spec: HeadSpec, t0: float) -> HeadState:
    """The broadcast of the first tick, as the in-process controller starts."""
    if isinstance(spec.params, CPGParams):
        return HeadState(t0, central=CentralFeedback(cpg_eps0(spec), 0.0, 0.0))
    return HeadState(t0, shape=initial_shape_state(spec.params, spec.joint_s, t0))


def step(spec: HeadSpec, state: HeadState, torques: np.ndarray, angles: np.ndarray, t: float, dt: float) -> HeadState:
    """The broadcast for t + dt from the feedback of time t (NaN torque: a missing module)."""
    if isinstance(spec.params, CPGParams):
        assert state.central is not None, "a CPG head's state is its central feedback"
        central = central_feedback_step(state.central, spec.params, cpg_eps0(spec), torques, angles, dt)
        return HeadState(t + dt, central=central)
    assert state.shape is not None, "a shape-based head's state is its shape"
    return HeadState(t + dt, shape=head_step(state.shape, spec.params, spec.joint_s, torques, t + dt, dt))


def to_message(state: HeadState, robot: str, sender: str, epoch: int, seq: int, stamp: float,
               tick: int) -> messages.ShapeState | messages.CpgFeedback:
    if state.central is not None:
        return wire.cpg_message(state.central, state.t, robot, sender, epoch, seq, stamp, tick)
    assert state.shape is not None, "a state is a shape or a central feedback"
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


@dataclass(frozen=True)
class RobotWatch:
    """What the head sees of its robot: modules that follow another epoch, modules gone silent."""

    foreign: dict[int, int]  # module -> the epoch it follows (not the head's)
    silent: frozenset[int]  # modules heard once whose newest feedback is older than the deadline

    @property
    def degraded(self) -> bool:
        return bool(self.foreign or self.silent)


def watch_robot(last: dict[int, tuple[int, float]], expected: tuple[int, ...], own_epoch: int, now: float,
                silent_after: float) -> RobotWatch:
    """Pure: ``last`` maps a module to (shape_epoch, arrival) of its newest feedback.

    A module follows another epoch when its newest feedback names one that is not ours
    (0: it has obeyed no broadcast yet, which is not another head); it is silent when it
    was heard and its newest feedback is older than ``silent_after``. A silent module's
    epoch is not judged (it says nothing about now).
    """
    silent = frozenset(m for m in expected if m in last and now - last[m][1] > silent_after)
    foreign = {m: last[m][0] for m in expected if m in last and m not in silent
               and last[m][0] not in (0, own_epoch)}
    return RobotWatch(foreign, silent)


def n_windows(state: HeadState) -> int:
    return int(windows_on_body(state.shape.edges)) if state.shape is not None else 0


# -- the process ----------------------------------------------------------------------
class HeadProcess:
    def __init__(self, session, spec: HeadSpec, args, log: logging.Logger):
        self.spec, self.args, self.log = spec, args, log
        self.session = session
        self.robot, self.sender, self.epoch = args.robot, args.id, args.epoch
        self.active = not getattr(args, "standby", False)
        self.counter = RejectionCounter()
        self.inbox = Inbox(session)
        # Only the active joints' feedback (each received message costs ~0.2 ms of CPU here);
        # pitch modules are known alive by their tokens. The clock only until the first tick.
        # A standby reads no feedback until it takes over (CPU), only the broadcasts it follows.
        self.subscribe_feedback(witnesses_only=not self.active)
        if args.mode == "lockstep":
            self.inbox.subscribe(keys.world_clock(self.robot), CLOCK)
        else:  # other heads' broadcasts: follow one (standby) or step down before a higher epoch
            self.inbox.subscribe(self.broadcast_key(), SHAPE, remote_only=True)
        self.feedback_decoder = Decoder(self.robot, ModuleFeedback, counter=self.counter)
        self.clock_decoder = Decoder(self.robot, ClockTick, counter=self.counter)
        self.shape_decoder = Decoder(self.robot, messages.CpgFeedback if self.spec.is_cpg else messages.ShapeState,
                                     counter=self.counter)
        self.watcher = LivelinessWatcher(session, self.robot)  # modules and the other heads
        self.delays = Baselines()
        self.freshness: dict[int, Staleness] = {}  # active module -> freshness of its feedback
        self.used: frozenset[int] = frozenset()  # active modules whose torque is in the shape force
        self.heads = rivals.Heads()  # the other heads' broadcast streams (head_planner.rivals)
        self.heard_logged: tuple | None = None  # (sender, inc, epoch) of the last heard_epoch line
        self.shape_pub = declare_control_publisher(session, self.broadcast_key())
        self.status_pub = declare_status_publisher(session, keys.head_status(self.robot))
        self.seq = {"shape": 0, "status": 0}
        self.last_feedback: dict[int, tuple[ModuleFeedback, float]] = {}  # index -> (msg, arrival)
        self.clock: ClockTick | None = None
        self.state: HeadState | None = None
        self.last_broadcast: messages.ShapeState | messages.CpgFeedback | None = None
        self.next_status = 0.0
        self.missed_ticks = 0  # realtime: control periods the loop missed
        self.watch = RobotWatch({}, frozenset())  # the last watch_robot verdict
        self.silent_after = max(SILENT_AFTER, args.input_timeout) if args.mode == "lockstep" else SILENT_AFTER
        self.token = declare_alive(session, self.robot, "head" if self.active else "standby", self.sender)

    def broadcast_key(self) -> str:
        """A shape-based head broadcasts its ShapeState, a centralized CPG head its CpgFeedback."""
        return (keys.head_cpg if self.spec.is_cpg else keys.head_shape)(self.robot)

    def witnesses(self) -> tuple[int, ...]:
        """The few modules a standby listens to: proof that it still reaches the robot."""
        a = self.spec.active
        return tuple(sorted({a[0], a[len(a) // 2], a[-1]}))

    def subscribe_feedback(self, witnesses_only: bool = False) -> None:
        self.inbox.unsubscribe(FEEDBACK)
        for m in (self.witnesses() if witnesses_only else self.spec.active):
            self.inbox.subscribe(keys.module_feedback(self.robot, m), FEEDBACK)

    def set_role(self, active: bool) -> None:
        """Become the active head or a standby: swap the liveliness token, feedback only when active."""
        self.token.undeclare()
        self.active = active
        self.token = declare_alive(self.session, self.robot, "head" if active else "standby", self.sender)
        self.subscribe_feedback(witnesses_only=not active)

    def on_presence(self, changes, now: float) -> None:
        """A module whose token reappears restarted: forget its sequence numbers and delay baseline."""
        for p in changes:
            if p.role == "module" and p.alive:
                self.feedback_decoder.forget(keys.module_feedback(self.robot, int(p.ident)))
                self.delays.forget(("module", int(p.ident)))
            if p.role == "module" and p.ident.isdigit() and int(p.ident) < self.spec.n_modules:
                log_event(self.log, "module_token", now, index=int(p.ident), alive=p.alive)
            elif p.role in ("head", "standby") and p.ident != self.sender:
                log_event(self.log, "head_token", now, role=p.role, sender=p.ident, alive=p.alive)

    def collect(self, timeout: float) -> list[ModuleFeedback]:
        """Wait up to ``timeout`` s for input, then decode all that waits; returns the new feedback."""
        first = self.inbox.get(timeout)
        now = time.monotonic()
        self.on_presence(self.watcher.poll(now), now)
        got = []
        for d in ([first] if first is not None else []) + self.inbox.drain():
            if d.tag == SHAPE:
                msg = self.shape_decoder.decode(d.raw, now)
                if msg is not None and msg.sender != self.sender:
                    self.hear_head(msg, now)
                continue
            if d.tag == CLOCK:
                msg = self.clock_decoder.decode(d.raw, now)
                if msg is not None and (self.clock is None or msg.tick >= self.clock.tick):
                    self.clock = msg
                continue
            msg = self.feedback_decoder.decode(d.raw, now)
            if msg is not None and msg.index < self.spec.n_modules:
                at = self.delays.arrival(("module", msg.index), msg.stamp, now)
                self.last_feedback[msg.index] = (msg, at)
                fresh = self.freshness.get(msg.index) or Staleness(self.args.feedback_timeout, self.args.rejoin_after)
                self.freshness[msg.index] = fresh.seen(at)
                got.append(msg)
        return got

    def hear_head(self, msg: messages.ShapeState | messages.CpgFeedback, now: float) -> None:
        """Another head's broadcast, kept in its stream; a higher epoch than any live one is logged."""
        at = self.delays.arrival(("head", msg.sender, msg.inc), msg.stamp, now)
        # once per stream and epoch: a healed link's backlog is old and keeps no stream live
        if msg.epoch > rivals.top_epoch(self.heads, now) and self.heard_logged != (msg.sender, msg.inc, msg.epoch):
            self.heard_logged = (msg.sender, msg.inc, msg.epoch)
            log_event(self.log, "heard_epoch", now, epoch=msg.epoch, sender=msg.sender, own=self.epoch,
                      active=self.active)
        self.heads = rivals.hear(self.heads, msg, at, now)

    def in_force(self, now: float) -> frozenset[int]:
        """Active modules whose torque enters the shape force now: token present, feedback fresh."""
        gone = self.gone()
        return frozenset(m for m in self.spec.active
                         if m not in gone and m in self.freshness and self.freshness[m].is_fresh(now))

    def track(self, now: float) -> frozenset[int]:
        """in_force, logging every module that leaves (with why) or rejoins."""
        used = self.in_force(now)
        gone = self.gone()
        for m in sorted(self.used - used):
            age = self.freshness[m].age(now) if m in self.freshness else None
            log_event(self.log, "module_dropped", now, index=m, reason="token" if m in gone else "age",
                      age=age)
        for m in sorted(used - self.used):
            log_event(self.log, "module_rejoined", now, index=m)
        self.used = used
        return used

    def takeover_reason(self, now: float) -> str | None:
        """Why a standby should take over now, or None (head_planner.rivals.takeover_reason)."""
        heard = [*self.heads.streams.values(), *([self.heads.last] if self.heads.last else [])]
        gone = frozenset(s.msg.sender for s in heard
                         if (p := self.watcher.presence("head", s.msg.sender)) is not None and not p.alive)
        ages = rivals.witness_ages({m: at for m, (_, at) in self.last_feedback.items()}, self.witnesses(), now)
        return rivals.takeover_reason(self.heads, now, self.args.takeover_after, gone, ages)

    def take_over(self, reason: str, now: float) -> None:
        """Continue from the newest broadcast heard, dead-reckoned to now, with the next live epoch."""
        last = rivals.newest(self.heads, now)
        assert last is not None, "a takeover follows a head it heard (takeover_reason)"
        msg, at = last.msg, last.at
        assert isinstance(msg, (messages.ShapeState, messages.CpgFeedback)), "the heads' key carries broadcasts"
        t = msg.t + (now - at)
        if isinstance(msg, messages.CpgFeedback):
            self.state = HeadState(t, central=wire.central_feedback(msg))
        else:
            assert isinstance(self.spec.params, ShapeParams), "a shape broadcast is followed by a shape-based head"
            self.state = HeadState(t, shape=advance_state(wire.shape_state(msg), self.spec.params, t))
        old = self.epoch
        self.epoch = rivals.claim(self.epoch, self.heads, now)
        self.set_role(True)
        self.freshness.clear()
        self.used = frozenset()
        log_event(self.log, "takeover", now, epoch=self.epoch, previous_epoch=old, sender=self.sender,
                  followed=msg.sender, followed_epoch=msg.epoch, reason=reason, shape_age=now - at)

    def rival(self, now: float) -> rivals.Stream | None:
        """A head of a higher epoch that still speaks, heard more than once, that a module follows
        (head_planner.rivals.rival)."""
        if rivals.top_epoch(self.heads, now) <= self.epoch:
            return None  # every tick: no live higher epoch, nothing to look up
        followed = {fb.shape_epoch for fb, at in self.last_feedback.values() if now - at <= self.silent_after}
        return rivals.rival(self.heads, self.epoch, now, self.args.takeover_after, followed)

    def step_down(self, by: rivals.Stream, now: float) -> None:
        msg = by.msg
        log_event(self.log, "step_down", now, epoch=self.epoch, higher_epoch=msg.epoch, by=msg.sender)
        self.set_role(False)
        self.used = frozenset()

    def broadcast(self, tick: int, now: float) -> None:
        assert self.state is not None, "broadcast once there is a state"
        self.seq["shape"] += 1
        self.last_broadcast = to_message(self.state, self.robot, self.sender, self.epoch, self.seq["shape"],
                                         now, tick)
        self.shape_pub.put(encode(self.last_broadcast))

    def resend(self, now: float) -> None:
        if self.last_broadcast is not None:
            self.seq["shape"] += 1
            msg = self.last_broadcast
            self.last_broadcast = replace_message(msg, seq=self.seq["shape"], stamp=now)
            self.shape_pub.put(encode(self.last_broadcast))

    def gone(self) -> frozenset[int]:
        """Modules whose token was seen and is gone now."""
        return frozenset(int(p.ident) for p in self.watcher.table.values()
                         if p.role == "module" and not p.alive and p.ident.isdigit())

    def watch_modules(self, now: float) -> RobotWatch:
        """watch_robot on the newest feedback, logging each module that starts or stops following
        another epoch, goes silent or answers again."""
        last = {m: (fb.shape_epoch, at) for m, (fb, at) in self.last_feedback.items()}
        watch = watch_robot(last, self.spec.active, self.epoch, now, self.silent_after) if self.active \
            else RobotWatch({}, frozenset())
        old = self.watch
        for m in sorted(set(watch.foreign) | set(old.foreign)):
            if watch.foreign.get(m) != old.foreign.get(m) and not (m in watch.silent and m not in watch.foreign):
                log_event(self.log, "module_epoch", now, index=m, epoch=watch.foreign.get(m, self.epoch),
                          own=self.epoch, foreign=m in watch.foreign)
        for m in sorted(watch.silent - old.silent):
            log_event(self.log, "module_silent", now, index=m, age=round(now - self.last_feedback[m][1], 3))
        for m in sorted(old.silent - watch.silent):
            log_event(self.log, "module_answering", now, index=m)
        if watch.degraded != old.degraded:
            log_event(self.log, "robot_watch", now, degraded=watch.degraded, foreign=sorted(watch.foreign),
                      silent=sorted(watch.silent))
        self.watch = watch
        return watch

    def status(self, now: float, fresh_within: float) -> None:
        if now < self.next_status or (self.state is None and self.active):
            return
        self.next_status = now + STATUS_PERIOD
        watch = self.watch_modules(now)
        live = set(self.watcher.alive_modules())
        active = set(self.spec.active)
        if self.args.mode == "realtime":
            alive = tuple(sorted(i for i in live if i < self.spec.n_modules and (
                i not in active or i in self.used or not self.active)))
        else:
            alive = tuple(sorted(i for i in live if i < self.spec.n_modules and (
                i not in active or (i in self.last_feedback and now - self.last_feedback[i][1] <= fresh_within))))
        rejected = dict(self.counter.by_reason())
        if self.inbox.overflow:
            rejected["overflow"] = self.inbox.overflow
        self.seq["status"] += 1
        self.status_pub.put(encode(HeadStatus(
            robot=self.robot, sender=self.sender, inc=INCARNATION, epoch=self.epoch, active=self.active, stamp=now,
            seq=self.seq["status"], t=self.state.t if self.state is not None else 0.0, alive=alive,
            degraded=len(alive) < self.spec.n_modules or watch.degraded,
            n_windows=n_windows(self.state) if self.state is not None else 0, rejected=rejected)))

    def close(self) -> None:
        self.inbox.close()
        self.watcher.close()
        self.token.undeclare()


class LockstepHead:
    """Broadcast tick k+1 once tick k's feedback is in from every live active module (or its wait ran out).

    A transport.loop controller under the Barrier: ``read`` collects the feedback of tick k and
    says whether the tick is complete, ``update`` is the controller's step, ``write`` the
    broadcast of k+1; while waiting, ``idle`` re-sends the last broadcast and the status.
    """

    def __init__(self, h: HeadProcess, k: int, now: float):
        self.h, self.k = h, k
        self.missed: set[int] = set()
        self.got: dict[int, ModuleFeedback] = {}
        #: per module, its newest feedback of a tick past k: modules that went on without this head
        #: (a foreign head's ticks, a stall) and that the head rejoins when tick k's wait runs out
        self.ahead: dict[int, ModuleFeedback] = {}
        self.started = self.last_sent = now
        self.budget = 0.0
        self.wake = -math.inf  # read at once after a broadcast
        self.now = now  # when read judged the tick

    def wake_at(self) -> float:
        return self.wake

    def read(self, now: float, late: float):
        h, spec, args = self.h, self.h.spec, self.h.args
        for fb in h.collect(0.0):
            if fb.tick == self.k:
                self.got[fb.index] = fb
            elif fb.tick > self.k and (fb.index not in self.ahead or fb.tick >= self.ahead[fb.index].tick):
                self.ahead[fb.index] = fb
        self.now = now = time.monotonic()
        expected = [m for m in spec.active if m not in h.gone()]
        waiting = [m for m in expected if m not in self.got]
        self.budget = max((0.005 if m in self.missed else args.input_timeout) for m in waiting) if waiting else 0.0
        if waiting and now - self.started < self.budget:
            return None
        reached = sorted((fb.tick for i, fb in self.ahead.items() if i in expected), reverse=True)
        if waiting and len(reached) > len(expected) // 2:
            # most of the robot is past tick k (the world steps on without a late head): rejoin it at
            # the newest tick most modules reached, or this head and they wait out every tick for ever;
            # one module's feedback (a forged tick) cannot move the head
            k = reached[len(expected) // 2]
            log_event(h.log, "rejoin_tick", now, tick=k, behind=k - self.k)
            self.k, self.got = k, {i: fb for i, fb in self.ahead.items() if fb.tick == k}
            self.ahead = {i: fb for i, fb in self.ahead.items() if fb.tick > k}
            waiting = [m for m in expected if m not in self.got]
        self.missed = set(waiting)
        if waiting:
            h.log.debug("tick %d without feedback of %s", self.k, waiting)
        torques, angles = joint_inputs(spec, self.got)
        assert h.state is not None, "the initial state is set before the first tick"
        t = next(iter(self.got.values())).t if self.got else h.state.t
        return torques, angles, t

    def update(self, inputs, now: float) -> HeadState:
        h = self.h
        torques, angles, t = inputs
        assert h.state is not None, "the initial state is set before the first tick"
        h.state = step(h.spec, h.state, torques, angles, t, h.spec.dt)
        return h.state

    def write(self, state: HeadState, now: float) -> None:
        h = self.h
        self.k += 1
        now = time.monotonic()
        h.broadcast(self.k, now)
        self.got = {i: fb for i, fb in self.ahead.items() if fb.tick == self.k}
        self.ahead = {i: fb for i, fb in self.ahead.items() if fb.tick > self.k}
        self.started = self.last_sent = now
        h.status(now, max(1.0, h.args.input_timeout))
        self.wake = -math.inf

    def idle(self, now: float) -> None:
        h, args, now = self.h, self.h.args, self.now
        if now - self.last_sent >= args.resend:
            h.resend(now)
            self.last_sent = now
        h.status(now, max(1.0, args.input_timeout))
        self.wake = min(self.last_sent + args.resend, self.started + self.budget)


def run_lockstep(h: HeadProcess, stop: StopFlag) -> None:
    """Wait for the world's first tick, broadcast the initial state, then LockstepHead in transport.loop."""
    spec = h.spec
    while not stop and h.clock is None:  # the world's first tick sets the time of the initial state
        h.collect(0.1)
    if stop or h.clock is None:
        return
    h.inbox.unsubscribe(CLOCK)
    k = h.clock.tick
    now = time.monotonic()
    h.state = initial_state(spec, h.clock.t)
    h.broadcast(k, now)
    h.log.info("initial state at t=%.3f s, tick %d", h.clock.t, k)
    loop.run(LockstepHead(h, k, now), loop.Barrier(lambda timeout: h.inbox.wait(timeout)), stop)


class RealtimeHead:
    """Fixed rate. Active: the fresh feedback of each module (NaN for the rest), step, broadcast.

    Standby: hear the other heads' broadcasts; take over when no head speaks (head_planner.rivals).
    Active: step down for a higher epoch's head that speaks (heard twice) and a module follows.
    A transport.loop controller under the Periodic policy: ``read`` gives the step's inputs
    (``()``: broadcast the state as it is), or None for a standby that goes on following
    (``idle``: its status only).
    """

    def __init__(self, h: HeadProcess):
        self.h = h
        # The wave starts with the robot's first feedback: until then the initial state is held, so
        # the modules' first setpoints are the start pose, however long the others took to come up.
        self.robot_heard = not h.active
        if h.active:
            h.state = initial_state(h.spec, 0.0)
        self.now = time.monotonic()

    def wake_at(self) -> float:
        return -math.inf  # the Periodic policy keeps the time

    def read(self, now: float, late: float):
        h, spec = self.h, self.h.spec
        if late > 0.25:
            log_event(h.log, "resumed", now, gap=late)
        h.collect(0.0)
        self.now = now = time.monotonic()
        if h.active and (by := h.rival(now)) is not None:
            h.step_down(by, now)
        if not h.active:
            # after our own stall, what the others sent may still be on its way: judge next tick
            reason = h.takeover_reason(now) if late < 2 * spec.dt else None
            if reason is None:
                return None
            h.take_over(reason, now)
            self.robot_heard = True
        elif h.last_broadcast is not None and (self.robot_heard or h.last_feedback):
            self.robot_heard = True
            fresh = {i: h.last_feedback[i][0] for i in h.track(now)}
            return joint_inputs(spec, fresh)
        return ()

    def update(self, inputs, now: float) -> HeadState | None:
        h = self.h
        if inputs:
            torques, angles = inputs
            assert h.state is not None, "an active head has a state: the initial one or the one it took over"
            h.state = step(h.spec, h.state, torques, angles, h.state.t, h.spec.dt)
        return h.state

    def write(self, state: HeadState | None, now: float) -> None:
        self.h.broadcast(0, self.now)
        self.h.status(self.now, self.h.args.feedback_timeout)

    def idle(self, now: float) -> None:
        self.h.status(self.now, self.h.args.feedback_timeout)


def run_realtime(h: HeadProcess, stop: StopFlag) -> None:
    """RealtimeHead in transport.loop at the control rate."""
    clock = loop.Periodic(h.spec.dt)
    try:
        loop.run(RealtimeHead(h), clock, stop)
    finally:
        h.missed_ticks = clock.missed


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="snake head", description="The head: module feedback -> shape state broadcast.")
    add_run_arguments(ap, DEFAULT_MODULES)
    ap.add_argument("--epoch", type=int, default=1, help="head epoch; modules obey the highest they have seen")
    ap.add_argument("--id", default="head", help="this head's process id (liveliness, ShapeState.sender)")
    ap.add_argument("--feedback-timeout", type=positive, default=0.05,
                    help="realtime: feedback older than this (s) leaves the shape force")
    ap.add_argument("--rejoin-after", type=positive, default=0.05,
                    help="realtime: a module rejoins the shape force after this long (s) of fresh feedback")
    ap.add_argument("--standby", action="store_true",
                    help="realtime: start as a standby head, follow the active one, take over when it dies")
    ap.add_argument("--takeover-after", type=positive, default=0.15,
                    help="standby: take over when every head's newest broadcast is older than this (s); "
                         f"below {rivals.FORGET_AFTER:g} s, the time a silent head's epoch is remembered")
    add_config_arguments(ap, mode_flag="--zenoh-mode")
    return ap


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    try:
        if not 0 <= args.epoch < 2**64:
            raise ValueError(f"--epoch must be 0..2^64-1, got {args.epoch}")
        keys.alive(args.robot, "head", args.id)
        if args.standby and args.mode != "realtime":
            raise ValueError("--standby needs --mode realtime (lockstep has one head)")
        if not args.takeover_after < rivals.FORGET_AFTER:  # a forgotten head cannot be taken over from
            raise ValueError(f"--takeover-after must be below {rivals.FORGET_AFTER:g} s, the time a silent "
                             f"head is remembered; got {args.takeover_after:g}")
        spec = make_head_spec(args.controller, args.modules, args.overrides, args.initial_phase, args.rate)
        conf = config_from_args(args)
    except (ValueError, ConfigError, keys.BadKey) as err:
        print(f"snake head: error: {err}", file=sys.stderr)
        return 2
    log = setup_logging("head", args.verbose)
    stop = StopFlag().install()
    crashed = None
    try:
        with open_session(conf) as session:
            h = HeadProcess(session, spec, args, log)
            log.info("up: robot %s, %s, %s at %.0f Hz, epoch %d%s", args.robot, args.controller, args.mode,
                     args.rate, args.epoch, ", standby" if args.standby else "")
            log_event(log, "up", sender=args.id, epoch=args.epoch, active=h.active)
            try:
                (run_lockstep if args.mode == "lockstep" else run_realtime)(h, stop)
            except Exception as exc:  # noqa: BLE001 - any fault of the loop ends the head, in one line
                log.debug("the loop failed", exc_info=True)
                crashed = f"{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}"
            finally:
                h.close()
                log.info("stopped; rejected %s", h.counter.by_reason() or "nothing")
                log_event(log, "stopped", sender=args.id, epoch=h.epoch, active=h.active,
                          rejected=h.counter.by_reason(), overflow=h.inbox.overflow,
                          missed_ticks=getattr(h, "missed_ticks", 0))
                exit_within(log, 0 if crashed is None else 1)
    except ConfigError as err:
        print(f"snake head: error: {err}", file=sys.stderr)
        return 2
    except Exception as exc:  # noqa: BLE001 - setting up or closing the session: one line, not a traceback
        log.debug("the head failed", exc_info=True)
        crashed = f"{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}"
    if crashed is not None:
        print(f"snake head: error: the loop stopped: {crashed}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
