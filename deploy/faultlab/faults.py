"""`snake faults`: inject faults into a realtime run over a real network, measure what the system did.

Every process of the run (hub/observer, world, head, standby head, each module,
a flooder) runs on its own test host of a `deploy.faultlab.netlab.Netlab`: a network
namespace with its own 10.<net>.0.<n> address on a veth to a private bridge.
Zenoh runs between those addresses only (``tcp/`` or ``udp/`` endpoints, the
hub on the "hub" host, multicast scouting off); nothing else is ever addressed.

A scenario is a list of faults, each with a time (s after the world's first
tick), a length and a target. The injectors (SIGKILL, SIGSTOP/SIGCONT, link
down/up, nftables loss, tc tbf bandwidth, a message flood, restarts) record
what they did with ``time.monotonic()``; the processes report what they saw as
``EVENT`` lines in their logs on the same clock (transport.runtime.log_event).
`analyse` pairs the two: detection latency (fault -> the system noticed),
recovery latency (fault over -> back to normal), and per run: escaped,
cycles per metre against the fault-free run of the same seed, messages
rejected, the largest |motor command| the world applied (never past the joint
limit), stale commands refused, and processes that crashed (any that exited
non-zero or printed a traceback, except the one an injector killed).

Realtime on purpose: a fault is a wall-clock affair (leases, data ages,
takeover), and lockstep's determinism would hide it.

    snake faults [--scenario NAME ...] [--json FILE] [--modules N] [--seeds 0-9] [--duration S]
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from functools import partial
from typing import Any, Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

from deploy.faultlab.netlab import Netlab, NetlabError, available
from deploy.launching.graph import NODE_ENV
from deploy.launching.launch import raise_world_priority, signal_group, stop_groups
from deploy.tcp_tuning import SYSCTLS
from transport.args import run_argv

ROOT = Path(__file__).resolve().parents[2]
PORT = 7447
ROBOT = "faults"
JOINT_LIMIT = 1.57  # rad, transport.messages.JOINT_LIMIT (not imported: no Zenoh in the harness)
START_TIMEOUT = 120.0  # s for every process to be up (2 cores, ~10 Python processes)
STOP_GRACE = 5.0
FAULT_KINDS = ("kill", "kill_restart", "freeze", "partition", "cut", "loss", "bandwidth", "head_kill",
               "head_partition", "world_kill", "flood")


@dataclass(frozen=True)
class Fault:
    """One injection: ``kind`` at ``at`` s after the first tick, lasting ``hold`` s, on ``target``.

    target: a module index (kill, kill_restart, freeze, partition, cut: from the head only, bandwidth), or
    ignored (head_*, world_kill, flood, loss: every host). ``amount``: % for loss,
    kbit/s for bandwidth, bursts/s for flood.
    """

    kind: str
    at: float = 3.0
    hold: float = 2.0
    target: int = 2
    amount: float = 0.0

    def __post_init__(self):
        if self.kind not in FAULT_KINDS:
            raise ValueError(f"fault kind must be one of {FAULT_KINDS}, got {self.kind!r}")


@dataclass(frozen=True)
class Scenario:
    name: str
    doc: str
    faults: tuple[Fault, ...] = ()
    modules: int = 6
    seed: int = 3
    duration: float = 10.0  # s of simulated (= wall, realtime) time after the first tick
    standby: bool = False
    transport: str = "tcp"
    lease_ms: int = 1000
    safe_stop: str = "hold"
    controller: str = "amp-wave-phase"
    stop_on_escape: bool = False
    rate: float = 200.0  # Hz, every process's control rate
    shape_grace: float | None = None  # s a module dead-reckons a late broadcast (None: its default)
    tcp_tuned: bool = True  # the hosts get deploy.tcp_tuning's kernel settings, as `snake deploy` installs
    #: the peg board (sim_world.boards). The escape targets run on "slick", where the open-loop
    #: wave glides in one process, so a miss is the distributed system's, not the board's
    board: str = "paper"


def _s(name, doc, *faults, **kw) -> Scenario:
    return Scenario(name, doc, tuple(faults), **kw)


#: The issue's scenarios (one fault each, so each table row is one fault), and the escape targets.
SCENARIOS = {s.name: s for s in (
    _s("baseline", "no fault (the reference for cycles/m)"),
    _s("module-kill-restart", "module 2 SIGKILLed at 3 s, restarted 1 s later", Fault("kill_restart", 3.0, 1.0)),
    _s("module-freeze", "module 2 SIGSTOPped for 2 s, then SIGCONT", Fault("freeze", 3.0, 2.0)),
    _s("module-partition", "module 2's link down for 2 s", Fault("partition", 3.0, 2.0)),
    _s("module-head-cut", "module 2 and the head cut off from each other for 2 s, each keeping its other links",
       Fault("cut", 3.0, 2.0)),
    _s("loss-10", "10 % packet loss on every link, the whole run", Fault("loss", 0.0, 1e9, amount=10)),
    _s("loss-30", "30 % packet loss on every link, the whole run", Fault("loss", 0.0, 1e9, amount=30)),
    _s("head-kill-standby", "active head SIGKILLed at 3 s, a standby takes over", Fault("head_kill", 3.0),
       standby=True),
    _s("head-kill-alone", "active head SIGKILLed at 3 s, no standby: modules safe-stop", Fault("head_kill", 3.0)),
    _s("head-partition", "active head partitioned 2 s with a standby (split brain)", Fault("head_partition", 3.0, 2.0),
       standby=True),
    _s("world-kill", "world SIGKILLed at 3 s: encoders stale, modules safe-stop", Fault("world_kill", 3.0),
       duration=6.0),
    _s("flood", "malformed/oversized/wrong-version/wrong-robot/replayed flood for 4 s", Fault("flood", 3.0, 4.0,
                                                                                              amount=100)),
    _s("head-bandwidth", "head's egress limited to 400 kbit/s (tc tbf) for 2 s", Fault("bandwidth", 3.0, 2.0,
                                                                                        target=-1, amount=400)),
    _s("module-kill-restart-udp", "module-kill-restart over udp/ endpoints", Fault("kill_restart", 3.0, 1.0),
       transport="udp"),
    _s("head-kill-standby-udp", "head-kill-standby over udp/ endpoints", Fault("head_kill", 3.0), standby=True,
       transport="udp"),
    _s("loss-10-udp", "10 % loss over udp/ endpoints (real loss, no retransmission)",
       Fault("loss", 0.0, 1e9, amount=10), transport="udp"),
    # escape targets: 18 modules through the slick board, run with --seeds 10000-10009;
    # at 100 Hz: at 200 Hz 20 processes saturate a 2-core machine (docs/benchmarks.md)
    _s("escape-baseline", "18 modules at 100 Hz, no fault, to escape", modules=18, duration=40.0,
       stop_on_escape=True, rate=100.0, board="slick"),
    _s("escape-module-dead", "18 modules at 100 Hz, module 8 killed at 1 s and left dead",
       Fault("kill", 1.0, target=8), modules=18, duration=40.0, stop_on_escape=True, rate=100.0, board="slick"),
    _s("escape-loss-10", "18 modules at 100 Hz, 10 % loss on every link", Fault("loss", 0.0, 1e9, amount=10),
       modules=18, duration=40.0, stop_on_escape=True, rate=100.0, board="slick"),
    _s("escape-loss-10-untuned", "escape-loss-10 on hosts without deploy.tcp_tuning (Linux's 200 ms RTO floor)",
       Fault("loss", 0.0, 1e9, amount=10), modules=18, duration=40.0, stop_on_escape=True, rate=100.0, board="slick",
       tcp_tuned=False),
    _s("escape-loss-10-udp", "escape-loss-10 over udp/ endpoints (a lost packet is not retransmitted)",
       Fault("loss", 0.0, 1e9, amount=10), modules=18, duration=40.0, stop_on_escape=True, rate=100.0, board="slick",
       transport="udp"),
)}
DEFAULT_SET = ("baseline", "module-kill-restart", "module-freeze", "module-partition", "module-head-cut", "loss-10",
               "loss-30", "head-kill-standby", "head-kill-alone", "head-partition", "world-kill", "flood",
               "head-bandwidth", "module-kill-restart-udp", "head-kill-standby-udp", "loss-10-udp")


# -- processes on lab hosts ---------------------------------------------------------------------
@dataclass
class Proc:
    name: str  # lab host and log name
    argv: list
    popen: subprocess.Popen
    log: Path
    out: Path | None
    killed: bool = False  # by an injector (its exit code is not a crash)


class LabRun:
    """A lab of hosts, the run's processes on them, the injectors and their record."""

    def __init__(self, sc: Scenario, log_dir: Path, prefix: str | None = None, net: int = 197):
        self.sc, self.log_dir = sc, Path(log_dir)
        self.lab = Netlab(prefix or f"sf{os.getpid() % 100000}", net=net)
        self.procs: dict[str, Proc] = {}
        self.ended: list[Proc] = []  # earlier generations of restarted processes
        self.record: list[dict] = []  # what the injectors did, monotonic time
        self.t0: float | None = None  # the world's first tick
        self.stop_killed: set = set()  # still running SIGTERM + grace later

    # set-up ---------------------------------------------------------------------------------
    def __enter__(self) -> "LabRun":
        self.log_dir.mkdir(parents=True, exist_ok=True)
        self.lab.__enter__()
        try:
            names = ["hub", "world", "head"] + (["standby"] if self.sc.standby else []) + \
                [f"m{i}" for i in range(self.sc.modules)]
            if any(f.kind == "flood" for f in self.sc.faults):
                names.append("flood")
            for n in names:
                self.lab.add_host(n, SYSCTLS if self.sc.tcp_tuned else None)
        except BaseException:
            self.lab.__exit__(None, None, None)
            raise
        return self

    def __exit__(self, *exc) -> None:
        try:
            self.stop_all()
        finally:
            self.lab.__exit__(*exc)

    def endpoint(self, host: str) -> str:
        return f"{self.sc.transport}/{self.lab.hosts[host].address}:{PORT}"

    def session_argv(self, host: str) -> list[str]:
        return ["--hub", self.endpoint("hub"), "--listen", self.endpoint(host), "--lease-ms", str(self.sc.lease_ms)]

    def spawn(self, name: str, argv: list[str], capture: bool = False) -> Proc:
        """argv on host ``name``, in its own process group; stderr to <name>.log (appended), stdout to <name>.out."""
        env = dict(os.environ, PYTHONUNBUFFERED="1", **NODE_ENV)
        log = self.log_dir / f"{name}.log"
        out = self.log_dir / f"{name}.out" if capture else None
        with open(log, "a") as err, (open(out, "a") if out else open(os.devnull, "w")) as stdout:
            popen = subprocess.Popen(self.lab.exec_args(name, argv), stdout=stdout, stderr=err,
                                     stdin=subprocess.DEVNULL, cwd=ROOT, env=env, start_new_session=True)
        proc = Proc(name, argv, popen, log, out)
        if name == "world":
            raise_world_priority(popen.pid)
        self.procs[name] = proc
        return proc

    def snake_argv(self, name: str) -> list[str]:
        sc = self.sc
        from sim_world.trial import start_phase

        phase = start_phase(sc.seed, modules=sc.modules)
        common = run_argv(sc.controller, sc.modules, "realtime", sc.rate, phase, None, ROBOT)
        py = [sys.executable, "-m", "snake_cli"]
        if name == "world":
            argv = py + ["world", *common, "--seed", str(sc.seed), "--board", sc.board,
                         "--duration", repr(sc.duration), "--wait-for-all",
                         "--startup-timeout", repr(START_TIMEOUT), "--json", str(self.log_dir / "world.json")]
            if not sc.stop_on_escape:
                argv.append("--no-stop-on-escape")
        elif name in ("head", "standby"):
            argv = py + ["head", *common, "--id", name, "--epoch", "1"] + (["--standby"] if name == "standby" else [])
        else:
            argv = py + ["module", "--index", name[1:], *common, "--safe-stop", sc.safe_stop]
            if sc.shape_grace is not None:
                argv += ["--shape-grace", repr(sc.shape_grace)]
        return argv + self.session_argv(name)

    def start(self) -> None:
        """Hub/observer first, then every process; returns at the world's first tick (bounded)."""
        hub = self.spawn("hub", [sys.executable, "-m", "deploy.faultlab.observer", "--listen", self.endpoint("hub"),
                                 "--robot", ROBOT, "--lease-ms", str(self.sc.lease_ms)], capture=True)
        self._wait(lambda: '"ready"' in _read(hub.out), 30.0, "the hub/observer")
        for name in ["world", "head"] + (["standby"] if self.sc.standby else []) + \
                [f"m{i}" for i in range(self.sc.modules)]:
            self.spawn(name, self.snake_argv(name), capture=name == "world")
        first = self._wait(lambda: self._event("world", "first_tick"), START_TIMEOUT, "the world's first tick")
        self.t0 = first["t"]

    def _event(self, name: str, what: str, after: float = 0.0):
        return next((e for e in self.events(name) if e["event"] == what and e["t"] >= after), None)

    def _wait(self, predicate, timeout: float, what: str):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            value = predicate()
            if value:
                return value
            dead = [p.name for p in self.procs.values() if p.popen.poll() is not None and not p.killed]
            if dead:
                raise RuntimeError(f"waiting for {what}: {', '.join(dead)} exited early (logs in {self.log_dir})")
            time.sleep(0.05)
        raise TimeoutError(f"{what} not within {timeout:.0f} s (logs in {self.log_dir})")

    def events(self, name: str) -> list[dict]:
        from transport.runtime import parse_events

        return parse_events(_read(self.log_dir / f"{name}.log"))

    # injectors ------------------------------------------------------------------------------
    def _rec(self, action: str, target: str, t: float | None = None, **details) -> float:
        t = time.monotonic() if t is None else t
        self.record.append({"t": t, "action": action, "target": target, **details})
        return t

    def kill(self, name: str) -> float:
        p = self.procs[name]
        t = time.monotonic()
        p.killed = True
        signal_group(p.popen, signal.SIGKILL)
        return self._rec("sigkill", name, t, pid=p.popen.pid)

    def freeze(self, name: str, frozen: bool) -> float:
        p = self.procs[name]
        t = time.monotonic()
        signal_group(p.popen, signal.SIGSTOP if frozen else signal.SIGCONT)
        return self._rec("sigstop" if frozen else "sigcont", name, t, pid=p.popen.pid)

    def restart(self, name: str) -> float:
        old = self.procs[name]
        try:
            old.popen.wait(5.0)
        except subprocess.TimeoutExpired:
            signal_group(old.popen, signal.SIGKILL)
            old.popen.wait(5.0)
        self.ended.append(old)
        t = time.monotonic()
        new = self.spawn(name, old.argv, capture=old.out is not None)
        return self._rec("restart", name, t, pid=new.popen.pid)

    def link(self, name: str, up: bool) -> float:
        t = time.monotonic()
        self.lab.link(name, up)
        return self._rec("link_up" if up else "link_down", name, t)

    def cut(self, name: str, on: bool) -> float:
        t = time.monotonic()
        self.lab.cut(name, self.active_head(), on)
        return self._rec("cut" if on else "uncut", name, t)

    def loss(self, percent: float) -> float:
        t = time.monotonic()
        for host in self.lab.hosts:
            if host != "hub":  # the observer's link stays clean: it only watches
                self.lab.loss(host, int(percent))
        return self._rec("loss", "all", t, percent=int(percent))

    def bandwidth(self, name: str, kbit: int | None) -> float:
        t = time.monotonic()
        self.lab.bandwidth(name, kbit)
        return self._rec("bandwidth", name, t, kbit=kbit)

    def flood(self, on: bool, rate: float = 100.0) -> float:
        if on:
            t = time.monotonic()
            argv = [sys.executable, "-m", "deploy.faultlab.flood", "--robot", ROBOT, "--modules", str(self.sc.modules),
                    "--hub", self.endpoint("hub"), "--listen", self.endpoint("flood"), "--rate", repr(float(rate))]
            p = self.spawn("flood", argv, capture=True)
            return self._rec("flood_start", "all", t, pid=p.popen.pid, rate=rate)
        p = self.procs["flood"]
        t = time.monotonic()
        p.killed = True  # stopped by the injector (even before its handler is in: slow start-up under load)
        signal_group(p.popen, signal.SIGTERM)
        try:
            p.popen.wait(STOP_GRACE)
        except subprocess.TimeoutExpired:
            signal_group(p.popen, signal.SIGKILL)
        return self._rec("flood_stop", "all", t)

    def active_head(self) -> str:
        """The head in charge now, as the observer last saw it (a standby may have taken over already)."""
        best = None
        for line in _read(self.procs["hub"].out).splitlines():
            try:
                e = json.loads(line)
            except ValueError:
                continue
            if e.get("event") == "head_status" and e["active"] and (best is None or e["epoch"] >= best["epoch"]):
                best = e
        return best["sender"] if best and best["sender"] in self.procs else "head"

    # the plan -------------------------------------------------------------------------------
    def plan(self) -> list[tuple[float, str, Callable[[], Any]]]:
        """(time after t0, label, action) of every injection, in order."""
        steps: list[tuple[float, str, Callable[[], Any]]] = []
        for f in self.sc.faults:
            m = f"m{f.target}"
            end = f.at + f.hold
            if f.kind == "kill":
                steps.append((f.at, "kill", partial(self.kill, m)))
            elif f.kind == "kill_restart":
                steps += [(f.at, "kill", partial(self.kill, m)), (end, "restart", partial(self.restart, m))]
            elif f.kind == "freeze":
                steps += [(f.at, "stop", partial(self.freeze, m, True)),
                          (end, "cont", partial(self.freeze, m, False))]
            elif f.kind == "partition":
                steps += [(f.at, "down", partial(self.link, m, False)), (end, "up", partial(self.link, m, True))]
            elif f.kind == "cut":
                steps += [(f.at, "cut", partial(self.cut, m, True)), (end, "uncut", partial(self.cut, m, False))]
            elif f.kind == "loss":
                steps.append((f.at, "loss", partial(self.loss, f.amount)))
                if end < self.sc.duration:
                    steps.append((end, "loss off", lambda: self.loss(0)))
            elif f.kind == "bandwidth":
                host = "head" if f.target < 0 else m
                steps += [(f.at, "tbf", partial(self.bandwidth, host, int(f.amount))),
                          (end, "tbf off", partial(self.bandwidth, host, None))]
            elif f.kind == "head_kill":
                steps.append((f.at, "kill head", lambda: self.kill(self.active_head())))
            elif f.kind == "head_partition":
                cut: list[str] = []  # the head that was active when its link went down

                def head_down(cut: list[str] = cut) -> None:
                    cut.append(self.active_head())
                    self.link(cut[0], False)

                def head_up(cut: list[str] = cut) -> None:
                    self.link(cut[0], True)

                steps += [(f.at, "head down", head_down), (end, "head up", head_up)]
            elif f.kind == "world_kill":
                steps.append((f.at, "kill world", lambda: self.kill("world")))
            elif f.kind == "flood":
                steps += [(f.at, "flood", partial(self.flood, True, f.amount or 100.0)),
                          (end, "flood off", lambda: self.flood(False))]
        return sorted(steps, key=lambda s: s[0])

    def run(self) -> None:
        """Start, inject on schedule, wait for the world to end (bounded)."""
        self.start()
        t0 = self.t0
        assert t0 is not None, "start() waits for the world's first tick"
        for at, _label, action in self.plan():
            delay = t0 + at - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            if self.procs["world"].popen.poll() is not None and not self.procs["world"].killed:
                break
            action()
        world = self.procs["world"]
        deadline = t0 + self.sc.duration * 3 + 30.0  # realtime skips ticks under load: sim < wall
        while world.popen.poll() is None and time.monotonic() < deadline:
            time.sleep(0.1)
        if world.killed:  # the rest of the robot gets the scenario's time to notice and stop
            time.sleep(max(0.0, t0 + self.sc.duration - time.monotonic()))
        if any(f.kind == "loss" for f in self.sc.faults):
            self.loss(0)

    def stop_all(self) -> None:
        """SIGCONT (a frozen one cannot stop), SIGTERM every group, bounded wait, SIGKILL the rest."""
        live = [p for p in self.procs.values() if p.popen.poll() is None]
        late = stop_groups([p.popen for p in live], STOP_GRACE, resume=True)
        self.stop_killed |= {p.name for p in live if p.popen.pid in late}
        for p in list(self.procs.values()) + self.ended:  # the groups of those that ended before, too
            if p not in live:
                signal_group(p.popen, signal.SIGKILL)

    # what happened --------------------------------------------------------------------------
    def outcome(self) -> dict:
        """Everything `analyse` needs, as plain data (also written to outcome.json in the log dir)."""
        crashes, slow_exits = [], []
        for p in list(self.procs.values()) + self.ended:
            code = p.popen.poll()
            text = _read(p.log) + _read(p.out)
            if "Traceback" in text:
                crashes.append({"name": p.name, "code": code, "why": "traceback"})
            elif not p.killed and code not in (0, None):
                if code == -signal.SIGKILL and p.name in self.stop_killed:
                    slow_exits.append(p.name)  # shut down cleanly but did not exit within the grace
                else:
                    crashes.append({"name": p.name, "code": code})
        world = self.log_dir / "world.json"
        observer = [json.loads(line) for line in _read(self.procs["hub"].out).splitlines() if line.startswith("{")]
        names = sorted({p.name for p in list(self.procs.values()) + self.ended})
        out = {"scenario": asdict(self.sc), "t0": self.t0, "record": self.record, "netlab": self.lab.record,
               "events": {n: self.events(n) for n in names}, "observer": observer, "crashes": crashes,
               "slow_exits": slow_exits,
               "world": json.loads(world.read_text()) if world.exists() else None, "log_dir": str(self.log_dir)}
        (self.log_dir / "outcome.json").write_text(json.dumps(out, default=str))
        return out


