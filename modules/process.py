"""`snake module --index I ...`: one SEA module's process (read -> update -> write).

Thin on purpose: parse flags, open the session, then transport.loop's one loop
that reads the hardware and the head's broadcast, calls the pure update
(modules.core) and writes the command and feedback. A pitch module's feedback,
which no head reads, goes out only while a subscriber matches it (a Zenoh
matching listener). Two controllers of that loop, both under its Barrier
(woken by an input or a deadline):

- lockstep: tick k runs when encoders of tick k, the head's ShapeState of
  tick k and (CPG) the neighbours' NeighborPhase of tick k-1 are all here
  (tick -1: the initial messages, computed locally), or after
  ``--input-timeout`` without the missing ones (then the policy dead-reckons
  or holds). While waiting, the last outputs are re-sent every ``--resend`` s,
  so a message lost at start-up cannot stall the run.
- realtime: on the wall clock, reacting to its inputs: a new encoder frame
  gives a motor command at once, a new head state a feedback at once, and
  with neither for 1.5 periods the module updates on its own clock. An
  input's age is judged from its sender's stamp (transport.staleness.DelayBaseline),
  not from when it was read, so a module resumed after SIGSTOP, or one whose
  link delivers a backlog, never acts on the seconds-old samples it reads
  first: they count as stale (dead reckoning, safe stop) until fresh ones come.

Faults (docs/faults.md): the head's broadcast late -> dead reckoning for
``--shape-grace`` s, then a safe stop that holds or goes limp (``--safe-stop``);
encoders older than ``--encoder-timeout`` -> safe stop at once. Only the
highest head epoch seen is obeyed, until its head has been silent for
``--epoch-silence`` s: then the broadcasts of a live head of another epoch are
obeyed again (modules.policy.epoch_to_follow). Realtime: an input once heard and silent
for ``--reopen-after`` s while the other comes steadily reopens the Zenoh
session (fresh links and declarations, for a link Zenoh does not restore;
modules.policy.ReopenWatch); so does every input silent after the module was
cut off from every peer and linked again, and so does an input silent while its sender
no longer subscribes to what the module sends back. Status changes, epoch changes, a
resume after a freeze, a reopen and the rejection counts go to the log as
``EVENT`` lines.

Imports no PyBullet and no plotting (tests check sys.modules).
"""
from __future__ import annotations

import argparse
import logging
import math
import sys
import time
from dataclasses import dataclass, field
from typing import Any, Callable

import msgspec

from head_planner.core.cpg import NeighborPhase as CoreNeighbor
from head_planner.core.joints import DEFAULT_MODULES
from modules import core
from modules.policy import IGNORE_EPOCH, LATE_PERIODS, SAME_EPOCH, STOP_MODES, Deadlines, ReopenWatch, \
    epoch_to_follow, pitch_command_due
from modules.hardware import ENCODERS, SimulatedHardware, encoder_decoder
from transport import keys, loop
from transport.args import add_run_arguments, non_negative, positive
from transport.inbox import Delivery, Inbox
from transport.liveliness import declare_alive
from transport.messages import TORQUE_LIMIT, TWO_PI, CpgFeedback, ModuleFeedback, NeighborPhase, ShapeState
from transport.rejections import RejectionCounter
from transport.runtime import RateMeter, StopFlag, exit_within, log_event, setup_logging
from transport.messages import INCARNATION, encode, replace as replace_message
from transport.staleness import GATE_QUIET, Baselines
from transport.session import ConfigError, Decoder, add_config_arguments, close_session, config_from_args, \
    declare_control_publisher, matching, open_raw_session

SHAPE, NEIGHBOR = "shape", "neighbor"
RESUME_GAP = 0.25  # s: a realtime loop tick this late means the process was frozen or starved
REOPEN_AFTER = 2.0  # s: twice the link lease; Zenoh restores a link that comes back in 0.1-0.4 s
REOPEN_OPEN_TIMEOUT = 15.0  # s a reopen keeps trying to open its session
_KEEP_TICKS = 8


