"""What a module does when its inputs are late: pure functions of ages, ``now`` given.

Shape state late: dead-reckon the travelling wave (the module-side function
advances it from the state's own time) for ``shape_grace`` seconds, then
safe-stop. Encoders late: safe-stop at once (no measurement, no control).
A safe stop holds the angle latched when it began, or goes limp (no torque:
the joint follows the environment), as the deployment chooses (``STOP_MODES``).

Which head to obey (``epoch_to_follow``): the highest epoch heard, until its head has
been silent for ``epoch_silence`` s; then a broadcast of any other epoch is obeyed
again, so a robot taken by a foreign or a healed old head returns to the live one
when that head goes quiet. ``outranks`` is the one epoch comparison.
"""
from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

OK, DEAD_RECKONING, SAFE_STOP, STALE_ENCODERS, STARTING = (
    "ok", "dead_reckoning", "safe_stop", "stale_encoders", "starting")
HOLDING = frozenset({SAFE_STOP, STALE_ENCODERS, STARTING})
#: what a safe stop does: hold the latched angle, or go limp (starting always holds)
STOP_MODES = ("hold", "limp")
STOPPED = frozenset({SAFE_STOP, STALE_ENCODERS})


#: a broadcast this many control periods old is late (the `snake module` default of shape_late):
#: a fixed 7.5 ms would call every broadcast to a 100 Hz module late before the next one is due
LATE_PERIODS = 1.5


@dataclass(frozen=True)
class Deadlines:
    """Input ages (s) past which a module changes what it does."""

    shape_late: float = 0.0075  # older than this: dead reckoning (LATE_PERIODS at 200 Hz)
    shape_grace: float = 0.25  # dead reckoning this long, then safe stop
    encoder_timeout: float = 0.05  # encoders older than this: safe stop
    # the followed epoch's head silent this long: obey a live lower epoch; above shape_grace (a late
    # broadcast is not a lost head), below the 0.5 s in which a forged epoch may hold a module
    epoch_silence: float = 0.4


#: what a module does with a head's broadcast (epoch_to_follow)
SAME_EPOCH, NEW_EPOCH, FALLBACK_EPOCH, IGNORE_EPOCH = "same", "new_epoch", "fallback_epoch", "old_epoch"


def outranks(epoch: int, followed: int) -> bool:
    """Does a broadcast of ``epoch`` take the robot from the head of ``followed``? (The one place
    an epoch is compared with another.)"""
    return epoch > followed


def epoch_to_follow(followed: int, followed_heard: float | None, epoch: int, now: float, silence: float) -> str:
    """What a module following ``followed`` (last heard at ``followed_heard``; None: never) does with
    a broadcast of ``epoch`` arriving at ``now``: SAME_EPOCH, NEW_EPOCH (it outranks the followed one),
    FALLBACK_EPOCH (a lower or rival epoch, obeyed because the followed head has been silent for
    ``silence`` s) or IGNORE_EPOCH. Pure: times are arguments, in any one clock."""
    if epoch == followed:
        return SAME_EPOCH
    if outranks(epoch, followed):
        return NEW_EPOCH
    if followed_heard is None or now - followed_heard >= silence:
        return FALLBACK_EPOCH
    return IGNORE_EPOCH


def module_status(shape_age: float, encoder_age: float, deadlines: Deadlines, needs_shape: bool = True) -> str:
    """The module's status from the ages of its inputs (inf = never received)."""
    if not encoder_age <= deadlines.encoder_timeout:
        return STALE_ENCODERS
    if not needs_shape:
        return OK
    if math.isinf(shape_age):
        return STARTING
    if shape_age > deadlines.shape_grace:
        return SAFE_STOP
    if shape_age > deadlines.shape_late:
        return DEAD_RECKONING
    return OK


def hold_angle(status: str, previous_status: str, latched: float | None, output_angle: float | None,
               last_command: float) -> float | None:
    """The angle a holding module keeps: latched on entering the hold, None when not holding.

    Latched from the joint's own angle when it is known (encoders fresh), else
    from the last command, so a hold never chases a pushed or unknown angle.
    """
    if status not in HOLDING:
        return None
    if latched is not None and previous_status in HOLDING:
        return latched
    if status != STALE_ENCODERS and output_angle is not None:
        return output_angle
    return last_command