def _read(path: Path | None) -> str:
    try:
        return path.read_text(errors="replace") if path else ""
    except OSError:
        return ""


def run_scenario(sc: Scenario, log_dir: Path | None = None, prefix: str | None = None) -> dict:
    """Run one scenario in a fresh lab; return its outcome (see LabRun.outcome). Raises NetlabError without root."""
    log_dir = Path(log_dir or tempfile.mkdtemp(prefix=f"snake-faults-{sc.name}-"))
    with LabRun(sc, log_dir, prefix) as run:
        try:
            run.run()
        finally:
            run.stop_all()
        return run.outcome()


# -- analysis -----------------------------------------------------------------------------------
def _first(events, what, after, **match):
    for e in events:
        if e["event"] == what and e["t"] >= after and all(e.get(k) == v for k, v in match.items()):
            return e
    return None


def time_in_status(events: list, status: str, t_end: float) -> float:
    """Seconds a module spent in ``status`` before ``t_end`` (from its status-change events)."""
    total, since = 0.0, None
    for e in events:
        if e["event"] != "status" or e["t"] >= t_end:
            continue
        if e["status"] == status and since is None:
            since = e["t"]
        elif e["status"] != status and since is not None:
            total, since = total + e["t"] - since, None
    if since is not None and t_end != float("inf"):
        total += t_end - since
    return total


