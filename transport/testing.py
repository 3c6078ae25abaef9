"""Test helpers for real-process, real-Zenoh tests (zenoh-python's examples_check pattern).

Each child runs in its own process group and is stopped with ``killpg`` and
waited on with a bound; conditions are polled on ``time.monotonic()`` with a
deadline instead of fixed sleeps. No Zenoh import here: children are started
with ``subprocess``, never forked from a process that opened Zenoh.
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from typing import Callable, Sequence


def wait_for(predicate: Callable[[], object], timeout: float, interval: float = 0.01) -> object:
    """Poll ``predicate`` until it returns something truthy; return it, or raise TimeoutError."""
    deadline = time.monotonic() + timeout
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() >= deadline:
            raise TimeoutError(f"condition not met within {timeout} s")
        time.sleep(interval)


def spawn_python(code: str, args: Sequence[str] = (), env: dict | None = None,
                 cwd: str | None = None) -> subprocess.Popen:
    """Start ``python -c code args...`` in a new process group, stdout piped line-buffered."""
    full_env = dict(os.environ, PYTHONUNBUFFERED="1")
    full_env.setdefault("ZENOH_RUNTIME", "(app:(worker_threads:1),rx:(worker_threads:1))")
    if env:
        full_env.update(env)
    return subprocess.Popen(
        [sys.executable, "-c", code, *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
        text=True, env=full_env, cwd=cwd, start_new_session=True,
    )


def kill_group(proc: subprocess.Popen, sig: int = signal.SIGKILL, timeout: float = 5.0) -> int | None:
    """Signal the child's whole process group and wait for the child with a bound."""
    if proc.poll() is None:
        try:
            os.killpg(proc.pid, sig)
        except ProcessLookupError:
            pass
    try:
        return proc.wait(timeout)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        return proc.wait(timeout)


def read_line(proc: subprocess.Popen, timeout: float, stream=None) -> str:
    """The child's next stdout (or ``stream``) line within ``timeout`` s (raises TimeoutError, or EOFError if it died)."""
    import selectors

    stream = proc.stdout if stream is None else stream
    with selectors.DefaultSelector() as sel:
        sel.register(stream, selectors.EVENT_READ)
        if not sel.select(timeout):
            raise TimeoutError(f"no line from pid {proc.pid} within {timeout} s")
    line = stream.readline()
    if not line:
        raise EOFError(f"pid {proc.pid} closed its output (exit {proc.poll()})")
    return line.rstrip("\n")
