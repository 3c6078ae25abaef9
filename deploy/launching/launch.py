"""`snake launch`: serve the hub, start the graph's processes, supervise them, stop them all.

Every node runs in its own process group (its own session), so a Ctrl-C at
the terminal reaches only the launcher, which then stops the nodes in order:
SIGTERM to each group, a bounded wait, SIGKILL for any left. A node that dies
is restarted if its policy says so; the run ends when the world ends, or
when the world or the head dies (a run cut short). The world's stdout carries
its progress (JSON lines); module feedback and HeadStatus, read over Zenoh,
give the rest of the status line.

Exits: a node that exits non-zero (and is not restarted) is named on one line with
its exit status, and the launcher exits 1. A run cut short still leaves its result
file: the world's own (it writes one when stopped), or, when the world itself died
(a SIGKILL leaves nothing), the launcher's, from the world's last progress line;
either is marked ``"partial": true`` with the ``"reason"``. Every flag is checked
(``check_options``) before any process starts.
"""
from __future__ import annotations

import argparse
import json
import os
import queue
import signal
import subprocess
import sys
import tempfile
import threading
import time
from typing import Any
from dataclasses import dataclass, field
from pathlib import Path

from deploy.launching.graph import Graph, Node, RunOptions, build_graph, to_json
from transport.args import DEFAULT_CONTROLLER, TIME_MODES, json_object, positive
from transport.runtime import STACKS_SIGNAL, wake_on_stop

STOP_GRACE = 5.0  # s between SIGTERM and SIGKILL
STACKS_WAIT = 0.5  # s a late node has to write its stacks (STACKS_SIGNAL) before the SIGKILL
STOPPED_OK = (0, 130, 143)  # exit statuses of a node stopped by SIGTERM (or a signal: < 0)
STATUS_PERIOD = 0.5  # s
#: Above this many modules the processes are Zenoh clients of the launcher's router session
#: (a star) instead of a full peer mesh: 72 peers make ~2,700 links and did not start in
#: 276 s; as clients they started in 12 s (docs/benchmarks.md).
STAR_ABOVE = 24
WORLD_NICE = -5  # the simulated world's scheduling priority (raise_world_priority)


def resolve(command: tuple[str, ...]) -> list[str]:
    """``snake ...`` as this interpreter runs it (the module computer runs the same ``snake`` command)."""
    if command and command[0] == "snake":
        return [sys.executable, "-m", "snake_cli", *command[1:]]
    return list(command)


@dataclass
class Running:
    node: Node
    proc: subprocess.Popen
    log_path: Path
    restarts: int = 0
    lines: "queue.SimpleQueue | None" = None


def _reader(stream, out: queue.SimpleQueue) -> None:
    for line in stream:
        out.put(line)
    out.put(None)


def raise_world_priority(pid: int) -> str:
    """The simulated world stands in for physics, which a robot's computers cannot starve:
    on one machine it gets the CPU before the modules (set before its Zenoh threads exist,
    which inherit it). Needs root or CAP_SYS_NICE; without, it keeps normal priority.
    Returns what was done, for the run's record."""
    try:
        os.setpriority(os.PRIO_PROCESS, pid, WORLD_NICE)
        return f"nice {WORLD_NICE}"
    except OSError as err:
        return f"normal priority ({err.strerror})"