def status_at(events: list, t: float) -> str | None:
    """A module's status at time ``t`` (its last status change before it; None before the first)."""
    status = None
    for e in events:
        if e["event"] == "status" and e["t"] < t:
            status = e["status"]
    return status


#: the statuses of a module that is in the gait: its encoders fresh, the broadcast fresh or dead-reckoned
WORKING = ("ok", "dead_reckoning")
#: s before the world stops over which a fault's target must be working again (working_at_end)
END_WINDOW = 1.0


def working_share(events: list, a: float, b: float) -> float:
    """The share of [a, b] a module spent in a WORKING status."""
    spent = sum(time_in_status(events, s, b) - time_in_status(events, s, a) for s in WORKING)
    return spent / (b - a) if b > a else 0.0


def working_from(events: list, t: float) -> float | None:
    """The first time from ``t`` on at which a module's status is a WORKING one (None: never)."""
    if status_at(events, t) in WORKING:
        return t
    return next((e["t"] for e in events if e["event"] == "status" and e["t"] >= t and e["status"] in WORKING), None)


def _dropped_at(ev: dict, heads: list, index: int, t: float) -> bool:
    """Whether, at time ``t``, the heads' last word on module ``index`` was that it was dropped."""
    last = None
    for n in heads:
        for e in ev[n]:
            if e["t"] < t and e.get("index") == index and e["event"] in ("module_dropped", "module_rejoined"):
                if last is None or e["t"] >= last["t"]:
                    last = e
    return last is not None and last["event"] == "module_dropped"


