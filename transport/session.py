"""Open a session, publish control streams, receive only the newest valid message.

Every process: ``add_config_arguments(parser)``, then
``with open_session(config_from_args(args)) as session: ...``. Control
publishers are express, REAL_TIME priority, congestion DROP; control
subscribers keep only the newest sample (``RingChannel(1)`` for one key, the
newest per key for wildcards), so a loop never works through a backlog. The
``Decoder`` turns raw payloads into messages strictly and counts what it drops.

Threads: no Python callback on the data path. Samples wait in Zenoh's
Rust-side ring channels, so the network threads never contend for the GIL
with a busy control loop (measured: a Python callback subscriber read by a
spinning loop had a 5.8 ms median round trip, the GIL switch interval; a
ring channel 0.24 ms). Decoding happens on the caller's thread in
``take(now)``, so the control loop decides when to spend the time.
"""
from __future__ import annotations

import contextlib
import logging
from dataclasses import dataclass, field
from typing import Any, Iterator

import msgspec
import zenoh

from transport import keys, protocol
from transport.config import (  # re-exported: the one factory lives here for callers
    ConfigError, SessionSettings, add_config_arguments, build_config, clean_zenoh_error,
    config_from_args, free_tcp_endpoint, summary,
)
from transport.rejections import RejectionCounter
from transport.messages import DEFAULT_MAX_BYTES, MessageError, decode
from transport.rejections import KEY_MISMATCH, OVERSIZED, REPLAYED, WRONG_ROBOT
from transport.staleness import GATE_QUIET, NewerGate

ENCODING = "application/msgpack"
_MAX_GATES = 4096

__all__ = [
    "ConfigError", "SessionSettings", "add_config_arguments", "build_config", "config_from_args",
    "free_tcp_endpoint", "summary", "open_session", "declare_control_publisher",
    "declare_status_publisher", "latest_value_subscriber", "latest_per_key_subscriber",
    "RawSample", "LatestValue", "LatestPerKey", "Decoder", "Decoded",
]


@contextlib.contextmanager
def open_session(config: zenoh.Config) -> Iterator[zenoh.Session]:
    """A session that is closed on exit (an unclosed one can hang the interpreter)."""
    session = open_raw_session(config)
    try:
        yield session
    finally:
        close_session(session)


def open_raw_session(config: zenoh.Config) -> zenoh.Session:
    """zenoh.open, with a ConfigError for what it refuses; the caller closes it (close_session)."""
    try:
        return zenoh.open(config)
    except zenoh.ZError as exc:  # e.g. the listen port is taken
        raise ConfigError(f"cannot open session: {clean_zenoh_error(exc)}") from None


def close_session(session: zenoh.Session) -> None:
    try:
        session.close()
    except zenoh.ZError as exc:  # e.g. "close operation timed out" on a lossy link: nothing left to do
        logging.getLogger("transport.session").warning("session close: %s", clean_zenoh_error(exc))


def declare_control_publisher(session: zenoh.Session, key: str) -> zenoh.Publisher:
    """Publisher for a control stream: no batching, highest data priority, drop if congested."""
    return session.declare_publisher(
        key, encoding=ENCODING, express=True, priority=zenoh.Priority.REAL_TIME,
        congestion_control=zenoh.CongestionControl.DROP,
    )


def matching(status) -> bool:
    """A publisher's MatchingStatus as a bool: does a subscriber match its key now (zenoh-python
    returns the struct; its stub says bool)."""
    return bool(getattr(status, "matching", status))


def declare_status_publisher(session: zenoh.Session, key: str) -> zenoh.Publisher:
    """Publisher for status streams: batched, default priority, drop if congested."""
    return session.declare_publisher(key, encoding=ENCODING,
                                     congestion_control=zenoh.CongestionControl.DROP)


class RawSample(msgspec.Struct, frozen=True):
    """A payload as received; ``oversize`` > 0 means it was too big and not copied (a Struct: one per
    sample, made on Zenoh's callback thread, at a seventh of a frozen dataclass's cost)."""

    key: str
    payload: bytes
    oversize: int = 0