@dataclass
class Supervisor:
    """Starts nodes, restarts them by policy, stops every process group it started."""

    hub: str
    log_dir: Path
    extra: dict = field(default_factory=dict)  # node name -> extra argv
    common: list = field(default_factory=list)  # extra argv of every node
    running: dict = field(default_factory=dict)  # name -> Running
    events: list = field(default_factory=list)  # (time, name, what) for the record

    def start(self, node: Node, restarts: int = 0) -> Running:
        argv = resolve(node.command) + ["--hub", self.hub] + self.common + self.extra.get(node.name, [])
        env = dict(os.environ, PYTHONUNBUFFERED="1", **node.env)
        log_path = self.log_dir / f"{node.name}.log"
        with open(log_path, "a") as log:
            proc = subprocess.Popen(argv, stdout=subprocess.PIPE if node.role == "world" else subprocess.DEVNULL,
                                    stderr=log, stdin=subprocess.DEVNULL, env=env, start_new_session=True,
                                    text=True)
        run = Running(node, proc, log_path, restarts)
        if node.role == "world":
            self.events.append((time.monotonic(), node.name, raise_world_priority(proc.pid)))
            run.lines = queue.SimpleQueue()
            wake_on_stop(run.lines)  # None: the reader's end, or a stop signal's wake-up
            threading.Thread(target=_reader, args=(proc.stdout, run.lines), daemon=True).start()
        self.running[node.name] = run
        self.events.append((time.monotonic(), node.name, f"started pid {proc.pid}"))
        return run

    def check(self) -> list[Running]:
        """Nodes that exited since the last check (restarted where the policy says so)."""
        ended = []
        for name, run in list(self.running.items()):
            code = run.proc.poll()
            if code is None or run.node.role == "world":
                continue
            self.events.append((time.monotonic(), name, f"exited {code}"))
            del self.running[name]
            ended.append(run)
            if code != 0 and run.node.restart == "on-failure" and run.restarts < run.node.max_restarts:
                self.start(run.node, run.restarts + 1)
        return ended

    def stop_all(self, grace: float = STOP_GRACE) -> None:
        """SIGTERM every group, wait up to ``grace``, SIGKILL what is left; reap everything."""
        runs = list(self.running.values())
        stop_groups([run.proc for run in runs], grace)
        for run in runs:
            if run.node.role != "world":  # the world's status is the run's
                self.events.append((time.monotonic(), run.node.name, f"stopped {run.proc.returncode}"))
        self.running.clear()

    def pids(self) -> list[int]:
        return [r.proc.pid for r in self.running.values()]


