"""Clean exits: a crash is one line and a non-zero status, and a cut-short run keeps its record.

- the head: an exception in its loop ends the process with one line on stderr and exit 1;
- `snake launch`: a node that dies makes it exit 1 with one line naming the node and its exit
  status; a world killed with SIGKILL leaves the launcher's partial result (from the world's
  last progress line), a killed head the world's own result, both ``"partial": true``.
"""
from __future__ import annotations

import json
import os
import signal
import time

import pytest

from systemrun import finish, processes_with, start


def test_an_exception_in_the_head_loop_is_one_line_and_exit_1(monkeypatch, capsys):
    from head_planner import process
    from transport.config import free_tcp_endpoint

    def broken(h, stop):
        raise RuntimeError("a fault\nover two lines")

    monkeypatch.setattr(process, "run_lockstep", broken)
    code = process.main(["--robot", "crashhead", "--serve-hub", "--hub", free_tcp_endpoint()])
    err = capsys.readouterr().err
    assert code == 1
    lines = [line for line in err.splitlines() if "error:" in line]
    assert lines == ["snake head: error: the loop stopped: RuntimeError: a fault"], err
    assert "Traceback" not in err


def _wait_first_tick(log_dir, deadline: float) -> None:
    path = log_dir / "world.log"
    while time.monotonic() < deadline:
        if path.exists() and '"first_tick"' in path.read_text(errors="replace"):
            return
        time.sleep(0.2)
    raise AssertionError("the world did not start")


def _node_pid(robot: str, role: str) -> int:
    found = [pid for pid, cmd in processes_with(f"--robot {robot}") if f"snake_cli {role} " in cmd]
    assert len(found) == 1, found
    return found[0]


@pytest.mark.parametrize("victim, reason", [("world", "world exited -9 (SIGKILL)"),
                                            ("head", "head exited -9 (SIGKILL)")])
def test_a_killed_node_ends_launch_with_1_a_reason_and_a_partial_result(victim, reason, tmp_path):
    robot = f"exit{victim}"
    logs, path = tmp_path / "logs", tmp_path / "result.json"
    proc = start("launch", "--modules", "4", "--duration", "60", "--no-stop-on-escape", "--robot", robot,
                 "--json", str(path), "--log-dir", str(logs))
    try:
        _wait_first_tick(logs, time.monotonic() + 120)
        time.sleep(2.0)  # a progress line or more
        os.kill(_node_pid(robot, victim), signal.SIGKILL)
        code, _out, err = finish(proc, 60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert code == 1, err[-2000:]
    last = err.strip().splitlines()[-1]
    assert last.startswith("snake launch: error: ") and reason in last and str(path) in last, err[-2000:]
    assert "Traceback" not in err
    result = json.loads(path.read_text())
    assert result["partial"] is True and result["reason"] == reason
    assert result["sim_time_s"] > 0 and "launch" in result
    if victim == "world":
        assert result["last_progress"]["t"] > 0
    else:
        assert result["distributed"]["stopped"] is True  # the world's own record, stopped by the launcher
    assert not processes_with(f"--robot {robot}")
