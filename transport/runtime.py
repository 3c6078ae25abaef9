"""What every process loop needs besides Zenoh: a stop flag, a fixed-rate clock, a rate meter.

SIGINT and SIGTERM only set a flag: the loops wait in bounded steps and check
it, so a process always leaves through its ``with`` blocks (sessions closed,
tokens withdrawn) instead of dying inside a Zenoh call.
"""
from __future__ import annotations

import faulthandler
import logging
import os
import queue
import signal
import sys
import threading
import time
import weakref
from dataclasses import dataclass

#: s a process may take to close its session and exit once its loop has stopped (below the
#: launcher's 5 s between SIGTERM and SIGKILL)
EXIT_WITHIN = 3.0
_exit_owner = {"process": False}  # set by the `snake` entry point, which owns its process
#: On this signal a `snake` process writes every Python thread's stack to stderr and goes on: the
#: launcher sends it to a node that has not stopped within its grace, before the SIGKILL.
STACKS_SIGNAL = signal.SIGUSR2


def own_process_exit() -> None:
    """This process is the `snake` command's: exit_within may end it (a test that calls a main()
    in its own process must not be ended by it, nor a wrapper that writes records at exit). A
    fatal signal or STACKS_SIGNAL writes the stacks to stderr (faulthandler: C, needs no GIL)."""
    _exit_owner["process"] = True
    try:
        sys.stderr.fileno()
    except (AttributeError, OSError, ValueError):  # stderr is no file (captured): nowhere to write
        return
    faulthandler.enable()
    faulthandler.register(STACKS_SIGNAL, all_threads=True)


def exit_within(log: logging.Logger, code: int, limit: float = EXIT_WITHIN) -> None:
    """From now on, end the process with ``code`` after ``limit`` s even if closing its session
    or the interpreter's exit hangs: a peer that stops reading can hold Zenoh's close for its
    whole timeout, and Zenoh's callback threads are not daemons. Call it once the loop's outcome
    is logged and written; the warning says that the exit was cut short. Only in a process that
    the `snake` command owns (own_process_exit)."""
    if not _exit_owner["process"]:
        return

    # First, since starting a thread waits for it to run: if a thread holds the GIL while it waits,
    # no Python runs, and faulthandler's own thread writes every thread's stack to stderr and
    # exits with status 1.
    faulthandler.dump_traceback_later(limit + 1.0, exit=True)

    def expire() -> None:
        time.sleep(limit)
        log.warning("exit: still closing %.1f s after the loop stopped; leaving without waiting", limit)
        logging.shutdown()
        os._exit(code)

    threading.Thread(target=expire, name="exit-within", daemon=True).start()


#: The queues a stop signal puts None into (held weakly).
_woken_on_stop: "weakref.WeakSet" = weakref.WeakSet()


def wake_on_stop(waiting: queue.SimpleQueue) -> None:
    """A stop signal puts None into ``waiting``, so its reader takes the stop as a timeout (or an end).
    CPython before 3.13 turns a ``SimpleQueue.get(timeout)`` that a signal interrupts into a wait
    without end when handling the signal outlasts the timeout: the time left is negative, which
    means "forever" (tests/test_transport_runtime.py shows it). The put ends that wait."""
    _woken_on_stop.add(waiting)


class StopFlag:
    """Set by SIGINT/SIGTERM (after :meth:`install`; they also wake the wake_on_stop queues) or by :meth:`set`."""

    def __init__(self):
        self.is_set = False
        self.signal: int | None = None

    def install(self) -> "StopFlag":
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, self._on_signal)
        return self

    def _on_signal(self, signum, _frame) -> None:
        self.is_set, self.signal = True, signum
        for waiting in list(_woken_on_stop):
            waiting.put(None)

    def set(self) -> None:
        self.is_set = True

    def __bool__(self) -> bool:
        return self.is_set


@dataclass
class FixedRate:
    """Ticks at ``period`` on ``time.monotonic``; a late tick is not made up (no burst).

    ``wait(stop)`` sleeps until the next tick (in <= 0.1 s steps so a stop is
    seen) and returns how late this tick starts; ``missed`` counts ticks skipped.
    ``catch_up`` (s): ticks late by up to this much are made up back to back
    instead (a simulated world, whose clock must keep up with the wall clock
    for the controllers that run on it); later than that, the backlog is dropped.
    """

    period: float
    next_time: float | None = None
    missed: int = 0
    catch_up: float = 0.0

    def wait(self, stop: StopFlag | None = None) -> float:
        now = time.monotonic()
        if self.next_time is None:
            self.next_time = now
        while now < self.next_time and not stop:
            time.sleep(min(self.next_time - now, 0.1))
            now = time.monotonic()
        late = now - self.next_time
        skipped = 0 if late <= self.catch_up else int(late // self.period)
        self.missed += skipped
        self.next_time += (skipped + 1) * self.period
        return late


@dataclass
class RateMeter:
    """Loop rate over the last ``window`` seconds (exponential average of periods), Hz."""

    window: float = 1.0
    last: float | None = None
    period: float | None = None

    def tick(self, now: float) -> float:
        if self.last is not None and now > self.last:
            dt = now - self.last
            alpha = min(1.0, dt / self.window)
            self.period = dt if self.period is None else (1 - alpha) * self.period + alpha * dt
        self.last = now
        return self.rate()

    def rate(self) -> float:
        return 0.0 if not self.period else min(1e5, 1.0 / self.period)


def setup_logging(name: str, verbose: bool = False) -> logging.Logger:
    """One stderr line per event, prefixed with the process name (the launcher shows them)."""
    logging.basicConfig(stream=sys.stderr, level=logging.DEBUG if verbose else logging.INFO,
                        format=f"%(asctime)s {name} %(levelname)s %(message)s", datefmt="%H:%M:%S")
    return logging.getLogger(name)


#: Prefix of a structured event line in a process's log (the fault harness parses them).
EVENT_PREFIX = "EVENT "


def log_event(log: logging.Logger, what: str, now: float | None = None, **fields) -> dict:
    """One machine-readable log line ``EVENT {"t": <monotonic s>, "event": what, ...}``.

    ``t`` is ``time.monotonic()`` (one clock for every process on a machine, network
    namespaces included), so a fault injector's record and a process's report compare
    directly. Returns the event.
    """
    import json

    event = {"t": time.monotonic() if now is None else now, "event": what, **fields}
    log.info("%s%s", EVENT_PREFIX, json.dumps(event, sort_keys=True))
    return event


def parse_events(text: str) -> list[dict]:
    """The events of a log, in order (lines that do not parse are skipped)."""
    import json

    out = []
    for line in text.splitlines():
        i = line.find(EVENT_PREFIX)
        if i < 0:
            continue
        try:
            out.append(json.loads(line[i + len(EVENT_PREFIX):]))
        except ValueError:
            continue
    return out