def stop_groups(procs: list[subprocess.Popen], grace: float, resume: bool = False) -> set[int]:
    """SIGTERM every process group (after SIGCONT if `resume`: a frozen one cannot stop), wait
    up to `grace`, then SIGKILL every group (a node's own children must not outlive it) and reap.
    A node still running when the grace ran out first gets STACKS_SIGNAL, so its log shows
    where it waits. Returns the pids that were still running then."""
    for proc in procs:
        if resume:
            signal_group(proc, signal.SIGCONT)
        signal_group(proc, signal.SIGTERM)
    deadline = time.monotonic() + grace
    for proc in procs:
        try:
            proc.wait(max(0.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            pass
    late = {proc.pid for proc in procs if proc.poll() is None}
    for proc in procs:
        if proc.pid in late:
            signal_group(proc, STACKS_SIGNAL)
    if late:
        time.sleep(STACKS_WAIT)
    for proc in procs:
        signal_group(proc, signal.SIGKILL)
        try:
            proc.wait(2.0)
        except subprocess.TimeoutExpired:
            pass
    return late


def signal_group(proc: subprocess.Popen, sig: int) -> None:
    """Signal a child's process group; one that is gone already is not an error."""
    try:
        os.killpg(proc.pid, sig)
    except (ProcessLookupError, PermissionError):
        pass


class StatusView:
    """The launcher's own view over Zenoh: HeadStatus, and module feedback sampled in short bursts.

    Every received message costs this machine ~0.2 ms of CPU; all feedback at the
    control rate would make the launcher the costliest process of the run. So
    feedback is subscribed for ``SAMPLE_FOR`` s every ``SAMPLE_EVERY`` s (loop rates
    and statuses move slowly); HeadStatus comes at 10 Hz anyway.
    """

    SAMPLE_EVERY, SAMPLE_FOR = 2.0, 0.25  # s

    def __init__(self, session, robot: str, n_modules: int):
        from transport import keys
        from transport.messages import HeadStatus, ModuleFeedback
        from transport.session import Decoded, Decoder, latest_value_subscriber

        self.session, self.robot, self.n = session, robot, n_modules
        self.feedback_key = keys.all_feedback(robot)
        self.feedback_decoder = Decoder(robot, ModuleFeedback)
        self.feedback: Any = None  # a Decoded while sampling, else None
        self.sample_until = 0.0
        self.next_sample = 0.0
        self.head = Decoded(latest_value_subscriber(session, keys.head_status(robot)), Decoder(robot, HeadStatus))
        self.modules: dict[int, tuple] = {}  # index -> (feedback, arrival)
        self.head_status: tuple[Any, float] | None = None  # (HeadStatus, seen)

    def poll(self, now: float) -> None:
        from transport.session import Decoded, latest_per_key_subscriber

        if self.feedback is None and now >= self.next_sample:
            self.feedback = Decoded(latest_per_key_subscriber(self.session, self.feedback_key, capacity=512),
                                    self.feedback_decoder)
            self.sample_until, self.next_sample = now + self.SAMPLE_FOR, now + self.SAMPLE_EVERY
        if self.feedback is not None:
            for msg in self.feedback.take(now).values():
                self.modules[msg.index] = (msg, now)
            if now >= self.sample_until:
                self.feedback.close()
                self.feedback = None
        head = self.head.latest(now)
        if head is not None:
            self.head_status = (head, now)

    def summary(self, now: float) -> dict:
        fresh = [fb for fb, at in self.modules.values() if now - at < 2.5 * self.SAMPLE_EVERY]
        rates = sorted(fb.loop_rate_hz for fb in fresh)
        statuses: dict[str, int] = {}
        for fb in fresh:
            statuses[fb.status] = statuses.get(fb.status, 0) + 1
        head = self.head_status[0] if self.head_status and now - self.head_status[1] < 2.0 else None
        return {"modules_fresh": len(fresh), "rate_min": rates[0] if rates else 0.0,
                "rate_median": rates[len(rates) // 2] if rates else 0.0, "statuses": statuses,
                "head": head}

    def close(self) -> None:
        if self.feedback is not None:
            self.feedback.close()
        self.head.close()


def exit_text(code: int) -> str:
    """An exit status as people read it: "1", or "-9 (SIGKILL)" for a signal."""
    if code < 0:
        try:
            return f"{code} ({signal.Signals(-code).name})"
        except ValueError:
            return str(code)
    return str(code)


def check_options(o: RunOptions) -> None:
    """Everything a run's processes would refuse, refused here first (ValueError, one line):
    the module count, controller, overrides (types, and the ranges of the head's broadcast), rate,
    board and seed."""
    from head_planner.process import make_head_spec
    from modules.core import make_spec
    from sim_world.boards import board
    from sim_world.cli import MAX_SEED
    from transport.messages import MAX_MODULES

    if isinstance(o.modules, bool) or not isinstance(o.modules, int) or not 2 <= o.modules <= MAX_MODULES:
        raise ValueError(f"--modules must be 2..{MAX_MODULES}, got {o.modules}")
    if isinstance(o.seed, bool) or not isinstance(o.seed, int) or not 0 <= o.seed <= MAX_SEED:
        raise ValueError(f"--seed must be 0..2^63-1, got {o.seed}")
    if o.board is not None:
        board(o.board)
    make_head_spec(o.controller, o.modules, o.overrides, o.initial_phase, o.rate)
    make_spec(0, o.modules, o.controller, o.overrides, o.initial_phase, o.rate)


def partial_result(options: RunOptions, progress: dict | None, reason: str) -> dict:
    """The record of a run whose world left no result: what its last progress line said."""
    p = progress or {}
    return {"partial": True, "reason": reason, "controller": options.controller, "seed": options.seed,
            "mode": options.mode, "modules": options.modules, "board": options.board,
            "sim_time_s": p.get("t", 0.0), "displacement_m": p.get("displacement_m"), "escaped": None,
            "last_progress": progress}


def status_line(progress: dict | None, view: dict, n_modules: int) -> str:
    parts = []
    if progress:
        parts.append(f"t {progress['t']:6.1f}/{progress['duration']:.0f} s")
        parts.append(f"disp {progress['displacement_m']:.2f} m")
        if progress.get("wait_ms_p50") is not None:
            parts.append(f"tick wait p50 {progress['wait_ms_p50']:.1f} ms")
        rt = progress["t"] / progress["wall"] if progress.get("wall") else 0.0
        parts.append(f"{rt:.2f}x real time")
    parts.append(f"modules {view['modules_fresh']}/{n_modules}")
    parts.append(f"loop {view['rate_median']:.0f} Hz (min {view['rate_min']:.0f})")
    head = view["head"]
    if head is not None:
        parts.append(f"head {'degraded' if head.degraded else 'ok'}, {head.n_windows} windows, "
                     f"rejected {sum(head.rejected.values())}")
    else:
        parts.append("head -")
    bad = {k: v for k, v in view["statuses"].items() if k != "ok"}
    if bad:
        parts.append(" ".join(f"{k}={v}" for k, v in bad.items()))
    return " | ".join(parts)


@dataclass
class LaunchResult:
    code: int
    result: dict | None  # the world's result of a whole run (None: failed or cut short)
    json_path: Path
    log_dir: Path
    wall_s: float
    events: list
    reason: str | None = None  # why the run failed or was cut short (one line)
    partial: dict | None = None  # what json_path holds of a run cut short


def launch(options: RunOptions, json_path: Path | None = None, plot: Path | None = None, hub: str | None = None,
           log_dir: Path | None = None, show_status: bool = True, on_progress=None,
           graph: Graph | None = None, join: bool = False, record: Path | None = None) -> LaunchResult:
    """Run the graph to the world's end (or a stop signal); return the world's trial JSON.

    Serves the hub at ``hub`` (a free loopback port if None), or with ``join``
    connects to a hub someone else serves (two robots on one hub). ``record``: a
    `snake record` node (deploy/recording/record.py) is started first and waited for, so the file
    holds the run from its first tick.
    """
    from transport.config import SessionSettings, build_config, free_tcp_endpoint
    from transport.runtime import StopFlag
    from transport.session import open_session

    wall0 = time.monotonic()
    graph = graph or build_graph(options)
    hub = hub or free_tcp_endpoint()
    log_dir = Path(log_dir or tempfile.mkdtemp(prefix=f"snake-{options.robot}-"))
    log_dir.mkdir(parents=True, exist_ok=True)
    json_path = Path(json_path) if json_path else log_dir / "result.json"
    world_extra = ["--json", str(json_path)] + (["--plot", str(plot)] if plot else [])
    stop = StopFlag().install()
    if join and not hub:
        raise ValueError("join needs the hub's endpoint")
    star = options.modules > STAR_ABOVE and not join
    conf = build_config(SessionSettings(robot=options.robot, hub=hub, serve_hub=not join,
                                        mode="router" if star else None))
    sup = Supervisor(hub, log_dir, extra={"world": world_extra},
                     common=["--zenoh-mode", "client"] if star else [])
    code, progress, seen = 1, None, []
    failures: list[str] = []  # one line per node that died
    cut_short: str | None = None
    tty = show_status and sys.stderr.isatty()
    with open_session(conf) as session:
        view = StatusView(session, options.robot, options.modules)
        try:
            if record is not None:
                from deploy.recording.record import recorder_node, wait_ready

                sup.start(recorder_node(options, record))
                if not wait_ready(session, options.robot, stop):
                    print(f"snake launch: the recorder did not come up (log {log_dir / 'recorder.log'})",
                          file=sys.stderr)
            for node in graph.nodes:
                sup.start(node)
            world = sup.running["world"]
            next_status = time.monotonic()
            while not stop:
                while True:
                    try:
                        line = world.lines.get(timeout=0.05)
                    except queue.Empty:
                        break
                    if line is None:
                        break
                    try:
                        msg = json.loads(line)
                    except json.JSONDecodeError:
                        continue
                    if "progress" in msg:
                        progress = msg["progress"]
                        if on_progress is not None:
                            on_progress(progress)
                for run in sup.check():
                    rc = run.proc.returncode
                    restarted = run.node.name in sup.running
                    print(("\n" if tty else "") + f"snake launch: {run.node.name} exited {exit_text(rc)}"
                          f"{', restarted' if restarted else ''} (log {run.log_path})", file=sys.stderr)
                    if rc != 0 and not restarted:
                        failures.append(f"{run.node.name} exited {exit_text(rc)}")
                    if run.node.role == "head" and not restarted and cut_short is None:
                        cut_short = f"head exited {exit_text(rc)}"
                if cut_short is not None:  # no head: the world's run is over; it writes what it has
                    signal_group(world.proc, signal.SIGTERM)
                    try:
                        world.proc.wait(STOP_GRACE)
                    except subprocess.TimeoutExpired:
                        pass
                now = time.monotonic()
                view.poll(now)
                if now >= next_status:
                    next_status = now + STATUS_PERIOD
                    seen.append(view.summary(now))
                    if show_status:
                        _show(status_line(progress, seen[-1], options.modules), tty)
                if world.proc.poll() is not None:
                    code = world.proc.returncode
                    if code != 0 and cut_short is None:
                        failures.append(f"world exited {exit_text(code)}")
                        cut_short = f"world exited {exit_text(code)}"
                    break
            if stop:
                code = 130
            elif cut_short is not None and code in (0, 130):
                code = 1  # the world stopped because a node died: not the user's stop
        finally:
            if tty:
                print(file=sys.stderr)
            sup.stop_all()
            view.close()
    for line in _stderr_lines(sup, log_dir):  # nodes that died after the world, while stopping
        failures.append(line)
    written = None
    if json_path.exists() and (code == 0 or cut_short is not None):
        try:
            written = json.loads(json_path.read_text())
        except json.JSONDecodeError:
            written = None
    if cut_short is not None and not stop:
        written = {**written, "partial": True, "reason": cut_short} if written else \
            partial_result(options, progress, cut_short)
    if written is not None:  # what the launcher saw, beside the trial's own keys
        written["launch"] = launch_record(seen, sup.events, time.monotonic() - wall0)
        json_path.parent.mkdir(parents=True, exist_ok=True)
        json_path.write_text(json.dumps(written, indent=1))
    reason = "; ".join(dict.fromkeys(failures)) or None
    if code == 0 and reason is not None:
        code = 1
    if cut_short is not None and code == 0:
        code = 1
    if code not in (0, 130):
        if cut_short is not None:
            print(f"snake launch: error: {reason or cut_short}; run cut short, partial result {json_path}, "
                  f"logs in {log_dir}", file=sys.stderr)
        else:
            print(f"snake launch: error: {reason or f'world exited {exit_text(code)}'}; logs in {log_dir}",
                  file=sys.stderr)
        code = 1
    whole = written if written is not None and not written.get("partial") and code == 0 else None
    return LaunchResult(code, whole, json_path, log_dir, time.monotonic() - wall0, sup.events, reason or cut_short,
                        written if written is not None and written.get("partial") else None)


def _stderr_lines(sup: Supervisor, log_dir: Path) -> list[str]:
    """Nodes that exited non-zero at the stop (their exit after SIGTERM is not a failure: a
    signal's status or 0 is; anything else is, e.g. a traceback on the way out)."""
    out = []
    for _t, name, what in sup.events:
        code = what.split()[1] if what.startswith("stopped ") else None
        if code is not None and code.lstrip("-").isdigit() and int(code) not in STOPPED_OK and int(code) > 0:
            out.append(f"{name} exited {code}")
    return out


def _show(text: str, tty: bool) -> None:
    print(("\r" + text + "\x1b[K") if tty else text, end="" if tty else "\n", file=sys.stderr, flush=True)


def launch_record(seen: list[dict], events: list, wall_s: float) -> dict:
    """Loop rates (median over the run of each moment's median and minimum), statuses, head rejections."""
    live = [v for v in seen if v["modules_fresh"]]
    heads = [v["head"] for v in seen if v["head"] is not None]
    medians = sorted(v["rate_median"] for v in live)
    return {
        "wall_s": wall_s,
        "loop_rate_hz_median": medians[len(medians) // 2] if medians else 0.0,
        "loop_rate_hz_min": min((v["rate_min"] for v in live), default=0.0),
        "modules_fresh_max": max((v["modules_fresh"] for v in live), default=0),
        "statuses_seen": sorted({k for v in live for k in v["statuses"]}),
        "head_rejected": dict(heads[-1].rejected) if heads else {},
        "head_degraded_seen": any(h.degraded for h in heads),
        "events": [[round(t - events[0][0], 3), name, what] for t, name, what in events] if events else [],
    }


def _tail(path: Path, n: int = 15) -> None:
    if path.exists():
        for line in path.read_text().splitlines()[-n:]:
            print(f"  {line}", file=sys.stderr)


def options_from_args(args) -> RunOptions:
    from sim_world.trial import start_phase

    phase = start_phase(args.seed, args.pegs, args.spacing, args.modules,
                        **({"board": args.board} if args.board is not None else {}))
    return RunOptions(robot=args.robot, modules=args.modules, controller=args.controller, mode=args.mode,
                      rate=args.rate, seed=args.seed, duration=args.duration, pegs=args.pegs, spacing=args.spacing,
                      overrides=args.overrides, initial_phase=phase, input_timeout=args.input_timeout,
                      stop_on_escape=not args.no_stop_on_escape, board=args.board)


def add_launch_arguments(ap: argparse.ArgumentParser) -> argparse.ArgumentParser:
    from sim_world.boards import BOARD_NAMES
    from sim_world.cli import seed_arg
    from sim_world.pegs import PEG_KINDS
    from transport.config import _robot_arg

    ap.add_argument("--modules", type=int, default=18)
    ap.add_argument("--controller", default=DEFAULT_CONTROLLER)
    ap.add_argument("--mode", choices=TIME_MODES, default="lockstep")
    ap.add_argument("--seed", type=seed_arg, default=0)
    ap.add_argument("--board", choices=BOARD_NAMES, default=None,
                    help="named peg board (sim_world.boards; default: the world's)")
    ap.add_argument("--robot", type=_robot_arg, default="sea")
    ap.add_argument("--duration", type=positive, default=120.0, help="time limit, s of simulated time")
    ap.add_argument("--pegs", choices=PEG_KINDS, default=None, help="a peg kind on top of the board (default: the board's)")
    ap.add_argument("--spacing", type=positive, default=None, help="peg spacing, m")
    ap.add_argument("--overrides", type=json_object, default=None)
    ap.add_argument("--rate", type=positive, default=200.0, help="control rate, Hz")
    ap.add_argument("--input-timeout", type=positive, default=1.0, help="lockstep input timeout, s")
    ap.add_argument("--no-stop-on-escape", action="store_true")
    ap.add_argument("--json", type=Path, default=None, help="write the trial result here")
    ap.add_argument("--plot", type=Path, default=None, help="write a top-view PNG here")
    ap.add_argument("--hub", default=None, help="hub endpoint to serve (default: a free loopback port)")
    ap.add_argument("--join", action="store_true", help="connect to the hub at --hub instead of serving it")
    ap.add_argument("--log-dir", type=Path, default=None, help="one log file per node (default: a temp dir)")
    ap.add_argument("--record", type=Path, default=None, metavar="FILE.mcap",
                    help="record the run's key space to this MCAP file (`snake record` as one more node)")
    return ap


def launch_main(argv: list[str]) -> int:
    """`snake launch ...`."""
    ap = argparse.ArgumentParser(prog="snake launch", description="Run the robot's processes: world, head, modules.")
    add_launch_arguments(ap)
    ap.add_argument("--print-graph", action="store_true", help="print the process graph as JSON and exit")
    args = ap.parse_args(argv)
    if args.join and not args.hub:
        print("snake launch: error: --join needs --hub ENDPOINT", file=sys.stderr)
        return 2
    try:
        if not 2 <= args.modules <= 256:
            raise ValueError(f"--modules must be 2..256, got {args.modules}")
        options = options_from_args(args)
        check_options(options)
        graph = build_graph(options)
    except ValueError as err:
        print(f"snake launch: error: {err}", file=sys.stderr)
        return 2
    if args.print_graph:
        print(to_json(graph))
        return 0
    if args.join and not args.hub:
        print("snake launch: error: --join needs --hub ENDPOINT", file=sys.stderr)
        return 2
    out = launch(options, args.json, args.plot, args.hub, args.log_dir, graph=graph, join=args.join,
                 record=args.record)
    if out.result is not None:
        r = out.result
        print(f"{r['controller']} seed {r['seed']} ({options.mode}, {options.modules} module processes): "
              f"{r['cycles_per_meter']:.3f} cycles/m over {r['distance_m']:.3f} m, "
              f"{'escaped' if r['escaped'] else 'did not escape'} after {r['sim_time_s']:.1f} s sim, "
              f"wall {out.wall_s:.1f} s ({r['sim_time_s'] / max(r['wall_time_s'], 1e-9):.2f}x real time); "
              f"logs {out.log_dir}")
    return out.code



def trial_main(argv: list[str]) -> int:
    """`snake trial [--mode inprocess|lockstep|realtime] ...`: one trial, in this process or distributed."""
    from sim_world.cli import run_inprocess, trial_parser

    parser = trial_parser("snake trial")
    parser.add_argument("--mode", choices=("inprocess", *TIME_MODES), default="inprocess",
                        help="inprocess (default), or distributed through `snake launch`")
    args = parser.parse_args(argv)
    if args.mode == "inprocess":
        return run_inprocess(args)
    return trial_through_launch(args)


def trial_through_launch(args) -> int:
    """`snake trial --mode lockstep|realtime`: the same trial, distributed (sim_world.cli's flags)."""
    from sim_world.trial import start_phase

    try:
        phase = start_phase(args.seed, args.pegs, args.spacing, board=args.board)
        options = RunOptions(controller=args.controller, mode=args.mode, seed=args.seed, duration=args.duration,
                             pegs=args.pegs, spacing=args.spacing, overrides=args.overrides, initial_phase=phase,
                             board=args.board)
        check_options(options)
    except ValueError as err:
        print(f"snake trial: error: {err}", file=sys.stderr)
        return 2
    out = launch(options, args.json, args.plot)
    if out.result is None:
        return out.code or 1
    r = out.result
    print(f"{r['controller']} seed {r['seed']} ({args.mode}): {r['cycles_per_meter']:.3f} cycles/m over "
          f"{r['distance_m']:.3f} m, {'escaped' if r['escaped'] else 'did not escape'} after "
          f"{r['sim_time_s']:.1f} s, {r['jams']} jams, wall {out.wall_s:.1f} s")
    return 0