def _ms(t, since):
    return None if t is None or since is None else round(1e3 * (t - since), 1)


def _action(record, action, target=None):
    return next((r["t"] for r in record if r["action"] == action and (target is None or r["target"] == target)), None)


def active_modules(n: int) -> list[int]:
    return list(range(0, n, 2))


def analyse(out: dict, baseline: dict | None = None) -> dict:
    """One table row: the run's safety figures, and per fault its detection and recovery latencies.

    The row's ``detection_ms`` / ``recovery_ms`` are its first fault's (the default scenarios have one).
    """
    sc = out["scenario"]
    ev = out["events"]
    world = out["world"] or {}
    dist = world.get("distributed", {})
    t_end = next((e["t"] for e in ev.get("world", []) if e["event"] == "stopped"), float("inf"))
    row = {"scenario": sc["name"], "transport": sc["transport"], "modules": sc["modules"], "seed": sc["seed"],
           "detection_ms": None, "recovery_ms": None, "escaped": world.get("escaped"),
           "cycles_per_meter": world.get("cycles_per_meter"), "distance_m": world.get("distance_m"),
           "baseline_cycles_per_meter": baseline.get("cycles_per_meter") if baseline else None,
           "baseline_escaped": baseline.get("escaped") if baseline else None,
           "rejected": 0, "rejected_by_reason": {}, "max_abs_command": dist.get("max_abs_command"),
           "within_limits": None if not dist else dist.get("max_abs_command", 0.0) <= JOINT_LIMIT + 1e-9,
           "stale_commands": sum(dist.get("stale_commands", {}).values()) if dist else None,
           "superseded": dist.get("superseded"),
           "crashes": out["crashes"], "slow_exits": out.get("slow_exits", []), "faults": []}
    for events in ev.values():  # every process's own count, at its exit
        for e in events:
            if e["event"] == "stopped":
                for reason, n in (e.get("rejected") or {}).items():
                    row["rejected_by_reason"][reason] = row["rejected_by_reason"].get(reason, 0) + n
    row["rejected"] = sum(row["rejected_by_reason"].values())
    active = active_modules(sc["modules"])
    modules = {i: ev.get(f"m{i}", []) for i in range(sc["modules"])}
    row["modules_safe_stopped"] = sorted(i for i in active if any(
        e["event"] == "status" and e["status"] == "safe_stop" and e["t"] < t_end for e in modules[i]))
    row["safe_stop_s"] = {i: round(time_in_status(modules[i], "safe_stop", t_end), 3)
                          for i in row["modules_safe_stopped"]}
    heads = [n for n in ("head", "standby") if n in ev]
    row["head_drops"] = sum(1 for n in heads for e in ev[n] if e["event"] == "module_dropped" and e["t"] < t_end)
    row["takeovers"] = sum(1 for n in heads for e in ev[n] if e["event"] == "takeover" and e["t"] < t_end)
    row["world_missed_ticks"] = dist.get("missed_ticks")
    row["world_stalls"], row["world_longest_stall_s"] = dist.get("stalls"), dist.get("longest_stall_s")
    row["unstable"] = world.get("unstable")
    for f in sc["faults"]:
        row["faults"].append(analyse_fault(f, out, active, modules))
    if row["faults"]:
        row["detection_ms"] = row["faults"][0]["detection_ms"]
        row["recovery_ms"] = row["faults"][0]["recovery_ms"]
    return row


