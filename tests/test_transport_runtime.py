"""transport.runtime.exit_within: a process whose exit hangs still ends, with its own code."""
from __future__ import annotations

import subprocess
import sys

import pytest


EXIT_HANG = """
import logging, sys, threading
from transport.runtime import exit_within, own_process_exit
logging.basicConfig(level=logging.INFO, stream=sys.stderr)
threading.Thread(target=threading.Event().wait).start()  # a non-daemon thread that never ends, as a stuck close
exit_within(logging.getLogger("p"), 7, limit=0.1)  # not the command's process: no effect
own_process_exit()
exit_within(logging.getLogger("p"), int(sys.argv[1]), limit=0.3)
print("out", flush=True)
"""


@pytest.mark.parametrize("code", [0, 1])
def test_an_exit_that_hangs_ends_within_its_limit_with_the_process_code(code):
    proc = subprocess.run([sys.executable, "-c", EXIT_HANG, str(code)], capture_output=True, text=True, timeout=20)
    assert proc.returncode == code and proc.stdout == "out\n"
    assert "exit: still closing 0.3 s after the loop stopped" in proc.stderr


GIL_HELD = """
import logging, re, sys
from transport.runtime import exit_within, own_process_exit
own_process_exit()
exit_within(logging.getLogger("p"), 0, limit=0.3)
re.match(r"(a+)+$", "a" * 64 + "b")  # holds the GIL for ever, as a stuck call that never releases it
"""


def test_an_exit_stuck_holding_the_gil_ends_with_every_threads_stack():
    proc = subprocess.run([sys.executable, "-c", GIL_HELD], capture_output=True, text=True, timeout=20)
    assert proc.returncode == 1
    assert "Timeout" in proc.stderr and 'File "<string>", line 6' in proc.stderr