def command_mode(status: str, stop_mode: str) -> str:
    """The motor mode for a status: position while controlling, else hold, or limp in a safe stop."""
    if status not in HOLDING:
        return "position"
    return "limp" if stop_mode == "limp" and status in STOPPED else "hold"


#: s between a pitch module's unchanged commands (realtime): well inside the world's 0.25 s
#: stale-command limit, a tenth of the messages a straight joint would otherwise send
PITCH_COMMAND_PERIOD = 0.1


def pitch_command_due(command: tuple[str, float], last: tuple[str, float, float] | None, now: float,
                      period: float = PITCH_COMMAND_PERIOD) -> bool:
    """Does a pitch module send ``command`` (mode, angle) now? When it differs from the last
    sent one ``last`` (mode, angle, sent at), or that is ``period`` s old.

    A pitch joint of a planar gait holds one angle for minutes; the motor keeps its last
    command, so repeating it every frame only loads the network and the world.
    """
    return last is None or command != last[:2] or now - last[2] >= period


#: s: the longest wait between session reopens while an input stays silent
REOPEN_MAX_WAIT = 30.0
#: s: an input at most this old counts as steadily heard
STEADY_AGE = 0.1
#: s: how long every other input must have been steadily heard before a reopen
STEADY_FOR = 0.5
#: s: how long a silent input must come steadily to count as back (not a closing link's backlog)
RETURN_FOR = 0.2