def analyse_fault(f: dict, out: dict, active: list, modules: dict) -> dict:
    """Detection and recovery of one fault: the injector's record against the processes' events."""
    sc, ev, rec = out["scenario"], out["events"], out["record"]
    kind, target = f["kind"], f["target"]
    res = {"kind": kind, "target": target, "detection_ms": None, "recovery_ms": None}
    m = f"m{target}"
    heads = [n for n in ("head", "standby") if n in ev]

    def head_event(what, after, **match):  # the first such event in any head's log
        found = [e for e in (_first(ev[n], what, after, **match) for n in heads) if e]
        return min(found, key=lambda e: e["t"]) if found else None

    if kind in ("kill", "kill_restart", "freeze", "partition", "cut"):
        start = _action(rec, {"kill": "sigkill", "kill_restart": "sigkill", "freeze": "sigstop",
                              "partition": "link_down", "cut": "cut"}[kind], m)
        drop = head_event("module_dropped", start or 0, index=target)
        # a module the head had dropped by age just before the fault is seen again by its token
        gone = head_event("module_token", start or 0, index=target, alive=False)
        if gone and (drop is None or gone["t"] < drop["t"]):
            drop = dict(gone, reason="token")
        res["already_dropped"] = _dropped_at(ev, heads, target, start) if start else False
        if drop is None and res["already_dropped"]:
            drop = {"t": start, "reason": "dropped before the fault"}
        res["detection_ms"] = _ms(drop and drop["t"], start)
        res["drop_reason"] = drop and drop["reason"]
        if kind != "kill":
            end = _action(rec, {"kill_restart": "restart", "freeze": "sigcont", "partition": "link_up",
                                "cut": "uncut"}[kind], m)
            back = end
            if kind == "kill_restart":  # back when a head sees the new process's token
                tok = head_event("module_token", end or 0, index=target, alive=True)
                back = tok and tok["t"]
                res["restart_to_token_ms"] = _ms(back, end)
            rejoin = head_event("module_rejoined", back or 0, index=target)
            res["readmitted_ms"] = _ms(rejoin and rejoin["t"], back)  # the head takes its torque again
            # back to normal: readmitted, and the module itself working again (a module whose encoders
            # are still stale sends feedback, and the head readmits it, before it is in the gait)
            working = rejoin and working_from(modules.get(target, []), rejoin["t"])
            res["recovery_ms"] = _ms(working, back)
            # and still working: one rejoin can be a backlog's moment, then nothing again (docs/faults.md)
            t_end = next((e["t"] for e in ev.get("world", []) if e["event"] == "stopped"), None)
            if t_end is not None and end is not None and t_end - END_WINDOW > end:
                res["working_at_end"] = round(working_share(modules.get(target, []), t_end - END_WINDOW, t_end), 2)
            if kind == "kill_restart":
                res["restart_to_rejoin_ms"] = _ms(rejoin and rejoin["t"], end)
            if kind == "freeze":
                res["resumed_logged"] = _first(modules[target], "resumed", end or 0) is not None
                # position commands from before the freeze, or made from the backlog, refused by the world
                res["stale_after_resume"] = sum(1 for e in ev.get("world", []) if e["event"] == "stale_command"
                                                and e["index"] == target and end and end <= e["t"] <= end + 1.0)
    elif kind in ("head_kill", "head_partition"):
        hit = next((r for r in rec if r["action"] in ("sigkill", "link_down") and r["target"] in heads), None)
        start, victim = (hit["t"], hit["target"]) if hit else (None, "head")
        res["victim"] = victim
        if sc["standby"]:
            other = [n for n in heads if n != victim]
            take = _first(ev[other[0]], "takeover", start or 0) if other and start else None
            res["detection_ms"] = _ms(take and take["t"], start)  # the takeover latency
            res["takeover_reason"] = take and take["reason"]
            new_epoch = take["epoch"] if take else None
            obey = [_first(modules[i], "epoch", start or 0, epoch=new_epoch) for i in active]
            res["all_obey_new_epoch_ms"] = _ms(max(e["t"] for e in obey), start) if take and all(obey) else None
            res["safe_stopped"] = sorted(i for i in active if _first(modules[i], "status", start or 0,
                                                                       status="safe_stop"))
            if kind == "head_kill":
                res["recovery_ms"] = res["all_obey_new_epoch_ms"]
            else:
                up = _action(rec, "link_up", victim)
                down = _first(ev[victim], "step_down", up or 0)
                res["recovery_ms"] = _ms(down and down["t"], up)  # the old head steps down
                res["old_epoch_ignored_by"] = sorted(i for i in active
                                                     if _first(modules[i], "ignored_epoch", start or 0))
                res["epochs_obeyed"] = {i: [e["epoch"] for e in modules[i] if e["event"] == "epoch"] for i in active}
        else:
            # a module already dead-reckoning when the head died (a late broadcast) noticed at once
            late = [{"t": start} if start and status_at(modules[i], start) == "dead_reckoning" else
                    _first(modules[i], "status", start or 0, status="dead_reckoning") for i in active]
            stop = [_first(modules[i], "status", start or 0, status="safe_stop") for i in active]
            res["detection_ms"] = _ms(min(e["t"] for e in late), start) if start and all(late) else None
            res["all_safe_stopped_ms"] = _ms(max(e["t"] for e in stop), start) if start and all(stop) else None
            res["stop_modes"] = sorted({e["mode"] for e in stop if e})
            # how long each module had gone without a broadcast when it stopped: the grace, measured
            # from the last broadcast it got (on a loaded machine that can precede the kill)
            res["stop_shape_age_ms"] = [_ms(e.get("shape_age"), 0.0) if e else None for e in stop]
    elif kind == "world_kill":
        start = _action(rec, "sigkill", "world")
        stale = [_first(modules[i], "status", start or 0, status="stale_encoders") for i in range(sc["modules"])]
        # a module whose encoders were already stale when the world died (a starved link) also stops
        already = [i for i in range(sc["modules"]) if start and status_at(modules[i], start) == "stale_encoders"]
        seen = [e for i, e in enumerate(stale) if e and i not in already]
        everyone = all(e or i in already for i, e in enumerate(stale))
        res["detection_ms"] = _ms(max(e["t"] for e in seen), start) if start and seen and everyone else None
        res["already_stale"] = already
        res["modules_stale"] = sum(1 for i, e in enumerate(stale) if e or i in already)
        res["stop_modes"] = sorted({e["mode"] for e in stale if e})
    elif kind == "flood":
        lines = [json.loads(x) for x in _read(Path(out["log_dir"]) / "flood.out").splitlines() if x.startswith("{")]
        res["sent"] = next((x["sent"] for x in lines if x.get("event") == "flood_stopped"), None)
    elif kind == "loss":
        res["percent"] = f["amount"]
    elif kind == "bandwidth":
        start = _action(rec, "bandwidth")
        res["kbit"] = f["amount"]
        res["dead_reckoning_modules"] = sum(1 for i in active if _first(modules[i], "status", start or 0,
                                                                          status="dead_reckoning"))
    return res