@dataclass
class Received:
    """The head's states (highest epoch only) and the neighbours' phases, by tick, with arrival times."""

    epoch: int = -1
    shapes: dict = field(default_factory=dict)  # tick -> (msg, arrival)
    newest_shape: tuple | None = None  # (msg, arrival) newest of the epoch
    neighbors: dict = field(default_factory=dict)  # module index -> {tick: (msg, arrival)}
    newest_neighbor: dict = field(default_factory=dict)  # module index -> (msg, arrival)
    old_epoch: int = 0  # states ignored because a higher epoch was seen
    silence: float = Deadlines().epoch_silence  # s: the followed head this quiet, another epoch is obeyed
    epoch_heard: float | None = None  # arrival of the followed epoch's newest state

    def add_shape(self, msg: ShapeState, now: float) -> str | None:
        """Keep a state of the epoch followed (modules.policy.epoch_to_follow); "old_epoch" if ignored,
        "new_epoch" if it raised the epoch, "fallback_epoch" if the followed head fell silent."""
        what = epoch_to_follow(self.epoch, self.epoch_heard, msg.epoch, now, self.silence)
        if what == IGNORE_EPOCH:
            self.old_epoch += 1
            return what
        changed = None
        if what != SAME_EPOCH:
            self.epoch, self.shapes, self.newest_shape, self.epoch_heard = msg.epoch, {}, None, None
            changed = what
        self.epoch_heard = now if self.epoch_heard is None else max(self.epoch_heard, now)
        self.shapes[msg.tick] = (msg, now)
        if len(self.shapes) > _KEEP_TICKS:
            del self.shapes[min(self.shapes)]
        if _newer(msg, now, self.newest_shape, (msg.sender, msg.inc), _head_stream):
            self.newest_shape = (msg, now)
        return changed

    def add_neighbor(self, msg: NeighborPhase, now: float) -> None:
        by_tick = self.neighbors.setdefault(msg.index, {})
        by_tick[msg.tick] = (msg, now)
        if len(by_tick) > _KEEP_TICKS:
            del by_tick[min(by_tick)]
        if _newer(msg, now, self.newest_neighbor.get(msg.index), msg.inc, _incarnation):
            self.newest_neighbor[msg.index] = (msg, now)


def _newer(msg: Any, now: float, newest: tuple[Any, float] | None, stream: object,
           stream_of: Callable[[Any], object]) -> bool:
    """Whether `msg` replaces the newest kept message: within one sender's stream the higher tick
    (lockstep; realtime ticks are 0, so the later arrival), from another stream, or once the newest
    is GATE_QUIET old, the later arrival. So no single message, whatever its tick, holds a
    receiver off its live sender for longer than GATE_QUIET."""
    if newest is None or stream != stream_of(newest[0]) or now - newest[1] > GATE_QUIET:
        return True
    return msg.tick >= newest[0].tick


def _head_stream(msg: ShapeState) -> tuple:
    return msg.sender, msg.inc


def _incarnation(msg: NeighborPhase) -> int:
    return msg.inc


def core_neighbor(msg: NeighborPhase) -> CoreNeighbor:
    return CoreNeighbor(msg.phase, msg.signed_torque, msg.coupling_offset)


