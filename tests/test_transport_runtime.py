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


IGNORES_STOP = """
import signal, sys, time
from transport.runtime import own_process_exit
own_process_exit()
signal.signal(signal.SIGTERM, signal.SIG_IGN)  # a node that will not stop
def stuck_in_close():
    print("ready", flush=True)
    time.sleep(60)
stuck_in_close()
"""


def test_a_node_that_does_not_stop_leaves_every_threads_stack_in_its_log(tmp_path):
    from deploy.launching.launch import stop_groups

    log = tmp_path / "node.log"
    with open(log, "w") as err:
        proc = subprocess.Popen([sys.executable, "-c", IGNORES_STOP], stdout=subprocess.PIPE, stderr=err,
                                text=True, start_new_session=True)
    assert proc.stdout is not None and proc.stdout.readline() == "ready\n"
    assert stop_groups([proc], grace=0.3) == {proc.pid}
    assert proc.returncode == -9
    text = log.read_text()
    assert "most recent call first" in text and "in stuck_in_close" in text, text


STOP_IN_A_WAIT = """
import signal, sys, threading, time, os
from transport.inbox import Inbox
from transport.runtime import StopFlag
stop = StopFlag().install()
def slow(signum, frame):  # handling outlasts the wait's timeout, as on a busy machine
    t = time.monotonic()
    while time.monotonic() - t < 0.1:
        pass
    stop._on_signal(signum, frame)
signal.signal(signal.SIGTERM, slow)
inbox = Inbox(None)
threading.Timer(0.02, os.kill, (os.getpid(), signal.SIGTERM)).start()
while not stop:
    inbox.wait(0.05)
print("stopped", flush=True)
"""


def test_a_stop_signal_ends_an_inbox_wait_that_the_signal_interrupted():
    # CPython < 3.13 would wait in SimpleQueue.get for ever here (transport.runtime.wake_on_stop)
    proc = subprocess.run([sys.executable, "-c", STOP_IN_A_WAIT], capture_output=True, text=True, timeout=10)
    assert proc.returncode == 0 and proc.stdout == "stopped\n", proc.stderr