# -- the command --------------------------------------------------------------------------------
COLUMNS = (("scenario", 26), ("transport", 5), ("detection_ms", 10), ("recovery_ms", 10), ("escaped", 8),
           ("cycles_per_meter", 10), ("baseline_cycles_per_meter", 10), ("rejected", 9), ("within_limits", 7),
           ("crashes", 7))
HEADERS = {"scenario": "scenario", "transport": "link", "detection_ms": "detect ms", "recovery_ms": "recover ms",
           "escaped": "escaped", "cycles_per_meter": "cycles/m", "baseline_cycles_per_meter": "fault-free",
           "rejected": "rejected", "within_limits": "limits", "crashes": "crashes"}


def _cell(row: dict, key: str) -> str:
    v = row.get(key)
    if key == "crashes":
        return str(len(v)) if isinstance(v, list) else "-"
    if key == "within_limits":
        return "-" if v is None else ("ok" if v else "PAST")
    if v is None:
        return "-"
    if key == "escaped" and not v and row.get("unstable"):
        return "unstable"  # stopped by the blow-up check, not jammed or out of time
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.3f}" if key.endswith("per_meter") else f"{v:.0f}"
    return str(v)


def table(rows: list[dict]) -> str:
    lines = ["  ".join(HEADERS[k].ljust(w) for k, w in COLUMNS)]
    for r in rows:
        lines.append("  ".join(_cell(r, k).ljust(w) for k, w in COLUMNS))
    return "\n".join(lines)


