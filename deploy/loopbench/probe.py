"""`python -m deploy.loopbench.probe head|world|module [ARGS]`: one of our processes, with a recorder.

Bench-only (``snake bench loop|scale``). The process runs unchanged (``snake head``,
``snake world``, ...); this wrapper only records, on ``time.monotonic()`` (one
clock for every process of the machine), when each control sample was received
(in the subscription callback of ``transport.inbox.Inbox``, before the loop
sees it) and when each control publication's ``put`` returned, plus the head's
``step`` durations. At exit it decodes the few fields the bench needs (seq,
tick, index, shape_seq) and writes them as JSON to the path in
``$SNAKE_BENCH_PROBE``. Nothing is written to the wire that the process would
not write anyway; the cost is one clock read and a list append per sample.

Only keys containing one of ``RECORD`` are recorded (the loop's streams), so
the recorder's memory stays small (it is not counted in the module processes'
resident memory: modules run unwrapped).
"""
from __future__ import annotations

import importlib
import json
import os
import sys
from typing import Any
import time

ENV = "SNAKE_BENCH_PROBE"
RECORD = ("/head/shape", "/feedback", "/command", "/world/encoders")
FIELDS = ("seq", "tick", "index", "shape_seq")
#: the processes this wrapper runs: `snake ROLE` is the main(argv) of these modules
PROCESSES = {"head": "head_planner.process", "world": "sim_world.process", "module": "modules.process"}


class Recorder:
    def __init__(self):
        self.rx: list = []  # (t, key, payload bytes)
        self.tx: list = []  # (t after put, key, payload bytes, put duration s)
        self.step_s: list = []  # head step durations (wall)
        self.step_cpu_s: list = []  # the same steps' CPU time on the head's thread (no preemption in it)
        self.step_t: list = []  # when each step ended
        self.extra: dict = {}  # anything else the process wants in the record

    def dump(self, path: str) -> None:
        import msgpack

        def fields(payload):
            try:
                msg = msgpack.unpackb(payload, raw=False, strict_map_key=False)
            except Exception:  # noqa: BLE001 - a bad payload is just not recorded
                return None
            return {f: msg.get(f) for f in FIELDS if isinstance(msg, dict) and f in msg}

        out: dict[str, Any] = {"pid": os.getpid(), "rx": [], "tx": [], "step_s": self.step_s,
               "step_cpu_s": self.step_cpu_s, "step_t": self.step_t,
               "extra": self.extra}
        for t, key, payload in self.rx:
            f = fields(payload)
            if f is not None:
                out["rx"].append([t, key, f])
        for t, key, payload, dur in self.tx:
            f = fields(payload)
            if f is not None:
                out["tx"].append([t, key, f, dur])
        tmp = path + ".tmp"
        with open(tmp, "w") as fh:
            json.dump(out, fh)
        os.replace(tmp, path)


def _wanted(key: str) -> bool:
    return any(r in key for r in RECORD)


class _PublisherProxy:
    def __init__(self, pub, key: str, rec: Recorder):
        self._pub, self._key, self._rec = pub, key, rec

    def put(self, payload, *args, **kwargs):
        t0 = time.monotonic()
        self._pub.put(payload, *args, **kwargs)
        t1 = time.monotonic()
        self._rec.tx.append((t1, self._key, bytes(payload), t1 - t0))

    def __getattr__(self, name):
        return getattr(self._pub, name)


class _SessionProxy:
    """Hands Inbox a declare_subscriber whose callback stamps the arrival first."""

    def __init__(self, session, rec: Recorder):
        self._session, self._rec = session, rec

    def declare_subscriber(self, key, handler, *args, **kwargs):
        if not callable(handler) or not _wanted(str(key)):
            return self._session.declare_subscriber(key, handler, *args, **kwargs)
        rx, clock = self._rec.rx, time.monotonic

        def stamped(sample):
            t = clock()
            rx.append((t, str(sample.key_expr), sample.payload.to_bytes()))
            handler(sample)

        return self._session.declare_subscriber(key, stamped, *args, **kwargs)

    def __getattr__(self, name):
        return getattr(self._session, name)


def install(rec: Recorder) -> None:
    """Wrap Inbox.subscribe and declare_control_publisher (before the process's modules import them)."""
    import transport.inbox as inbox_mod
    import transport.session as session_mod

    original_subscribe = inbox_mod.Inbox.subscribe

    def subscribe(self, key, tag, *args, **kwargs):
        real = self.session
        self.session = _SessionProxy(real, rec)
        try:
            return original_subscribe(self, key, tag, *args, **kwargs)
        finally:
            self.session = real

    setattr(inbox_mod.Inbox, "subscribe", subscribe)
    original_publisher = session_mod.declare_control_publisher

    def declare_control_publisher(session, key):
        pub = original_publisher(session, key)
        return _PublisherProxy(pub, key, rec) if _wanted(key) else pub

    session_mod.declare_control_publisher = declare_control_publisher
    for mod in list(sys.modules.values()):  # anything that imported the name already
        if getattr(mod, "declare_control_publisher", None) is original_publisher:
            setattr(mod, "declare_control_publisher", declare_control_publisher)


def time_head_step(rec: Recorder) -> None:
    """Record the duration of every call of head_planner.process.step (the head's controller step)."""
    import head_planner.process as hp

    original = hp.step

    def step(*args, **kwargs):
        c0, t0 = time.thread_time(), time.perf_counter()
        out = original(*args, **kwargs)
        rec.step_s.append(time.perf_counter() - t0)
        rec.step_cpu_s.append(time.thread_time() - c0)
        rec.step_t.append(time.monotonic())
        return out

    hp.step = step


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    path = os.environ.get(ENV)
    rec = Recorder()
    install(rec)
    if argv and argv[0] == "head":
        time_head_step(rec)
    if not argv or argv[0] not in PROCESSES:
        print(f"usage: python -m deploy.loopbench.probe {{{'|'.join(PROCESSES)}}} [ARGS]", file=sys.stderr)
        return 2
    process = importlib.import_module(PROCESSES[argv[0]])
    try:
        code = process.main(argv[1:])
    finally:
        if path:
            rec.dump(path)
    return int(code or 0)


if __name__ == "__main__":
    sys.exit(main())
