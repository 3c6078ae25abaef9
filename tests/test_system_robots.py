"""Two robots on one hub without cross-talk; malformed messages on every key are rejected, counted, and change nothing."""
import json
import subprocess
import sys

from sim_world.params import RobotParams
from sim_world.trial import TrialConfig, run_trial
from systemrun import ROOT, finish, start
from test_system_lockstep import assert_same
from transport.config import free_tcp_endpoint
from transport.runtime import parse_events
from transport.testing import kill_group, read_line, spawn_python

SMALL = RobotParams(n_modules=6)


def run(tmp, name, *argv):
    path = tmp / f"{name}.json"
    return path, start("launch", "--modules", "6", "--robot", name, "--json", str(path),
                       "--log-dir", str(tmp / name), *argv)


def test_two_robots_side_by_side_on_one_hub(tmp_path):
    hub = free_tcp_endpoint()
    a_path, a = run(tmp_path, "robot-a", "--seed", "5", "--duration", "2", "--hub", hub)
    b_path, b = run(tmp_path, "robot-b", "--seed", "6", "--duration", "2", "--controller", "amp",
                    "--hub", hub, "--join")
    (code_a, _, err_a), (code_b, _, err_b) = finish(a, 150), finish(b, 150)
    assert code_a == 0 and code_b == 0, err_a[-2000:] + err_b[-2000:]
    ra, rb = json.loads(a_path.read_text()), json.loads(b_path.read_text())
    assert_same(ra, run_trial(TrialConfig(controller="amp-wave-phase", seed=5, duration=2.0, robot=SMALL)))
    assert_same(rb, run_trial(TrialConfig(controller="amp", seed=6, duration=2.0, robot=SMALL)))
    assert ra["launch"]["head_rejected"] == {} and rb["launch"]["head_rejected"] == {}


INJECTOR = r'''
import sys, time, msgpack
from transport import protocol, session as ts
from transport.config import SessionSettings, build_config
robot, hub = sys.argv[1], sys.argv[2]
payloads = [b"\xc1 not msgpack", b"", b"\x81", msgpack.packb([1, 2, 3]), msgpack.packb({"_msg": "Nope", "_v": 1}),
            msgpack.packb({"_msg": "MotorCommand", "_v": 9}), b"\x00" * 20000]
# the injector serves the hub, so it is on the network before the run begins
with ts.open_session(build_config(SessionSettings(robot=robot, hub=hub, serve_hub=True))) as s:
    pubs = [ts.declare_control_publisher(s, k) for k in protocol.concrete_keys(robot, 6)]
    print("ready", flush=True)
    n = 0
    end = time.monotonic() + 120
    while time.monotonic() < end:
        for p in pubs:
            p.put(payloads[n % len(payloads)])
        n += 1
        time.sleep(0.01)
'''


def test_malformed_messages_on_every_key_are_rejected_and_the_run_goes_on(tmp_path):
    hub = free_tcp_endpoint()
    injector = spawn_python(INJECTOR, ["robot-c", hub], cwd=str(ROOT))
    try:
        assert read_line(injector, 30) == "ready"
        path, proc = run(tmp_path, "robot-c", "--seed", "7", "--duration", "2", "--hub", hub, "--join")
        code, _, err = finish(proc, 150)
    finally:
        kill_group(injector)
    assert code == 0, err[-2000:]
    result = json.loads(path.read_text())
    # the run is undisturbed: still the in-process numbers, bit for bit
    expected = run_trial(TrialConfig(controller="amp-wave-phase", seed=7, duration=2.0, robot=SMALL))
    assert abs(result["cycles_per_meter"] - expected.cycles_per_meter) <= 1e-9
    assert result["trajectory"] == expected.to_json()["trajectory"]
    # ... and every receiver counted what it dropped
    world = result["distributed"]["rejected"]
    # the head's own count at its exit (the launcher's status view samples it only every 0.5 s)
    stopped = [e for e in parse_events((tmp_path / "robot-c" / "head.log").read_text()) if e["event"] == "stopped"]
    head = stopped[-1]["rejected"]
    assert sum(world.values()) > 50 and {"malformed", "truncated"} <= set(world), world
    assert sum(head.values()) > 50 and "oversized" in head, head
    module_log = (tmp_path / "robot-c" / "module0.log").read_text()
    assert "rejected on snake/robot-c/world/encoders" in module_log
    assert "rejected on snake/robot-c/head/shape" in module_log