def _seeds(text: str) -> list[int]:
    out = []
    for part in text.split(","):
        lo, _, hi = part.partition("-")
        out += list(range(int(lo), int(hi or lo) + 1))
    return out


_STOP_SIGNALS = (signal.SIGTERM, signal.SIGHUP, signal.SIGINT)  # each stops `snake faults` cleanly


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="snake faults", description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog="scenarios:\n" + "\n".join(f"  {s.name:26} {s.doc}" for s in SCENARIOS.values()))
    ap.add_argument("--scenario", action="append", choices=sorted(SCENARIOS), default=None,
                    help="run only these (repeatable; default: the issue's set, not the escape targets)")
    ap.add_argument("--json", type=Path, default=None, help="write rows and outcomes here")
    ap.add_argument("--seeds", type=_seeds, default=None, help="seeds, e.g. 3 or 0-9 (default: the scenario's)")
    ap.add_argument("--modules", type=int, default=None, help="robot size (default: the scenario's)")
    ap.add_argument("--duration", type=float, default=None, help="s per run (default: the scenario's)")
    ap.add_argument("--log-dir", type=Path, default=None)
    ap.add_argument("--no-baseline", action="store_true", help="skip the fault-free reference runs")
    ap.add_argument("--shape-grace", type=float, default=None,
                    help="s each module dead-reckons a late broadcast before its safe stop (default: the module's)")
    args = ap.parse_args(argv)
    ok, why = available()
    if not ok:
        print(f"snake faults: cannot run: {why}", file=sys.stderr)
        return 2
    names = args.scenario or list(DEFAULT_SET)
    log_root = Path(args.log_dir or tempfile.mkdtemp(prefix="snake-faults-"))
    rows: list[dict] = []
    for sig in _STOP_SIGNALS:
        signal.signal(sig, _interrupt)
    try:
        _run_all(args, names, log_root, rows)
        interrupted = False
    except KeyboardInterrupt as why:  # Ctrl-C or SIGTERM: the lab is removed, the rows so far kept
        print(f"snake faults: interrupted ({why or 'SIGINT'}); {len(rows)} runs finished", file=sys.stderr)
        interrupted = True
    print(table(rows))
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({"rows": rows, "log_dir": str(log_root), "interrupted": interrupted},
                                        indent=1, default=str))
    if interrupted:
        return 130
    for r in rows:  # one line per failed run or crashed process, naming it and its exit status
        if r.get("error"):
            print(f"snake faults: error: {r['scenario']} seed {r.get('seed')}: {r['error']}", file=sys.stderr)
        for c in r.get("crashes") or []:
            print(f"snake faults: error: {r['scenario']} seed {r.get('seed')}: {c['name']} exited {c.get('code')}"
                  f"{' with a traceback' if c.get('why') == 'traceback' else ''}", file=sys.stderr)
        if r.get("within_limits") is False:
            print(f"snake faults: error: {r['scenario']} seed {r.get('seed')}: a joint command went past the limit",
                  file=sys.stderr)
    return 0 if all(not r.get("error") and not r["crashes"] and r.get("within_limits") is not False
                    for r in rows) else 1


