"""The other heads a head hears: whom a standby follows, when it takes over and with which
epoch, and when an active head steps down. Pure: arrival times and ``now`` are arguments.

A head is a stream of broadcasts (sender, incarnation), not one message. The newest
broadcast of each stream is kept; a stream silent for ``FORGET_AFTER`` is forgotten, so one
forged broadcast, or a burst, counts only for that long, whatever its epoch:

- a standby takes over only when no other head speaks (no live stream's newest broadcast
  is younger than the takeover age, or every one that is belongs to a head whose token
  went), from the newest broadcast it heard;
- its claim is one more than the highest epoch still live (saturating at 2^64-1), so an
  epoch from a stream that stopped does not raise it after the stream is forgotten;
- an active head steps down only for a stream of a higher epoch whose last two broadcasts
  are recent (it still speaks, and one stray, or two far apart, is no rival) and that a
  module's fresh feedback names (a head the robot cannot hear is no rival).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Collection, Mapping, Protocol

from transport.messages import UINT64_MAX

#: s: a stream this quiet is forgotten; the modules' default --epoch-silence
#: (modules.policy.Deadlines), so a claim counts the epochs that the modules may still obey
FORGET_AFTER = 0.4
#: streams kept at most (invented senders and incarnations cost one each); the oldest go first
MAX_STREAMS = 64
#: s: a standby trusts a vanished head token only if it heard the modules this recently
TOKEN_WITNESS_AGE = 0.5


class Broadcast(Protocol):
    @property
    def sender(self) -> str: ...
    @property
    def inc(self) -> int: ...
    @property
    def epoch(self) -> int: ...


@dataclass(frozen=True)
class Stream:
    msg: Broadcast  # its newest broadcast (by effective arrival)
    at: float  # that broadcast's effective arrival
    heard: int  # broadcasts heard from it
    previous: float | None = None  # the effective arrival of the one heard before the newest


@dataclass(frozen=True)
class Heads:
    """The other heads' streams, by (sender, incarnation)."""

    streams: Mapping[tuple[str, int], Stream] = field(default_factory=lambda: MappingProxyType({}))
    #: the newest broadcast ever heard, kept after its stream is forgotten: what a standby continues
    #: from when the head it followed died longer ago than FORGET_AFTER
    last: Stream | None = None


def live(heads: Heads, now: float) -> list[Stream]:
    """Streams heard within FORGET_AFTER."""
    return [s for s in heads.streams.values() if now - s.at <= FORGET_AFTER]


def hear(heads: Heads, msg: Broadcast, at: float, now: float) -> Heads:
    """Heads after ``msg`` arrived (effective arrival ``at``): forgotten streams dropped, at most
    MAX_STREAMS kept."""
    key = (msg.sender, msg.inc)
    kept = {(s.msg.sender, s.msg.inc): s for s in live(heads, now)}
    old = kept.get(key)
    if old is None:
        kept[key] = Stream(msg, at, 1)
    else:  # a reordered older broadcast counts as heard but is not the newest
        kept[key] = (Stream(msg, at, old.heard + 1, old.at) if at >= old.at
                     else Stream(old.msg, old.at, old.heard + 1, max(at, old.previous or at)))
    last = kept[key] if heads.last is None or kept[key].at >= heads.last.at else heads.last
    if len(kept) > MAX_STREAMS:
        newest = sorted(kept.items(), key=lambda kv: kv[1].at)[-MAX_STREAMS:]
        kept = dict(newest)
    return Heads(MappingProxyType(kept), last)


def top_epoch(heads: Heads, now: float) -> int:
    """The highest epoch still live, -1 with none."""
    return max((s.msg.epoch for s in live(heads, now)), default=-1)


def newest(heads: Heads, now: float) -> Stream | None:
    """The head that spoke last: the live stream heard last, else the last broadcast ever heard."""
    return max(live(heads, now), key=lambda s: s.at, default=heads.last)


def claim(own: int, heads: Heads, now: float) -> int:
    """A takeover's epoch: above its own and every live one, never past the wire's range."""
    return min(max(own, top_epoch(heads, now)) + 1, UINT64_MAX)


def reaches_robot(witness_ages: tuple[float, ...], within: float) -> bool:
    """Most witness modules' feedback is at most ``within`` s old (inf: never heard)."""
    return 2 * sum(1 for a in witness_ages if a <= within) > len(witness_ages)


def takeover_reason(heads: Heads, now: float, limit: float, gone: frozenset[str],
                    witness_ages: tuple[float, ...]) -> str | None:
    """Why a standby takes over now ("token", "age"), or None.

    None while any live stream of a head whose token has not gone (``gone``: senders whose
    token was seen and went) broadcast within ``limit``: someone is in charge. "token": the
    head that spoke last has lost its token and the witnesses were heard within
    TOKEN_WITNESS_AGE (a token goes with the lease, >= 1 s, when we are the one cut off).
    "age": no head spoke for ``limit`` while the witnesses still answer within it, so a
    standby cut off from everyone does not start a rival (split brain).
    """
    if any(now - s.at <= limit and s.msg.sender not in gone for s in live(heads, now)):
        return None
    last = newest(heads, now)
    if last is None:  # no head heard yet: nothing to continue from
        return None
    if last.msg.sender in gone and reaches_robot(witness_ages, TOKEN_WITNESS_AGE):
        return "token"
    if now - last.at > limit and reaches_robot(witness_ages, limit):
        return "age"
    return None


def rival(heads: Heads, own: int, now: float, limit: float, followed: Collection[int]) -> Stream | None:
    """A stream an active head of epoch ``own`` steps down for: a higher epoch whose last two
    broadcasts are at most ``limit`` s old, so two strays far apart are no rival, and that a
    module follows (``followed``: the epochs the modules' fresh feedback names), so a head the
    robot cannot hear is no rival; the highest such."""
    found = [s for s in live(heads, now) if s.msg.epoch > own and s.msg.epoch in followed
             and s.previous is not None and now - s.previous <= limit]
    return max(found, key=lambda s: (s.msg.epoch, s.at), default=None)


def witness_ages(arrivals: Mapping[int, float], witnesses: tuple[int, ...], now: float) -> tuple[float, ...]:
    """Each witness module's feedback age (inf: never heard)."""
    return tuple(now - arrivals[m] if m in arrivals else math.inf for m in witnesses)