class ModuleProcess:
    """Session objects of one module: hardware, subscriptions, publishers, counters."""

    def __init__(self, session, spec: core.ModuleSpec, robot: str, args, log: logging.Logger, conf=None):
        self.spec, self.robot, self.args, self.log = spec, robot, args, log
        self.session, self.conf = session, conf  # conf: what a reopen opens (None: never reopen)
        self.counter = RejectionCounter()
        self.inbox = Inbox(session)
        self.hw = SimulatedHardware(session, self.inbox, robot, spec.index, spec.n_modules,
                                    encoder_decoder(robot, self.counter))
        self.reopens = 0  # sessions reopened (ModuleProcess.reopen)
        self.shape_decoder = Decoder(robot, CpgFeedback if spec.is_cpg else ShapeState, counter=self.counter)
        self.neighbor_decoder = Decoder(robot, NeighborPhase, counter=self.counter)
        self.rx = Received(silence=spec.deadlines.epoch_silence)
        self.state = core.State()
        self.rate = RateMeter()
        self.seq = {"feedback": 0, "neighbor": 0}
        self.last_sent: tuple | None = None  # the last tick's (reading, out, tick, feedback, neighbour), for re-sending
        self.logged_status = "starting"
        self.delays = Baselines()  # per sender: how late each message came (realtime ages)
        self.ignored_heads: set = set()  # (sender, epoch) of lower epochs already logged
        self.first_feedback = True
        self.feedback_read = True  # an active joint's feedback always goes out (the head's fan-in)
        self.missed_ticks = 0  # realtime: updates on the module's own clock, with no new input
        self._bind(session)

    def _bind(self, session) -> None:
        """Publishers, subscriptions and the token on a session (the hardware's are bound already)."""
        spec, robot = self.spec, self.robot
        self.feedback_pub = declare_control_publisher(session, keys.module_feedback(robot, spec.index))
        self.feedback_listener: Any = None
        if not spec.is_active:
            # no head waits for a straight joint's feedback: it goes out only while a subscriber
            # (snake status, the recorder, the launcher's sampling, a fault observer) matches its key
            self.feedback_listener = self.feedback_pub.declare_matching_listener(self._on_matching)
            self.feedback_read = matching(self.feedback_pub.matching_status)
        self.neighbor_pub = declare_control_publisher(session, keys.module_neighbor(robot, spec.index)) \
            if spec.is_cpg else None
        if spec.is_active:
            self.inbox.subscribe((keys.head_cpg if spec.is_cpg else keys.head_shape)(robot), SHAPE)
        if spec.is_cpg:
            for m in (spec.previous, spec.following):
                if m is not None:
                    self.inbox.subscribe(keys.module_neighbor(robot, m), NEIGHBOR)
        self.token = declare_alive(session, robot, "module", spec.index)  # after the subscriptions

    def _on_matching(self, status) -> None:
        """Zenoh's callback when a subscriber of our feedback appears or the last one goes."""
        self.feedback_read = matching(status)

    def reopen(self, why: str, age: float, now: float, stop=None) -> None:
        """Close the session and open a new one: a new session id, so every peer makes fresh links
        and receives our declarations again. Everything the module knows (state, inputs, ages,
        sequence numbers) stays; samples still queued from the old session are dropped."""
        try:
            self.close()
        except Exception as exc:  # noqa: BLE001 - a session being thrown away must not end the process
            self.log.warning("reopen: undeclaring on the old session: %s", exc)
        close_session(self.session)
        self.session = None
        # the same endpoints: an old session whose close timed out (a lossy link) may hold the
        # listen port a while; after REOPEN_OPEN_TIMEOUT the ConfigError ends the process
        deadline = time.monotonic() + REOPEN_OPEN_TIMEOUT
        while self.session is None:
            try:
                self.session = open_raw_session(self.conf)
            except ConfigError as err:
                if stop:  # told to stop meanwhile: a clean stop with no session (close skips it)
                    self.log.warning("reopen: %s; stopping", err)
                    return
                if time.monotonic() > deadline:
                    raise
                self.log.warning("reopen: %s; trying again", err)
                time.sleep(0.25)
        overflow = self.inbox.overflow
        self.inbox = Inbox(self.session)
        self.inbox.overflow = overflow
        self.hw.bind(self.session, self.inbox)
        self._bind(self.session)
        self.reopens += 1
        log_event(self.log, "session_reopened", now, index=self.spec.index, input=why, age=round(age, 3),
                  reopens=self.reopens)

    def heard(self) -> bool:
        """Does a subscriber (the head) match this module's feedback now? Zenoh's declaration state."""
        return matching(self.feedback_pub.matching_status)

    def linked(self) -> bool:
        """Has the session a link to any peer or router now?"""
        info = self.session.info if self.session is not None else None
        return info is not None and bool(list(info.peers_zid()) or list(info.routers_zid()))

    # -- input --------------------------------------------------------------------
    def dispatch(self, d: Delivery, now: float) -> None:
        if d.tag == ENCODERS:
            self.hw.accept(d, now)
        elif d.tag == SHAPE:
            msg = self.shape_decoder.decode(d.raw, now)
            if msg is not None:
                what = self.rx.add_shape(msg, self.delays.arrival(("head", msg.sender, msg.inc), msg.stamp, now))
                if what in ("new_epoch", "fallback_epoch"):
                    log_event(self.log, "epoch", now, index=self.spec.index, epoch=msg.epoch, sender=msg.sender,
                              fallback=what == "fallback_epoch")
                elif what == "old_epoch" and (msg.sender, msg.epoch) not in self.ignored_heads:
                    self.ignored_heads.add((msg.sender, msg.epoch))
                    log_event(self.log, "ignored_epoch", now, index=self.spec.index, epoch=msg.epoch,
                              sender=msg.sender, obeying=self.rx.epoch)
        elif d.tag == NEIGHBOR:
            msg = self.neighbor_decoder.decode(d.raw, now)
            if msg is not None:
                self.rx.add_neighbor(msg, self.delays.arrival(("neighbor", msg.index, msg.inc), msg.stamp, now))

    # -- output -------------------------------------------------------------------
    def publish(self, reading, inputs: core.Inputs, out: core.Outputs, tick: int, now: float,
                command: bool = True, feedback: bool = True) -> None:
        """The motor command and/or the feedback (with the CPG phase) of one update."""
        shape = inputs.shape
        t = inputs.t
        if command:
            self.hw.write(out.motor_angle, out.mode, t, tick)
        if feedback:
            self._send_feedback(reading, out, shape, tick, t, now)
        if out.status != self.logged_status:
            self.log.info("status %s at t=%.3f s (tick %d)%s", out.status, t, tick,
                          f", motor {out.mode}" if out.mode != "position" else "")
            # the shape age shows a safe stop came a grace after the last broadcast, however late that was
            age = round(inputs.shape_age, 4) if math.isfinite(inputs.shape_age) else None
            log_event(self.log, "status", now, index=self.spec.index, status=out.status, mode=out.mode,
                      previous=self.logged_status, shape_epoch=shape.epoch if shape is not None else 0,
                      shape_age=age)
            self.logged_status = out.status

    def _send_feedback(self, reading, out: core.Outputs, shape, tick: int, t: float, now: float) -> None:
        self.seq["feedback"] += 1
        fb = ModuleFeedback(
            robot=self.robot, inc=INCARNATION, index=self.spec.index, stamp=now, seq=self.seq["feedback"], tick=tick, t=t,
            output_angle=reading.output, motor_angle=reading.motor,
            torque=_clip(out.torque, TORQUE_LIMIT), setpoint=_clip(out.setpoint, TWO_PI), status=out.status,
            shape_seq=shape.seq if shape is not None else 0, shape_epoch=shape.epoch if shape is not None else 0,
            loop_rate_hz=self.rate.rate())
        if self.feedback_read:
            self.feedback_pub.put(encode(fb))
        nb = None
        if out.neighbor is not None:
            assert self.neighbor_pub is not None, "only a CPG module has neighbour messages, and their publisher"
            self.seq["neighbor"] += 1
            nb = NeighborPhase(robot=self.robot, inc=INCARNATION, index=self.spec.index, stamp=now, seq=self.seq["neighbor"],
                               tick=tick, t=t, phase=out.neighbor.phase,
                               signed_torque=_clip(out.neighbor.signed_torque, TORQUE_LIMIT),
                               coupling_offset=out.neighbor.offset)
            self.neighbor_pub.put(encode(nb))
        self.last_sent = (reading, out, tick, fb, nb)
        if self.first_feedback:
            self.first_feedback = False
            log_event(self.log, "first_feedback", now, index=self.spec.index)

    def resend(self, now: float) -> None:
        """The last tick's messages again, with new sequence numbers (duplicates of a tick are ignored)."""
        if self.last_sent is None:
            return
        reading, out, tick, fb, nb = self.last_sent
        self.hw.write(out.motor_angle, out.mode, fb.t, tick)
        self.seq["feedback"] += 1
        if self.feedback_read:
            self.feedback_pub.put(encode(_with(fb, seq=self.seq["feedback"], stamp=now)))
        if nb is not None:
            assert self.neighbor_pub is not None, "only a CPG module has neighbour messages, and their publisher"
            self.seq["neighbor"] += 1
            self.neighbor_pub.put(encode(_with(nb, seq=self.seq["neighbor"], stamp=now)))

    def close(self) -> None:
        if self.session is None:  # a reopen that could not open: nothing is declared
            return
        self.inbox.close()
        if self.feedback_listener is not None:
            self.feedback_listener.undeclare()
        self.feedback_pub.undeclare()
        if self.neighbor_pub is not None:
            self.neighbor_pub.undeclare()
        self.token.undeclare()
        self.hw.close()