@dataclass
class ReopenWatch:
    """When to reopen the Zenoh session (realtime modules); ``check`` is given the time.

    One input older than ``after`` while every other one has come steadily (no gap over
    STEADY_AGE) for STEADY_FOR is a link to one sender that Zenoh did not restore: a new session
    brings fresh links and declarations. With every input silent it reopens only after the
    session lost every link for a lease (the module was cut off) and has had one again for
    STEADY_FOR, and no input came for a lease: Zenoh restored its own link, but nothing comes.
    An input silent for more than a lease also reopens once its sender's subscription to what
    the module sends back (the world's to its commands, the head's to its feedback) has not
    matched for STEADY_FOR: after a partition Zenoh may report its links all along and never
    declare that subscription again (docs/faults.md), while a lossy link keeps its declarations.
    Nothing else reopens: not a lossy link, which keeps some of its links (a close there blocks
    about 10 s, eclipse-zenoh/zenoh#2675), not the moments after a freeze. The wait since
    the last reopen doubles with each one that brought nothing back, up to REOPEN_MAX_WAIT: a
    sender that is really gone costs a reopen now and then, not a churn. An input silent for
    more than ``after`` / 2 (the 1 s link lease, at the defaults) is back once it has come
    steadily for RETURN_FOR: a link whose lease runs out just after a cut ends delivers its
    backlog at once and then closes (docs/faults.md), and that does not restart the silence.
    """

    after: float
    attempts: int = 0
    last: float = -math.inf  # when the session was last reopened
    steady_since: dict = field(default_factory=dict)  # input -> since when it has come steadily
    silent_since: dict = field(default_factory=dict)  # input -> its last arrival before a gap
    cut_off: bool = False  # in this silence the session had no link at all for a lease: a partition
    unlinked_since: float | None = None
    linked_since: float | None = None  # linked again since, in this silence
    unheard_since: dict = field(default_factory=dict)  # input -> since when, silent, its sender does not subscribe

    @property
    def lease(self) -> float:
        """s: half of ``after``; the link lease at the defaults (modules.process REOPEN_AFTER)."""
        return self.after / 2.0

    def check(self, ages: dict[str, float], now: float, resumed: bool = False,
              linked=lambda: True, heard_by: Mapping[str, Callable[[], bool]] | None = None) -> str | None:
        """The input to reopen for, or None. ``ages``: input -> s since it last came (inf: never
        yet, a start-up, not a lost link); ``resumed``: the process was just frozen or starved;
        ``linked()``: the session has a link to some peer now (asked while every input is silent);
        ``heard_by``: input -> whether its sender subscribes to the module now (asked while it is silent)."""
        if not (resumed or self.silent_since or self.unheard_since or self.cut_off
                or self.unlinked_since is not None or self.linked_since is not None):
            # The steady case, on every update: every input at most STEADY_AGE and lease old and none
            # lost, nothing pending. The full pass below would only note when each began coming.
            lease, after, steady_since = self.lease, self.after, self.steady_since
            for name, age in ages.items():
                if not (age <= STEADY_AGE and age <= lease and now - (now - age) <= after):
                    break
            else:
                for name in ages:
                    if name not in steady_since:
                        steady_since[name] = now
                self.attempts = 0
                return None
        return self._check_all(ages, now, resumed, linked, heard_by)

    def _check_all(self, ages: dict[str, float], now: float, resumed: bool, linked,
                   heard_by: Mapping[str, Callable[[], bool]] | None) -> str | None:
        """``check`` without its steady-case shortcut (the same result and state in that case)."""
        heard = {name: age for name, age in ages.items() if math.isfinite(age)}
        for name, age in heard.items():
            if resumed or age > STEADY_AGE:
                self.steady_since.pop(name, None)
            else:
                self.steady_since.setdefault(name, now)
            if resumed:  # the process itself was away: the ages alone tell
                self.silent_since.pop(name, None)
            elif age > STEADY_AGE:
                self.silent_since.setdefault(name, now - age)
            elif name in self.silent_since and (now - age - self.silent_since[name] < self.lease
                                                or now - self.steady_since.get(name, now) >= RETURN_FOR):
                self.silent_since.pop(name)  # back: a gap shorter than the lease closed no link
        self._track_links(heard, now, resumed, linked)
        subscribed = heard_by or {}
        for name, age in heard.items():
            if resumed or age <= self.lease or name not in subscribed or subscribed[name]():
                self.unheard_since.pop(name, None)
            elif now - self.unheard_since.setdefault(name, now) >= STEADY_FOR:
                return self._attempt(now, name)  # its sender silent, and no longer subscribed to us
        if (self.cut_off and self.linked_since is not None and now - self.linked_since >= STEADY_FOR
                and all(age > self.lease for age in heard.values())):
            return self._attempt(now, next(iter(heard)))  # linked again, and nothing comes for a lease
        lost = [name for name, age in heard.items() if now - self.silent_since.get(name, now - age) > self.after]
        if not lost:
            self.attempts = 0
            return None
        silent = [name for name in lost if heard[name] > STEADY_AGE]  # not while one is coming back
        if not silent:
            return None
        others = [name for name in heard if name not in lost]
        if not others:
            return None  # every input lost: the module's own link, Zenoh's to restore (but above)
        if any(now - self.steady_since.get(name, now) < STEADY_FOR for name in others):
            return None
        return self._attempt(now, silent[0])

    def _attempt(self, now: float, why: str) -> str | None:
        """``why`` if the wait since the last reopen is over (it doubles with each one)."""
        if now - self.last <= min(self.after * 2.0 ** self.attempts, REOPEN_MAX_WAIT):
            return None
        self.attempts, self.last = self.attempts + 1, now
        return why

    def _track_links(self, heard: dict, now: float, resumed: bool, linked) -> None:
        """Did the session lose every link for a lease while every input was silent (cut off, as
        in a partition; a lossy link keeps some), and since when has it a link again? Until
        every input has come steadily for a lease: the links a heal brings back may deliver for
        a moment and then close (docs/faults.md)."""
        if resumed or not heard or all(now - self.steady_since.get(name, now) >= self.lease for name in heard):
            self.cut_off, self.unlinked_since, self.linked_since = False, None, None
        elif all(age > STEADY_AGE for age in heard.values()):
            if not linked():
                self.unlinked_since = now if self.unlinked_since is None else self.unlinked_since
                self.linked_since = None
            else:
                if self.unlinked_since is not None and now - self.unlinked_since >= self.lease:
                    self.cut_off = True
                self.unlinked_since = None
                self.linked_since = now if self.linked_since is None else self.linked_since