def _raw(sample: zenoh.Sample, max_bytes: int) -> RawSample:
    key = str(sample.key_expr)
    size = len(sample.payload)
    if size > max_bytes:
        return RawSample(key, b"", size)
    return RawSample(key, sample.payload.to_bytes())


class Subscription:
    """Owns one Zenoh subscriber (``_sub``, or a wrapper that overrides ``close``): ``close()``
    undeclares it; a context manager that closes."""

    _sub: Any

    def close(self) -> None:
        self._sub.undeclare()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class LatestValue(Subscription):
    """Subscriber on ``RingChannel(1)``: ``take()`` gives the newest sample since the last call."""

    def __init__(self, session: zenoh.Session, key: str, max_bytes: int = DEFAULT_MAX_BYTES):
        self.key = key
        self.max_bytes = max_bytes
        self._sub = session.declare_subscriber(key, zenoh.handlers.RingChannel(1))

    def take(self) -> list[RawSample]:
        """At most one sample, never blocks."""
        sample = self._sub.try_recv()
        return [] if sample is None else [_raw(sample, self.max_bytes)]


class LatestPerKey(Subscription):
    """Wildcard subscriber giving the newest sample of each key (e.g. all feedback).

    One ``RingChannel(1)`` would keep one module's feedback and drop the
    others'. This keeps the newest ``capacity`` samples of all keys in Zenoh's
    Rust-side ring (no Python callback: the network thread never waits for the
    GIL, and a flood is dropped there, not in our loop) and ``take()`` reduces
    them to the newest per key. Size ``capacity`` to a few samples per key per
    loop period; ``take()`` does at most ``capacity`` receives.
    """

    def __init__(self, session: zenoh.Session, key: str, max_bytes: int = DEFAULT_MAX_BYTES,
                 capacity: int = 256):
        self.key = key
        self.max_bytes = max_bytes
        self.capacity = capacity
        self._sub = session.declare_subscriber(key, zenoh.handlers.RingChannel(capacity))

    def take(self) -> list[RawSample]:
        """The newest sample of every key that received one since the last call."""
        newest: dict[str, zenoh.Sample] = {}
        for _ in range(self.capacity):
            sample = self._sub.try_recv()
            if sample is None:
                break
            newest[str(sample.key_expr)] = sample
        return [_raw(sample, self.max_bytes) for sample in newest.values()]


def latest_value_subscriber(session: zenoh.Session, key: str,
                            max_bytes: int = DEFAULT_MAX_BYTES) -> LatestValue:
    return LatestValue(session, key, max_bytes)


def latest_per_key_subscriber(session: zenoh.Session, key: str, max_bytes: int = DEFAULT_MAX_BYTES,
                              capacity: int = 256) -> LatestPerKey:
    return LatestPerKey(session, key, max_bytes, capacity)