def _missed(p: ModuleProcess) -> int:
    return getattr(p, "missed_ticks", 0)


def _clip(value: float, limit: float) -> float:
    return float(min(max(value, -limit), limit))


def _with(msg, **changes):
    return replace_message(msg, **changes)


# -- lockstep -------------------------------------------------------------------------
class LockstepModule:
    """Tick k when its inputs are here (or their wait ran out); see the module docstring.

    A transport.loop controller under the Barrier: ``read`` says whether tick k may run,
    ``update`` is modules.core.update, ``write`` the command and feedback; while waiting,
    ``idle`` re-sends the last tick's outputs every ``--resend`` s.
    """

    def __init__(self, p: ModuleProcess):
        self.p = p
        self.done: int | None = None
        self.done_sync = 0
        self.last_sent = time.monotonic()
        self.missed = {"shape": False, "neighbor": False}
        self.initial: dict | None = None
        self.give_up = math.inf  # when the tick waiting for inputs goes on without them
        #: arrival of the first frame not yet acted on: a module behind its world keeps this wait
        #: when a newer frame comes, so it cannot be starved by frames that come faster than its budget
        self.waiting_since: float | None = None

    def wake_at(self) -> float:
        # before tick 0 there is nothing to re-send: wake for inputs only, not in a busy loop
        return self.give_up if self.done is None else min(self.last_sent + self.p.args.resend, self.give_up)

    def read(self, now: float, late: float):
        p, spec, args = self.p, self.p.spec, self.p.args
        for d in p.inbox.drain():
            p.dispatch(d, now)
        reading = p.hw.peek()
        if reading is not None and self.done is not None and reading.sync != self.done_sync:
            self.done = self.waiting_since = None  # the world's ticks started over (restart, or a re-sync)
        if reading is None or (self.done is not None and reading.tick <= self.done):
            return None
        k = reading.tick
        if spec.is_cpg and self.initial is None:
            self.initial = core.initial_neighbor_messages(spec, reading.t)
        entry = p.rx.shapes.get(k) if spec.is_active else None
        previous, following, have_neighbors = _lockstep_neighbors(p, k, self.initial if k == 0 else None)
        have_shape = entry is not None or not spec.is_active
        if self.waiting_since is None:
            self.waiting_since = reading.received
        waited = now - self.waiting_since
        budget_shape = 0.005 if self.missed["shape"] else args.input_timeout
        budget_nb = 0.005 if self.missed["neighbor"] else args.input_timeout
        ready = (have_shape or waited > budget_shape) and (have_neighbors or waited > budget_nb)
        self.give_up = self.waiting_since + max(0.0 if have_shape else budget_shape,
                                                0.0 if have_neighbors else budget_nb)
        if not ready:
            return None
        self.missed["shape"], self.missed["neighbor"] = not have_shape, not have_neighbors
        if entry is None and spec.is_active:
            entry = p.rx.newest_shape  # late head: the newest state, dead-reckoned from its own time
        shape_msg = entry[0] if entry is not None else None
        shape_age = max(0.0, reading.t - shape_msg.t) if shape_msg is not None else math.inf
        inputs = core.Inputs(t=reading.t, shape_t=reading.t, motor=reading.motor, output=reading.output,
                             shape=shape_msg, shape_age=shape_age, encoder_age=0.0,
                             previous=previous, following=following)
        return reading, inputs

    def update(self, got, now: float):
        reading, inputs = got
        self.p.state, out = core.update(self.p.spec, self.p.state, inputs)
        return reading, inputs, out

    def write(self, done, now: float) -> None:
        reading, inputs, out = done
        self.p.rate.tick(now)
        self.p.publish(reading, inputs, out, reading.tick, now)
        self.done, self.done_sync, self.last_sent, self.give_up = reading.tick, reading.sync, now, math.inf
        self.waiting_since = None

    def idle(self, now: float) -> None:
        if self.done is not None and now - self.last_sent >= self.p.args.resend:
            self.p.resend(now)
            self.last_sent = now


