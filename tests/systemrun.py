"""Helpers for the whole-system tests: run `snake ...` as real processes, find leftovers in /proc."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def snake(*argv: str) -> list[str]:
    return [sys.executable, "-m", "snake_cli", *argv]


def start(*argv: str, stderr=subprocess.PIPE) -> subprocess.Popen:
    """`snake ...` in its own process group (the test kills the group if it fails)."""
    return subprocess.Popen(snake(*argv), cwd=ROOT, stdout=subprocess.PIPE, stderr=stderr, text=True,
                            start_new_session=True, env=dict(os.environ, PYTHONUNBUFFERED="1"))


def finish(proc: subprocess.Popen, timeout: float) -> tuple[int, str, str]:
    """Wait for the child with a bound; on timeout kill its group and fail loudly."""
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        out, err = proc.communicate(timeout=10)
        raise AssertionError(f"timed out after {timeout} s\nstderr tail:\n{(err or '')[-3000:]}")
    return proc.returncode, out, err


def launch(tmp: Path, *argv: str, timeout: float = 150.0) -> dict:
    """`snake launch ... --json tmp/result.json`; returns the JSON (asserts a clean exit)."""
    path = tmp / "result.json"
    proc = start("launch", "--json", str(path), "--log-dir", str(tmp / "logs"), *argv)
    code, _out, err = finish(proc, timeout)
    assert code == 0, f"snake launch exited {code}\n{err[-3000:]}"
    return json.loads(path.read_text())


def processes_with(text: str) -> list[tuple[int, str]]:
    """(pid, cmdline) of every live process whose command line contains ``text`` (a /proc scan)."""
    found = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit() or int(entry) == os.getpid():
            continue
        try:
            with open(f"/proc/{entry}/cmdline", "rb") as f:
                cmd = f.read().replace(b"\0", b" ").decode(errors="replace")
            with open(f"/proc/{entry}/stat") as f:
                state = f.read().rsplit(")", 1)[1].split()[0]
        except OSError:
            continue
        if text in cmd and state != "Z":
            found.append((int(entry), cmd))
    return found
