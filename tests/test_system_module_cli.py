"""`snake module` refuses what it cannot be, with a clear message and exit 2; it imports no numpy, physics or plots."""
import signal
import subprocess
import sys
import time

import pytest

from systemrun import ROOT, finish, start


@pytest.mark.parametrize("argv, message", [
    (["--index", "18", "--modules", "18"], "module index 18 does not exist on a robot of 18 modules"),
    (["--index", "-1"], "module index -1 does not exist"),
    (["--index", "0", "--controller", "nope"], "unknown controller 'nope'"),
    (["--index", "0", "--overrides", "{not json"], "--overrides: not JSON"),
    (["--index", "0", "--overrides", "[1, 2]"], "must be a JSON object"),
    (["--index", "0", "--overrides", '{"no_such_gain": 1}'], "has no parameter 'no_such_gain'"),
    (["--index", "0", "--config", "/nonexistent/zenoh.json5"], "zenoh config /nonexistent/zenoh.json5: no such file"),
    (["--index", "0", "--robot", "Bad Name"], "invalid robot name"),
])
def test_bad_index_or_config_exits_2_with_a_clear_message(argv, message):
    code, _out, err = finish(start("module", *argv), 30)
    assert code == 2, err
    assert message in err, err
    assert "Traceback" not in err


def test_a_malformed_config_file_exits_2(tmp_path):
    bad = tmp_path / "bad.json5"
    bad.write_text("{mode: 'peer' listen: }")
    code, _out, err = finish(start("module", "--index", "3", "--config", str(bad)), 30)
    assert code == 2 and f"zenoh config {bad}" in err and "Traceback" not in err, err


def test_the_module_process_imports_no_numpy_pybullet_or_matplotlib():
    code = ("import sys, snake_cli, modules.process; snake_cli._load(snake_cli.COMMANDS['module']); "
            "print(sorted({m.split('.')[0] for m in sys.modules} & {'numpy', 'pybullet', 'pybullet_utils', "
            "'matplotlib', 'sim_world', 'pybullet_data'}))")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"


def test_a_lockstep_module_waiting_for_its_first_frame_sleeps():
    """Before tick 0 there is nothing to re-send; it once spun there, starving a 36-module world's set-up."""
    from deploy.loopbench.bench import proc_cpu_s
    from transport.config import free_tcp_endpoint
    from transport.testing import read_line

    proc = start("module", "--index", "0", "--modules", "6", "--mode", "lockstep", "--robot", "idlecheck",
                 "--serve-hub", "--hub", free_tcp_endpoint())
    try:
        deadline = time.monotonic() + 60.0
        while " up: " not in read_line(proc, max(0.0, deadline - time.monotonic()), proc.stderr):
            pass  # until its up line: imports and session done
        time.sleep(1.0)  # now waiting for encoders that never come
        before = proc_cpu_s(proc.pid)
        time.sleep(3.0)
        used = proc_cpu_s(proc.pid) - before
    finally:
        proc.send_signal(signal.SIGTERM)
        code, _out, err = finish(proc, 20)
    assert used < 0.3, f"{used:.2f} s of CPU in 3 s of waiting"
    assert code == 0, err[-2000:]