def run_lockstep(p: ModuleProcess, stop: StopFlag) -> None:
    """The lockstep module (LockstepModule) in transport.loop, woken by its inputs."""
    loop.run(LockstepModule(p), loop.Barrier(lambda timeout: p.inbox.wait(timeout)), stop)


def _lockstep_neighbors(p: ModuleProcess, k: int, initial: dict | None):
    """(previous, following, all here) for tick k: the neighbours' messages of tick k-1."""
    spec = p.spec
    if not spec.is_cpg:
        return None, None, True
    found: list[CoreNeighbor | None] = []
    complete = True
    for m in (spec.previous, spec.following):
        if m is None:
            found.append(None)
        elif initial is not None:
            found.append(initial[m])
        else:
            got = p.rx.neighbors.get(m, {}).get(k - 1)
            if got is None:
                complete = False
                newest = p.rx.newest_neighbor.get(m)
                found.append(core_neighbor(newest[0]) if newest is not None else None)
            else:
                found.append(core_neighbor(got[0]))
    return found[0], found[1], complete


# -- realtime -------------------------------------------------------------------------
class RealtimeInputs(msgspec.Struct, frozen=True):
    """What one realtime update acts on, and why it runs (a Struct: one per update)."""

    reading: Any
    inputs: core.Inputs
    shape_id: tuple | None
    shape_age: float
    new_shape: bool
    new_frame: bool
    timer: bool


