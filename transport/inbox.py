"""One queue for every input of a process, with a blocking wait that has a timeout.

Why not the ring channels of transport.session here: a lockstep process must
sleep until *any* of several keys delivers (encoders, shape, neighbours) and
wake on a deadline, and Zenoh's channels offer ``recv()`` without a timeout
or a non-blocking ``try_recv()`` (a poll loop: CPU or latency). So each
subscription gets a callback that only copies the payload into one
``queue.SimpleQueue`` (C, no Python lock) and returns; the main thread waits
in ``get(timeout)`` with the GIL released, so the callback never waits for a
busy loop (the 5.8 ms case of PROTOCOL.md came from a spinning reader). The
queue is bounded by a count: past ``capacity`` waiting samples, new ones are
dropped and counted (a flood costs a copy each, never memory). Decoding stays
on the caller's thread (``Decoder.decode``). A stop signal puts a wake-up
(None) into the queue (transport.runtime.wake_on_stop), which a wait takes as
its timeout.
"""
from __future__ import annotations

import queue

import msgspec
import zenoh

from transport.messages import DEFAULT_MAX_BYTES
from transport.runtime import wake_on_stop
from transport.session import RawSample, Subscription


class Delivery(msgspec.Struct, frozen=True):
    """A sample as received: which subscription (``tag``) and the raw sample (a Struct: one per sample)."""

    tag: str
    raw: RawSample


class Inbox(Subscription):
    """Samples of several subscriptions, in arrival order, with ``get(timeout)``."""

    def __init__(self, session: zenoh.Session, capacity: int = 4096, max_bytes: int = DEFAULT_MAX_BYTES):
        self.session = session
        self.capacity = capacity
        self.max_bytes = max_bytes
        self.overflow = 0  # samples dropped because the queue was full
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        self._subs: list = []  # (tag, subscriber)
        self._held: Delivery | None = None  # taken by wait(), handed out first by get() and drain()
        wake_on_stop(self._queue)

    def subscribe(self, key: str, tag: str, remote_only: bool = False) -> None:
        """Deliver every sample of ``key`` (may be a wildcard) tagged ``tag``.

        ``remote_only``: not the publications of the inbox's own session (a head listening for other heads).
        """
        put, size, cap, limit = self._queue.put, self._queue.qsize, self.capacity, self.max_bytes

        def on_sample(sample: zenoh.Sample) -> None:
            if size() >= cap:
                self.overflow += 1
                return
            payload = sample.payload
            n = len(payload)
            raw = RawSample(str(sample.key_expr), b"", n) if n > limit else \
                RawSample(str(sample.key_expr), payload.to_bytes())
            put(Delivery(tag, raw))

        extra = {"allowed_origin": zenoh.Locality.REMOTE} if remote_only else {}
        self._subs.append((tag, self.session.declare_subscriber(key, on_sample, **extra)))

    def unsubscribe(self, tag: str) -> None:
        """Stop the subscriptions of ``tag`` (an input needed only once costs nothing after)."""
        for t, sub in [x for x in self._subs if x[0] == tag]:
            sub.undeclare()
            self._subs.remove((t, sub))

    def wait(self, timeout: float) -> bool:
        """Block until a sample waits (kept for the next :meth:`get` or :meth:`drain`), at most ``timeout`` s."""
        if self._held is None:
            self._held = self.get(timeout)
        return self._held is not None

    def get(self, timeout: float) -> Delivery | None:
        """The next sample, waiting at most ``timeout`` s (None if none came, or a stop signal's wake-up)."""
        if self._held is not None:
            d, self._held = self._held, None
            return d
        try:
            if timeout <= 0.0:
                return self._queue.get_nowait()
            return self._queue.get(timeout=timeout)
        except queue.Empty:
            return None

    def drain(self) -> list[Delivery]:
        """Every sample waiting now, oldest first, without blocking."""
        out = [] if self._held is None else [self._held]
        self._held = None
        while True:
            try:
                d = self._queue.get_nowait()
            except queue.Empty:
                return out
            if d is not None:  # not a stop signal's wake-up
                out.append(d)

    def close(self) -> None:
        for _, sub in self._subs:
            sub.undeclare()
        self._subs.clear()
