"""A module's session reopen on real Zenoh sessions (loopback): it re-declares everything, and
an open that cannot bind its port is retried, then a clear error, or a clean stop if told to."""
import json
import socket
import subprocess
import sys

from systemrun import ROOT

CHILD = r"""
import json, logging, socket, sys, time
import modules.process as mp
from modules import core
from modules.policy import Deadlines
from transport import keys
from transport.runtime import StopFlag
from transport.session import ConfigError, close_session, config_from_args, open_raw_session

held, free, obs = (int(a) for a in sys.argv[1:4])
def conf(port, connect=obs):
    args = mp.parser().parse_args(["--index", "2", "--robot", "reopen", "--listen", f"tcp/127.0.0.1:{port}",
                                   "--connect", f"tcp/127.0.0.1:{connect}"])
    return args, config_from_args(args)
args, conf_free = conf(free)
_, conf_held = conf(held)
observer = open_raw_session(conf(obs, free)[1])
def tokens():  # the liveliness tokens the observer sees now
    return sorted(str(r.ok.key_expr) for r in observer.liveliness().get("snake/reopen/**", timeout=1.0) if r.ok)
def wait_tokens(want):
    deadline = time.monotonic() + 10.0
    while time.monotonic() < deadline and len(tokens()) != want:
        time.sleep(0.1)
    return tokens()
def shape_reaches(p):  # a broadcast from the observer arrives in the module's inbox
    deadline = time.monotonic() + 10.0
    while time.monotonic() < deadline:
        observer.put(keys.head_shape("reopen"), b"not a ShapeState")
        d = p.inbox.get(0.1)
        if d is not None:
            return d.tag
    return None
spec = core.make_spec(2, 18, args.controller, args.overrides, args.initial_phase, args.rate,
                      deadlines=Deadlines(), stop_mode="hold")
log = logging.getLogger("reopen-test")
out = {}
p = mp.ModuleProcess(open_raw_session(conf_free), spec, "reopen", args, log, conf_free)
out["before"] = [wait_tokens(1), shape_reaches(p)]
p.reopen("shape", 2.5, 1.0)  # the port is free again: a new session with everything declared again
out["reopened"] = [p.reopens, p.session is not None, wait_tokens(1), shape_reaches(p)]
p.close(); close_session(p.session)
mp.REOPEN_OPEN_TIMEOUT = 0.6
p = mp.ModuleProcess(open_raw_session(conf_free), spec, "reopen", args, log, conf_held)
t = time.monotonic()
try:
    p.reopen("shape", 2.5, 1.0)
    out["held"] = "opened"
except ConfigError as err:
    out["held"] = ["error", "Address already in use" in str(err) or "listener" in str(err), time.monotonic() - t]
p = mp.ModuleProcess(open_raw_session(conf_free), spec, "reopen", args, log, conf_held)
stop = StopFlag(); stop.set()
p.reopen("shape", 2.5, 1.0, stop)
out["stopped"] = [p.session is None, p.reopens]
p.close()
close_session(observer)
print(json.dumps(out))
"""


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_a_reopen_redeclares_retries_a_held_port_then_errors_and_stops_cleanly_when_told():
    with socket.socket() as holder:  # another listener owns this port, as an old session whose close timed out
        holder.bind(("127.0.0.1", 0))
        holder.listen()
        held = holder.getsockname()[1]
        run = subprocess.run([sys.executable, "-c", CHILD, str(held), str(free_port()), str(free_port())],
                             cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    out = json.loads(run.stdout.strip().splitlines()[-1])
    (token,), tag = out["before"]
    assert "module" in token and tag == "shape", out
    assert out["reopened"] == [1, True, [token], "shape"], out  # token and subscription again, on the new session
    kind, clear, waited = out["held"]
    assert kind == "error" and clear, out  # retried until REOPEN_OPEN_TIMEOUT, then the error main reports
    assert 0.5 <= waited < 10.0, out
    assert out["stopped"] == [True, 0], out  # told to stop: no session, no error, nothing counted
