"""How old is an input, and is it too old to act on? Pure: ``now`` is always an argument.

The lease only notices a dead link after up to a second; a frozen process or
a partition that keeps the socket open is only seen by the age of its data.
So every input is checked against a deadline, with hysteresis on recovery
(PX4's Hysteresis pattern): going stale is immediate once the deadline
passes, becoming fresh again needs ``recover_after`` seconds of continuous
fresh data, so a flapping link does not flap the controller.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import msgspec

#: Staleness, NewerGate and DelayBaseline are frozen Structs: a new one per message, copied in C.
_replace = msgspec.structs.replace


class Staleness(msgspec.Struct, frozen=True):
    """Freshness of one input stream; update with :meth:`seen`, query with ``now``.

    ``timeout``: data older than this is stale (s). ``recover_after``: after a
    stale spell, data must keep arriving (gaps < timeout) this long before the
    input counts as fresh again (s). Time may be wall, monotonic or sim time,
    as long as one stream uses one clock.
    """

    timeout: float
    recover_after: float = 0.0
    last_seen: float | None = None
    fresh_since: float | None = None  # start of the current unbroken run of data

    def __post_init__(self):
        if not (self.timeout > 0 and math.isfinite(self.timeout)):
            raise ValueError(f"timeout must be positive and finite, got {self.timeout}")
        if not (self.recover_after >= 0 and math.isfinite(self.recover_after)):
            raise ValueError(f"recover_after must be >= 0, got {self.recover_after}")

    def seen(self, now: float) -> "Staleness":
        """The state after data arrived at ``now``."""
        broken = self.last_seen is None or now - self.last_seen > self.timeout
        return _replace(self, last_seen=now, fresh_since=now if broken else self.fresh_since)

    def age(self, now: float) -> float:
        """Seconds since the last data (inf if none yet; never negative)."""
        if self.last_seen is None:
            return math.inf
        return max(0.0, now - self.last_seen)

    def is_stale(self, now: float) -> bool:
        """True if no data, data older than ``timeout``, or still recovering."""
        if self.fresh_since is None or self.age(now) > self.timeout:
            return True
        return now - self.fresh_since < self.recover_after

    def is_fresh(self, now: float) -> bool:
        return not self.is_stale(now)


#: s: a gate that accepted nothing for this long takes the next message, whatever it is (re-sync).
GATE_QUIET = 0.25


class NewerGate(msgspec.Struct, frozen=True):
    """Accept a stream's messages only if newer (``seq``, ``tick``) within the followed incarnation.

    Rules, ``now`` the receiver's clock:

    1. the first message is accepted and its incarnation ``inc`` followed;
    2. within the followed incarnation, a value is accepted only if greater than the last accepted;
    3. a message of another incarnation, or not newer, is refused while the followed one streams;
    4. once nothing was accepted for ``quiet`` s, the next message that is not an exact duplicate
       of the last accepted (same incarnation and value) is accepted and followed: a restarted
       sender (new incarnation, seq from 0) rejoins, and an extreme value (seq or tick 2^64-1, from
       anyone) holds the gate at most ``quiet`` s against the steady stream it pushed aside.

    ``refused`` counts rule-3 refusals (callers also count them as ``replayed``).
    """

    quiet: float = GATE_QUIET
    inc: int | None = None
    last: int | None = None
    last_time: float | None = None
    refused: int = 0

    def accepts(self, inc: int, value: int, now: float) -> bool:
        if self.last is None or self.last_time is None:
            return True
        if inc == self.inc and value > self.last:
            return True
        if now - self.last_time >= self.quiet:
            return not (inc == self.inc and value == self.last)
        return False

    def is_duplicate(self, inc: int, value: int) -> bool:
        """The last accepted value again (a resend of the same tick): not a refusal."""
        return inc == self.inc and value == self.last

    def accept(self, inc: int, value: int, now: float) -> "NewerGate":
        """The gate after accepting ``value`` of ``inc`` at ``now`` (call only if :meth:`accepts`)."""
        return _replace(self, inc=inc, last=value, last_time=now)

    def refuse(self) -> "NewerGate":
        return _replace(self, refused=self.refused + 1)

    def reset(self) -> "NewerGate":
        return _replace(self, inc=None, last=None, last_time=None)


class DelayBaseline(msgspec.Struct, frozen=True):
    """How late a message is, from its sender's ``stamp``, without synchronized clocks.

    A message's arrival time says nothing about its age when it waited in a
    socket buffer (a resumed process reads seconds-old samples in one burst; a
    healed TCP link delivers its retransmission backlog). Its ``stamp`` does,
    but on the sender's clock. So each sender's ``arrival - stamp`` is tracked
    as a baseline, the smallest seen (one-way delay plus clock offset), allowed
    to rise by ``drift`` s per s so that drifting clocks cannot make every
    message look late. ``excess`` is how much later than that baseline a
    message came; ``effective_arrival`` is when it would have arrived on time,
    so ``now - effective_arrival`` is the input's true age. Pure: ``now`` is an
    argument. One baseline per sender and incarnation (a standby head, or a
    restarted process, has another clock).
    """

    drift: float = 1e-4
    #: s: the baseline drops at once by at most this; a larger drop must be confirmed
    max_step: float = 0.02
    #: s: how long samples must agree (within max_step) on a larger drop before it is adopted
    confirm: float = 0.25
    baseline: float | None = None
    updated: float | None = None
    pending: float | None = None  # a much lower sample, waiting for confirmation
    pending_since: float | None = None

    def seen(self, stamp: float, now: float) -> "DelayBaseline":
        """The baseline after a message stamped ``stamp`` arrived at ``now``.

        A stamp far in the future (a forged or foreign message, stamp 1e9) would lower the
        baseline by as much and make every later message look that late; so a drop larger than
        ``max_step`` is adopted only once samples have agreed on it for ``confirm`` s (a sender
        whose first messages came late). Such a message itself counts as on time (excess 0).
        """
        sample = now - stamp
        if self.baseline is None:
            return _replace(self, baseline=sample, updated=now)
        elapsed = 0.0 if self.updated is None else max(0.0, now - self.updated)
        allowed = self.baseline + self.drift * elapsed
        if sample >= allowed - self.max_step:
            return _replace(self, baseline=min(sample, allowed), updated=now)
        if self.pending is not None and self.pending_since is not None and abs(sample - self.pending) <= self.max_step:
            if now - self.pending_since >= self.confirm:
                return _replace(self, baseline=sample, updated=now, pending=None, pending_since=None)
            return _replace(self, baseline=allowed, updated=now, pending=min(sample, self.pending))
        return _replace(self, baseline=allowed, updated=now, pending=sample, pending_since=now)

    def excess(self, stamp: float, now: float) -> float:
        """Seconds later than the baseline (0 on time; call after :meth:`seen`)."""
        if self.baseline is None:
            return 0.0
        return max(0.0, (now - stamp) - self.baseline)

    def effective_arrival(self, stamp: float, now: float) -> float:
        return now - self.excess(stamp, now)


@dataclass
class Baselines:
    """DelayBaseline per sender key; ``arrival(key, stamp, now)`` updates and returns the effective arrival."""

    drift: float = 1e-4
    by_key: dict = field(default_factory=dict)

    def arrival(self, key, stamp: float, now: float) -> float:
        b = self.by_key.get(key) or DelayBaseline(self.drift)
        b = b.seen(stamp, now)
        self.by_key[key] = b
        return b.effective_arrival(stamp, now)

    def forget(self, key) -> None:
        self.by_key.pop(key, None)