@dataclass
class Decoder:
    """Strict decoding for one robot: bytes -> message or None, every drop counted by reason.

    On top of the schema checks: the key must be this robot's and carry
    ``message`` (or any type, chosen from the key, if ``message`` is None);
    the message's ``robot`` must match and its ``index`` equal the key's; with
    ``check_replay``, one :class:`~transport.staleness.NewerGate` per key follows one
    incarnation of its sender and its ``seq`` must increase within it; a refusal counts as
    ``replayed`` (logged at most once per key per 5 s, and in ``counter``), and ``refused_live``
    counts those of a key whose followed stream is live.
    """

    robot: str
    message: type | None = None
    counter: RejectionCounter = field(default_factory=RejectionCounter)
    max_bytes: int = DEFAULT_MAX_BYTES
    check_replay: bool = True
    replay_reset_after: float = GATE_QUIET
    refused_live: int = 0
    _gates: dict = field(default_factory=dict)
    _keys: dict = field(default_factory=dict)

    def __post_init__(self):
        keys.robot_name(self.robot)

    def decode(self, raw: RawSample, now: float) -> Any | None:
        try:
            msg = self._decode(raw, now)
        except MessageError as exc:
            self.counter.reject(raw.key, exc.reason, now, exc.detail)
            return None
        return msg

    def _key_meaning(self, key: str) -> tuple:
        """(KeyInfo, message type) of a key, or the MessageError it earns; memoized per key.

        Parsing a key costs about as much as decoding the payload; a robot has few
        keys, and a flood of invented ones only clears the memo.
        """
        meaning = self._keys.get(key)
        if meaning is None:
            try:
                info = keys.parse(key)
                if info.robot != self.robot:
                    raise MessageError(WRONG_ROBOT, f"key of robot {info.robot!r}")
                meaning = (info, protocol.message_for_key(key))
            except keys.BadKey as exc:
                meaning = MessageError(KEY_MISMATCH, str(exc))
            except MessageError as exc:
                meaning = exc
            if len(self._keys) >= _MAX_GATES:
                self._keys.clear()
            self._keys[key] = meaning
        if isinstance(meaning, MessageError):
            raise MessageError(meaning.reason, meaning.detail)
        return meaning

    def _decode(self, raw: RawSample, now: float) -> Any:
        info, expected = self._key_meaning(raw.key)
        if self.message is not None and expected is not self.message:
            raise MessageError(KEY_MISMATCH, f"{raw.key} carries {expected.__name__}, not {self.message.__name__}")
        if raw.oversize:
            raise MessageError(OVERSIZED, f"{raw.oversize} bytes > {self.max_bytes}")
        msg = decode(raw.payload, expected, self.max_bytes)
        if msg.robot != self.robot:
            raise MessageError(WRONG_ROBOT, f"message of robot {msg.robot!r} on {raw.key}")
        if info.index is not None and getattr(msg, "index", info.index) != info.index:
            raise MessageError(KEY_MISMATCH, f"index {msg.index} on the key of module {info.index}")
        if self.check_replay:
            self._check_sequence(raw.key, msg, now)
        return msg

    def _check_sequence(self, key: str, msg: Any, now: float) -> None:
        # One gate per key and head sender id (two heads share the shape key; epochs are judged by
        # the receiver), so an invented sender id costs a gate, never a lock-out of the real one.
        stream = (key, getattr(msg, "sender", None))
        gate = self._gates.get(stream) or NewerGate(self.replay_reset_after)
        if not gate.accepts(msg.inc, msg.seq, now):
            self._gates[stream] = gate.refuse()
            self.refused_live += 1
            if msg.inc != gate.inc:
                raise MessageError(REPLAYED, f"incarnation {msg.inc:#x} while {gate.inc:#x} streams")
            raise MessageError(REPLAYED, f"seq {msg.seq} <= {gate.last}")
        if stream not in self._gates and len(self._gates) >= _MAX_GATES:
            self._gates.clear()  # a flood of invented senders must not grow memory
        self._gates[stream] = gate.accept(msg.inc, msg.seq, now)

    def forget(self, key: str) -> None:
        """Drop the sequence history of a key's senders (e.g. its process restarted)."""
        for stream in [s for s in self._gates if s[0] == key]:
            del self._gates[stream]


class Decoded(Subscription):
    """A subscriber (LatestValue or LatestPerKey) seen through a Decoder: valid messages only."""

    def __init__(self, source: LatestValue | LatestPerKey, decoder: Decoder):
        self.source = source
        self.decoder = decoder

    def take(self, now: float) -> dict[str, Any]:
        """key -> newest valid message of that key since the last call (rejects counted)."""
        out = {}
        for raw in self.source.take():
            msg = self.decoder.decode(raw, now)
            if msg is not None:
                out[raw.key] = msg
        return out

    def latest(self, now: float) -> Any | None:
        """The newest valid message on a single-key source, or None (keep your last one)."""
        got = self.take(now)
        return next(iter(got.values())) if got else None

    def close(self) -> None:
        self.source.close()
