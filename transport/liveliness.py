"""Who is alive: one liveliness token per process, and a watcher of a robot's tokens.

A token vanishes when its session closes, when the process dies (its socket
closes: seen at once) or when its lease expires (frozen process, cut link:
about ``lease`` later). The watcher's PUT/DELETE events wait in a Zenoh FIFO
(no Python callback, no GIL on Zenoh's threads); ``poll(now)`` applies them
to a pure table on the caller's thread, stamping each change with ``now``.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping

import zenoh

from transport import keys
from transport.session import Subscription

#: Token events are rare; a FIFO (never drops a DELETE) far larger than any
#: robot's process count cannot fill up between polls.
_QUEUE = 1024


def declare_alive(session: zenoh.Session, robot: str, role: str, ident: str | int) -> zenoh.LivelinessToken:
    """This process's token ``snake/<robot>/alive/<role>/<id>``; keep it for the process's life."""
    return session.liveliness().declare_token(keys.alive(robot, role, ident))


@dataclass(frozen=True)
class Presence:
    """One process as last seen: alive or gone, since when (watcher's clock)."""

    role: str
    ident: str
    alive: bool
    since: float


Table = Mapping[tuple[str, str], Presence]


def apply_event(table: Table, role: str, ident: str, alive: bool, now: float) -> dict:
    """The table after a token of (role, ident) appeared (alive) or vanished, at ``now``.

    A repeated event keeps the original ``since``.
    """
    out = dict(table)
    old = out.get((role, ident))
    if old is None or old.alive != alive:
        out[(role, ident)] = Presence(role, ident, alive, now)
    return out


def alive_ids(table: Table, role: str) -> frozenset[str]:
    return frozenset(p.ident for p in table.values() if p.role == role and p.alive)


def alive_modules(table: Table) -> tuple[int, ...]:
    """Indices of live modules, increasing (what HeadStatus.alive carries)."""
    return tuple(sorted(int(i) for i in alive_ids(table, "module")))


class LivelinessWatcher(Subscription):
    """Tracks a robot's tokens (all roles, or one) with history, so existing ones are seen."""

    def __init__(self, session: zenoh.Session, robot: str, role: str | None = None):
        self.robot = keys.robot_name(robot)
        self.table: dict = {}
        self.ignored = 0  # malformed or foreign token keys
        self._sub = session.liveliness().declare_subscriber(
            keys.all_alive(robot, role), zenoh.handlers.FifoChannel(_QUEUE), history=True)

    def poll(self, now: float) -> list[Presence]:
        """Apply queued events at ``now``; return the presences that changed, in order."""
        changed = []
        for _ in range(_QUEUE):
            sample = self._sub.try_recv()
            if sample is None:
                break
            key, alive = str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT
            try:
                info = keys.parse(key, self.robot)
            except keys.BadKey:
                self.ignored += 1
                continue
            if info.ident is None:  # a data key, not a token
                self.ignored += 1
                continue
            before = self.table.get((info.role, info.ident))
            self.table = apply_event(self.table, info.role, info.ident, alive, now)
            after = self.table[(info.role, info.ident)]
            if after is not before:
                changed.append(after)
        return changed

    def alive(self, role: str) -> frozenset[str]:
        return alive_ids(self.table, role)

    def alive_modules(self) -> tuple[int, ...]:
        return alive_modules(self.table)

    def presence(self, role: str, ident: str | int) -> Presence | None:
        return self.table.get((role, str(ident)))