class RealtimeModule:
    """React to inputs on the wall clock; ages from the senders' stamps (module docstring).

    A new encoder frame -> update and send the motor command at once (encoder -> command);
    a new ShapeState -> update and send the feedback at once (the head's fan-in). With
    neither for 1.5 periods, update on the own clock and send both, so dead reckoning and
    the safe stop still follow the input ages. Feedback goes out at least once a period.
    Outputs are never re-sent for inputs already acted on. A pitch module (a straight joint)
    sends its command, and its feedback with it, when the command changes and every
    ``PITCH_COMMAND_PERIOD`` otherwise (modules.policy.pitch_command_due). A CPG oscillator
    integrates one period per update, so CPG modules act on encoder frames and the timer
    only (the world's frames come once per period). A transport.loop controller under the
    Barrier, whose ``wake_at`` is the timer.
    """

    def __init__(self, p: ModuleProcess):
        self.p = p
        spec = p.spec
        self.fallback = 1.5 * spec.dt
        self.active, self.cpg = spec.is_active, spec.is_cpg
        self.start = self.last_act = self.last_wake = self.last_feedback = time.monotonic()
        self.neighbor_timeout = spec.deadlines.shape_grace
        self.used_shape: tuple | None = None
        self.used_tick: int | None = None
        self.timer_acts = 0
        self.pitch_sent: tuple | None = None  # (mode, angle, when) of a pitch module's last command
        self.reopen_after = getattr(p.args, "reopen_after", 0.0) if p.conf is not None else 0.0
        self.watch = ReopenWatch(self.reopen_after)
        # who sends each input subscribes to what the module sends back
        self.heard_by = {"encoders": p.hw.heard, **({"shape": p.heard} if spec.is_active else {})}
        self.resumed = False
        self.stop: StopFlag | None = None

    def wake_at(self) -> float:
        return self.last_act + self.fallback

    def read(self, now: float, late: float) -> RealtimeInputs | None:
        p, spec = self.p, self.p.spec
        if now - self.last_wake > RESUME_GAP:  # frozen (SIGSTOP) or starved: what waits in the inbox is old
            log_event(p.log, "resumed", now, index=spec.index, gap=now - self.last_wake)
            self.resumed = True
        self.last_wake = now
        for d in p.inbox.drain():
            p.dispatch(d, now)
        reading = p.hw.peek()
        if reading is None:
            self.last_act = now
            return None  # nothing to measure yet: no command, no feedback
        entry = p.rx.newest_shape if self.active else None
        if entry is not None:
            newest = entry[0]
            shape_id: tuple | None = (newest.sender, newest.epoch, newest.seq)
        else:
            shape_id = None
        new_shape = shape_id is not None and shape_id != self.used_shape and not self.cpg
        new_frame = reading.tick != self.used_tick
        timer = now - self.last_act >= self.fallback
        if not (new_shape or new_frame or timer):
            return None
        self.timer_acts += not (new_shape or new_frame)
        shape, shape_age, shape_t = None, math.inf, now - self.start
        if entry is not None:
            shape, arrived = entry
            shape_age = now - arrived
            shape_t = shape.t + shape_age  # the head's time base, carried forward locally
        previous = following = None
        if self.cpg:  # only a CPG module subscribes to its neighbours
            previous, following = self._neighbor(spec.previous, now), self._neighbor(spec.following, now)
        inputs = core.Inputs(t=now - self.start, shape_t=shape_t, motor=reading.motor, output=reading.output,
                             shape=shape, shape_age=shape_age, encoder_age=now - reading.fresh_at,
                             previous=previous, following=following)
        return RealtimeInputs(reading, inputs, shape_id, shape_age, new_shape, new_frame, timer)

    def _neighbor(self, m: int | None, now: float) -> CoreNeighbor | None:
        got = self.p.rx.newest_neighbor.get(m) if m is not None else None
        return core_neighbor(got[0]) if got is not None and now - got[1] <= self.neighbor_timeout else None

    def update(self, got: RealtimeInputs, now: float):
        self.p.state, out = core.update(self.p.spec, self.p.state, got.inputs)
        return got, out

    def write(self, done, now: float) -> None:
        got, out = done
        p, spec = self.p, self.p.spec
        command = got.new_frame or got.timer
        if command:
            p.rate.tick(now)  # the control rate: updates on fresh encoders (or the timer) per second
        if command and not self.active:  # a straight joint: on change, else at PITCH_COMMAND_PERIOD
            command = pitch_command_due((out.mode, out.motor_angle), self.pitch_sent, now)
            if command:
                self.pitch_sent = (out.mode, out.motor_angle, now)
        # the world tick of the reading used: the world refuses a position command made from old encoders
        # feedback at least once a period even with the head silent: a standby head judges by it
        # whether it still reaches the robot (head_planner.process takeover_reason)
        feedback = got.new_shape or got.timer or self.cpg or now - self.last_feedback >= spec.dt
        if not self.active:
            feedback = command  # no head waits for a straight joint's torque: monitoring, at its command rate
        p.publish(got.reading, got.inputs, out, got.reading.tick, now, command=command, feedback=feedback)
        self.used_shape, self.used_tick, self.last_act = got.shape_id, got.reading.tick, now
        if feedback:
            self.last_feedback = now
        if self.reopen_after:  # an input silent for long: a link Zenoh may never restore (docs/faults.md)
            ages = {"encoders": got.inputs.encoder_age, "shape": got.shape_age} if self.active else \
                {"encoders": got.inputs.encoder_age}
            why = self.watch.check(ages, now, self.resumed, p.linked, self.heard_by)
            self.resumed = False
            if why is not None:
                p.reopen(why, ages[why], now, self.stop)
                self.last_wake = time.monotonic()  # the reopen's own time is no freeze

    def idle(self, now: float) -> None:
        pass


