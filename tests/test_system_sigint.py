"""SIGINT to `snake launch` stops the whole run: no process of it is left (a /proc scan)."""
import os
import signal
import time

from systemrun import finish, processes_with, start
from transport.testing import wait_for

ROBOT = "sigint-run"


def leftovers(launcher_pid: int) -> list[int]:
    return [pid for pid, _ in processes_with(f"--robot {ROBOT}") if pid != launcher_pid]


def test_sigint_to_launch_leaves_no_process(tmp_path):
    proc = start("launch", "--modules", "6", "--duration", "60", "--robot", ROBOT, "--log-dir", str(tmp_path))
    try:
        wait_for(lambda: len(leftovers(proc.pid)) == 8, timeout=30, interval=0.1)  # world, head, 6 modules
        wait_for(lambda: "up: robot" in (tmp_path / "world.log").read_text(), timeout=60, interval=0.2)
        time.sleep(1.0)  # ticking
        proc.send_signal(signal.SIGINT)
        code, _out, err = finish(proc, 30)
        assert code == 130, err[-2000:]
        deadline = time.monotonic() + 2
        while leftovers(proc.pid) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert leftovers(proc.pid) == []
    finally:
        if proc.poll() is None:
            proc.kill()
        for pid in leftovers(proc.pid):  # never leave a failed run behind
            os.kill(pid, signal.SIGKILL)
