"""Count rejected messages per key and reason, and log them without flooding the log.

A malformed-message flood must not turn into a logging flood that disturbs
the loop: each key logs at most once per ``log_interval`` seconds, with the
counts accumulated since its last line. Time is an argument.
"""
from __future__ import annotations

import logging
from collections import Counter
from dataclasses import dataclass, field

LOG = logging.getLogger("transport.rejected")

# -- reasons: every dropped message is counted under exactly one ----------------
OVERSIZED = "oversized"
TRUNCATED = "truncated"
MALFORMED = "malformed"  # not msgpack, trailing bytes, bin/ext, bad UTF-8, a non-string map key
NOT_A_MAP = "not_a_map"
WRONG_MESSAGE = "wrong_message"  # "_msg" tag of another (or no) type
WRONG_VERSION = "wrong_version"  # "_msg" tag of this type at another version
MISSING_FIELD = "missing_field"
UNKNOWN_FIELD = "unknown_field"
WRONG_TYPE = "wrong_type"
WRONG_LENGTH = "wrong_length"
NOT_FINITE = "not_finite"
OUT_OF_RANGE = "out_of_range"
BAD_CHOICE = "bad_choice"  # a string outside its choices or pattern
INCONSISTENT = "inconsistent"  # cross-field rule (lengths agree, edges sorted)
WRONG_ROBOT = "wrong_robot"
KEY_MISMATCH = "key_mismatch"  # message's index differs from the key's, or foreign key
REPLAYED = "replayed"  # not newer within the followed incarnation, or another incarnation while it streams

REASONS = (
    OVERSIZED, TRUNCATED, MALFORMED, NOT_A_MAP, WRONG_MESSAGE, WRONG_VERSION,
    MISSING_FIELD, UNKNOWN_FIELD, WRONG_TYPE, WRONG_LENGTH, NOT_FINITE,
    OUT_OF_RANGE, BAD_CHOICE, INCONSISTENT, WRONG_ROBOT, KEY_MISMATCH, REPLAYED,
)


@dataclass
class RejectionCounter:
    """Totals by (key, reason); ``reject`` returns True when it logged a line."""

    log_interval: float = 5.0
    logger: logging.Logger = LOG
    counts: Counter = field(default_factory=Counter)  # (key, reason) -> n
    _last_log: dict = field(default_factory=dict)  # key -> time of its last line
    _unlogged: dict = field(default_factory=dict)  # key -> Counter of reasons since

    def reject(self, key: str, reason: str, now: float, detail: str = "") -> bool:
        self.counts[(key, reason)] += 1
        pending = self._unlogged.setdefault(key, Counter())
        pending[reason] += 1
        last = self._last_log.get(key)
        if last is not None and now - last < self.log_interval:
            return False
        summary = ", ".join(f"{r}={n}" for r, n in sorted(pending.items()))
        self.logger.warning("rejected on %s: %s%s", key, summary, f" (last: {detail})" if detail else "")
        self._last_log[key] = now
        pending.clear()
        return True

    def total(self) -> int:
        return sum(self.counts.values())

    def by_reason(self) -> dict[str, int]:
        """Totals per reason over every key (what HeadStatus.rejected carries)."""
        out: Counter = Counter()
        for (_, reason), n in self.counts.items():
            out[reason] += n
        return dict(out)

    def by_key(self) -> dict[str, int]:
        out: Counter = Counter()
        for (key, _), n in self.counts.items():
            out[key] += n
        return dict(out)