def run_realtime(p: ModuleProcess, stop: StopFlag) -> None:
    """The realtime module (RealtimeModule) in transport.loop, woken by its inputs or its timer."""
    m = RealtimeModule(p)
    m.stop = stop
    try:
        loop.run(m, loop.Barrier(lambda timeout: p.inbox.wait(timeout)), stop)
    finally:
        p.missed_ticks = m.timer_acts


# -- entry point ----------------------------------------------------------------------
def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="snake module", description="One SEA module: encoders -> setpoint -> motor.")
    ap.add_argument("--index", type=int, required=True, help="module index, 0 at the head end")
    d = Deadlines()
    g = ap.add_argument_group("faults")
    g.add_argument("--safe-stop", choices=STOP_MODES, default="hold",
                   help="safe stop: hold the angle latched when it began, or go limp (default hold)")
    g.add_argument("--shape-late", type=positive, default=None,
                   help=f"head broadcast older than this (s): dead-reckon the wave "
                        f"(default {LATE_PERIODS} control periods)")
    g.add_argument("--shape-grace", type=positive, default=d.shape_grace,
                   help=f"dead-reckon this long (s), then safe-stop (default {d.shape_grace})")
    g.add_argument("--encoder-timeout", type=positive, default=d.encoder_timeout,
                   help=f"encoders older than this (s): safe stop (default {d.encoder_timeout})")
    g.add_argument("--epoch-silence", type=positive, default=d.epoch_silence,
                   help=f"the followed head's broadcasts silent this long (s): obey a live head of another "
                        f"epoch (default {d.epoch_silence})")
    g.add_argument("--reopen-after", type=non_negative, default=REOPEN_AFTER,
                   help=f"realtime: an input silent this long (s) while the other comes steadily reopens the "
                        f"Zenoh session, then at doubling waits; 0: never (default {REOPEN_AFTER})")
    add_run_arguments(ap, DEFAULT_MODULES)
    add_config_arguments(ap, mode_flag="--zenoh-mode")
    return ap


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    try:
        shape_late = args.shape_late if args.shape_late is not None else LATE_PERIODS / args.rate
        deadlines = Deadlines(shape_late, args.shape_grace, args.encoder_timeout, args.epoch_silence)
        spec = core.make_spec(args.index, args.modules, args.controller, args.overrides, args.initial_phase,
                              args.rate, deadlines=deadlines, stop_mode=args.safe_stop)
        conf = config_from_args(args)
    except (ValueError, ConfigError) as err:
        print(f"snake module: error: {err}", file=sys.stderr)
        return 2
    log = setup_logging(f"module{args.index}", args.verbose)
    stop = StopFlag().install()
    try:
        session = open_raw_session(conf)
    except ConfigError as err:
        print(f"snake module: error: {err}", file=sys.stderr)
        return 2
    p, code = None, 1  # 0 once the loop has ended, 2 for a reopen that could not open
    try:
        p = ModuleProcess(session, spec, args.robot, args, log, conf)
        log.info("up: robot %s, %s, %s at %.0f Hz, %s joint, safe stop %s", args.robot, args.controller,
                 args.mode, args.rate, "active" if spec.is_active else "pitch", spec.stop_mode)
        log_event(log, "up", index=spec.index)
        try:
            (run_lockstep if args.mode == "lockstep" else run_realtime)(p, stop)
        finally:
            p.close()
            log.info("stopped; rejected %s", p.counter.by_reason() or "nothing")
            log_event(log, "stopped", index=spec.index, rejected=p.counter.by_reason(),
                      overflow=p.inbox.overflow, old_epoch=p.rx.old_epoch, missed_ticks=_missed(p),
                      loop_rate_hz=p.rate.rate(), reopens=p.reopens)
        code = 0
    except ConfigError as err:  # a reopen that could not open
        print(f"snake module: error: {err}", file=sys.stderr)
        code = 2
    finally:
        exit_within(log, code)
        last = p.session if p is not None else session
        if last is not None:
            close_session(last)
    return code


if __name__ == "__main__":
    sys.exit(main())
