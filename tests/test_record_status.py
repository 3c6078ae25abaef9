"""`snake status` against a running robot: every module listed, a killed one down within a second.

A realtime `snake launch` (world, head, modules: real processes; fewer than 18 modules
and 100 Hz so the suite stays light on a loaded 2-core machine; a full 18-module robot
is checked by hand). `snake status --once --json` must list every module up with its
loop rate, torque and the head's state; a streaming `snake status --json` watching while
one module is SIGKILLed must show it down within 1 s of the kill, and only it.
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import time

from systemrun import ROOT, finish, processes_with, snake

N_MODULES = 6
VICTIM = 3
ROBOT = "statusrun"


def _status_proc(hub: str, *extra: str) -> subprocess.Popen:
    return subprocess.Popen(snake("status", "--robot", ROBOT, "--hub", hub, "--json", "--modules", str(N_MODULES),
                                  *extra), cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True, env=dict(os.environ, PYTHONUNBUFFERED="1"))


def _snapshot_when(proc: subprocess.Popen, predicate, timeout: float) -> tuple[dict, float]:
    from transport.testing import read_line

    deadline = time.monotonic() + timeout
    while True:
        snap = json.loads(read_line(proc, max(0.1, deadline - time.monotonic())))
        if predicate(snap):
            return snap, time.monotonic()
        if time.monotonic() > deadline:
            raise TimeoutError(f"no matching snapshot within {timeout} s; last: {snap}")


def test_status_lists_every_module_and_a_killed_one_goes_down_within_a_second(tmp_path):
    from transport.config import free_tcp_endpoint

    hub = free_tcp_endpoint()
    robot = subprocess.Popen(
        snake("launch", "--mode", "realtime", "--modules", str(N_MODULES), "--rate", "100", "--duration", "120",
              "--no-stop-on-escape", "--robot", ROBOT, "--hub", hub, "--log-dir", str(tmp_path / "logs"),
              "--json", str(tmp_path / "result.json")),
        cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True,
        env=dict(os.environ, PYTHONUNBUFFERED="1"))
    watch = None
    try:
        watch = _status_proc(hub, "--interval", "0.1")
        all_up = lambda s: s["up"] == N_MODULES and s["head"] is not None and s["shape"] is not None  # noqa: E731
        _snapshot_when(watch, all_up, 90)

        code, out, err = finish(_status_proc(hub, "--once", "--settle", "1.0"), 60)
        assert code == 0, err[-2000:]
        snap = json.loads(out)
        assert [m["index"] for m in snap["modules"]] == list(range(N_MODULES))
        assert all(m["state"] == "up" and m["token"] and m["loop_rate_hz"] > 0 for m in snap["modules"])
        assert snap["head"]["epoch"] == 1 and snap["head"]["active"] and snap["head"]["n_windows"] > 0
        assert snap["shape"]["amplitude"] and len(snap["shape"]["amplitude"]) == len(snap["shape"]["omega_s"])
        assert snap["processes"].get("world/world") is True

        victims = [pid for pid, cmd in processes_with(f"--index {VICTIM} ") if f"--robot {ROBOT}" in cmd]
        assert len(victims) == 1, victims
        fresh = lambda s: all_up(s) and abs(time.time() - s["wall"]) < 0.3  # noqa: E731
        _snapshot_when(watch, fresh, 10)  # read through what waits in the pipe, then kill
        killed_at = time.monotonic()
        os.kill(victims[0], signal.SIGKILL)
        snap, seen_at = _snapshot_when(watch, lambda s: VICTIM in s["down"], 10)
        assert seen_at - killed_at < 1.0, f"module {VICTIM} shown down {seen_at - killed_at:.2f} s after the kill"
        assert snap["down"] == [VICTIM]
        row = snap["modules"][VICTIM]
        assert row["token"] is False and row["state"] == "down"
    finally:
        if watch is not None and watch.poll() is None:
            os.killpg(watch.pid, signal.SIGKILL)
            watch.wait(10)
        if robot.poll() is None:
            os.killpg(robot.pid, signal.SIGTERM)
        try:
            robot.wait(30)
        except subprocess.TimeoutExpired:
            os.killpg(robot.pid, signal.SIGKILL)
            robot.wait(10)
    assert not [p for p in processes_with(f"--robot {ROBOT}")], "processes left behind"