def _interrupt(signum, _frame):
    """SIGTERM/SIGHUP/SIGINT as Ctrl-C, once: the context managers then stop every process and remove
    the namespaces (SIGTERM's default action left both behind); a second signal cannot cut that short."""
    for sig in _STOP_SIGNALS:
        signal.signal(sig, signal.SIG_IGN)
    raise KeyboardInterrupt(signal.Signals(signum).name)


def _run_all(args, names: list[str], log_root: Path, rows: list) -> None:
    """Every scenario and seed of the command line, a row each appended to ``rows``."""
    baselines = {}
    for name in names:
        base_sc = SCENARIOS[name]
        for seed in (args.seeds or [base_sc.seed]):
            sc = replace(base_sc, seed=seed, **{k: v for k, v in (("modules", args.modules),
                                                                  ("duration", args.duration),
                                                                  ("shape_grace", args.shape_grace)) if v is not None})
            ref = None
            if not args.no_baseline and sc.faults:
                ref_sc = replace(SCENARIOS["escape-baseline" if sc.stop_on_escape else "baseline"], seed=seed,
                                 modules=sc.modules, duration=sc.duration, transport=sc.transport, rate=sc.rate)
                key = (ref_sc.seed, ref_sc.modules, ref_sc.duration, ref_sc.transport, ref_sc.stop_on_escape,
                       ref_sc.rate)
                if key not in baselines:
                    print(f"snake faults: fault-free reference, seed {seed} ...", file=sys.stderr, flush=True)
                    baselines[key] = (run_scenario(ref_sc, log_root / f"ref-{seed}-{sc.modules}-{sc.transport}")
                                      ["world"] or {})
                ref = baselines[key]
            print(f"snake faults: {sc.name} seed {seed} ({sc.modules} modules, {sc.transport}) ...", file=sys.stderr,
                  flush=True)
            try:
                out = run_scenario(sc, log_root / f"{sc.name}-{seed}")
            except (RuntimeError, TimeoutError, NetlabError) as err:
                print(f"snake faults: {sc.name}: {err}", file=sys.stderr)
                rows.append({"scenario": sc.name, "transport": sc.transport, "seed": seed, "error": str(err),
                             "crashes": []})
                continue
            row = analyse(out, ref)
            rows.append(row)
            print(table([row]).splitlines()[1], file=sys.stderr, flush=True)


if __name__ == "__main__":
    sys.exit(main())
