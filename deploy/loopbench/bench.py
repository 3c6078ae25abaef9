"""`snake bench loop` and `snake bench scale`: the distributed loop's latency, misses, CPU and memory.

Each measured run starts a whole process graph on this machine, as `snake
launch --mode realtime` does (deploy.launching.graph.build_graph, deploy.launching.launch.Supervisor,
one process group per node, a hub session served here), waits until the
world's clock runs with every process up (``--wait-for-all``), lets it settle
for ``--warmup`` s and measures for ``--seconds`` s, then stops every group.

Figures (all on ``time.monotonic()``, one clock for every process here):

- fan-in: from the head's ``put`` of shape state k to the arrival, in the
  head process's subscription callback, of the last active module's feedback
  whose ``shape_seq`` is k (deploy.loopbench.probe records both in the head).
  A broadcast misses its deadline when that fan-in is not complete within one
  control period (it never completes if some module never acted on state k).
- encoder -> command: from the world's ``put`` of encoder frame k to the
  arrival at the world of active module i's command made from frame k (its
  ``tick``), per command; late past one period or never: missed. (Pitch
  modules repeat their unchanged command only every PITCH_COMMAND_PERIOD.)
- skipped ticks: the fixed-rate loops' own count of ticks they could not
  start on time (FixedRate.missed, from each process's ``stopped`` event).
- CPU share (of one core) and resident memory of every process, from /proc,
  over the measured window; the head's controller ``step`` time.

`snake bench loop` runs ours and the same loop written directly on
zenoh-python (deploy.loopbench.baseline) one after the other at every rate (the
order alternates between rates) and gives the ratio of ours to it. `snake
bench scale` runs ours with more module processes at one rate, and the
lockstep throughput: simulated s per wall s of the distributed lockstep trial
against the in-process trial (sim_world.trial.run_trial) of the same seed.
The machine's load average is recorded before and after every run: figures
from a loaded machine are pessimistic.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import queue
import sys
from typing import Any
import tempfile
import time
from pathlib import Path

from deploy.launching.launch import STAR_ABOVE
from deploy.loopbench.probe import ENV as PROBE_ENV

STOP_GRACE = 10.0  # s: the probes write their records after SIGTERM
#: the runtime's targets: ratios within one run (ours against plain, in the head against the
#: controller bench, distributed against in-process), and the module's memory
TARGETS = {
    "fanin_p99_ratio_max": 1.5,
    "module_cpu_ratio_max": 1.25,
    "missed_over_plain_max": 0.01,  # share of broadcasts: one point
    "head_step_ratio_max": 1.5,
    "rss_mb_per_module_max": 40.0,
    "lockstep_wall_ratio_max": 3.0,
}


# -- /proc ----------------------------------------------------------------------------
CLK_TCK = os.sysconf("SC_CLK_TCK")


def proc_cpu_s(pid: int) -> float | None:
    try:
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
    except OSError:
        return None
    return (int(fields[11]) + int(fields[12])) / CLK_TCK  # utime + stime


def proc_rss_mb(pid: int) -> float | None:
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None


def proc_pss_uss_mb(pid: int) -> tuple[float | None, float | None]:
    """(proportional, private) resident MB from /proc/PID/smaps_rollup: shared library pages split or left out."""
    got = {}
    try:
        with open(f"/proc/{pid}/smaps_rollup") as f:
            for line in f:
                parts = line.split()
                if parts and parts[0] in ("Pss:", "Private_Clean:", "Private_Dirty:"):
                    got[parts[0]] = int(parts[1]) / 1024.0
    except OSError:
        return None, None
    uss = got.get("Private_Clean:", 0.0) + got.get("Private_Dirty:", 0.0) if got else None
    return got.get("Pss:"), uss


def machine_busy() -> tuple[float, float]:
    """(busy jiffies, total jiffies) of all CPUs, from /proc/stat."""
    with open("/proc/stat") as f:
        parts = [int(v) for v in f.readline().split()[1:]]
    idle = parts[3] + (parts[4] if len(parts) > 4 else 0)
    return float(sum(parts) - idle), float(sum(parts))


def load() -> list[float]:
    return [round(v, 2) for v in os.getloadavg()]


# -- statistics -----------------------------------------------------------------------
def stats_ms(values: list[float]) -> dict:
    """p50, p99, max (ms) and count of durations in s."""
    if not values:
        return {"n": 0, "p50": None, "p99": None, "max": None}
    v = sorted(values)

    def q(p):
        return 1e3 * v[min(len(v) - 1, max(0, int(math.ceil(p * len(v))) - 1))]

    return {"n": len(v), "p50": round(q(0.50), 3), "p99": round(q(0.99), 3), "max": round(1e3 * v[-1], 3)}


def fan_in(head: dict, responders: set[int], period: float, t0: float, t1: float) -> dict:
    """Broadcast k (put, in [t0, t1]) -> the last responder's feedback with shape_seq k (arrival)."""
    sent: dict[int, float] = {}
    for t, key, f, _dur in head["tx"]:
        if key.endswith("/head/shape") and "seq" in f and t0 <= t <= t1:
            sent.setdefault(f["seq"], t)
    arrivals: dict[int, dict[int, float]] = {}
    for t, key, f in head["rx"]:
        if "/feedback" in key and f.get("index") in responders and f.get("shape_seq") in sent:
            arrivals.setdefault(f["shape_seq"], {}).setdefault(f["index"], t)
    lat, incomplete, late = [], 0, 0
    for seq, t in sent.items():
        got = arrivals.get(seq, {})
        if len(got) < len(responders):
            incomplete += 1
            continue
        d = max(got.values()) - t
        lat.append(d)
        late += d > period
    n = len(sent)
    return {"ms": stats_ms(lat), "broadcasts": n, "incomplete": incomplete, "late": late,
            "missed_share": round((incomplete + late) / n, 5) if n else None}


def encoder_to_command(world: dict, responders: set[int], period: float, t0: float, t1: float) -> dict:
    """World frame k (put, in [t0, t1]) -> arrival of active module i's command made from frame k.

    Pitch modules send an unchanged command only every modules.policy.PITCH_COMMAND_PERIOD.
    """
    sent: dict[int, float] = {}
    for t, key, f, _dur in world["tx"]:
        if key.endswith("/world/encoders") and "tick" in f and t0 <= t <= t1:
            sent.setdefault(f["tick"], t)
    first: dict[tuple[int, int], float] = {}
    for t, key, f in world["rx"]:
        if "/command" in key and f.get("tick") in sent and f.get("index") is not None:
            first.setdefault((f["tick"], f["index"]), t)
    lat, missing, late, tick_max = [], 0, 0, []
    for k, t in sent.items():
        worst = 0.0
        for i in sorted(responders):
            a = first.get((k, i))
            if a is None:
                missing += 1
                worst = math.inf
                continue
            lat.append(a - t)
            late += a - t > period
            worst = max(worst, a - t)
        if math.isfinite(worst):
            tick_max.append(worst)
    n = len(sent) * len(responders)
    return {"ms": stats_ms(lat), "all_modules_ms": stats_ms(tick_max), "commands": n, "missing": missing,
            "late": late, "missed_share": round((missing + late) / n, 5) if n else None}


def skipped_ticks(events_by_node: dict[str, list[dict]], span: dict[str, float], rate: float) -> dict:
    """FixedRate.missed of each process's ``stopped`` event, as a share of the ticks it ran."""
    out = {}
    for role in ("head", "world", "module"):
        missed, ticks = 0, 0.0
        for name, events in events_by_node.items():
            if not name.startswith(role):
                continue
            for e in events:
                if e.get("event") == "stopped" and "missed_ticks" in e:
                    missed += int(e["missed_ticks"] or 0)
            ticks += span.get(name, 0.0) * rate
        out[role] = {"skipped": missed, "share": round(missed / ticks, 5) if ticks else None}
    return out


# -- one run --------------------------------------------------------------------------
@dataclasses.dataclass
class RunSpec:
    kind: str  # ours | plain | proto (ours with module_wrapper)
    modules: int
    rate: float
    seconds: float
    warmup: float
    controller: str = "amp-wave-phase"
    seed: int = 1  # 1: the trial runs its whole duration in this tree (others stop early as unstable)
    robot: str = "sea"
    pegs: str = "none"  # realtime runs: no pegs, so no run ends early as unstable inside the window
    startup_timeout: float = 180.0
    module_wrapper: str | None = None  # a module (or .py script) run instead of `snake module`: prototypes
    zenoh_config: str | None = None  # a JSON5 file every process loads (tuning experiments)
    client_mode: bool = False  # processes as Zenoh clients of a router hub (star instead of a mesh)


def _nodes(spec: RunSpec, probes: dict[str, Path]):
    from deploy.launching.graph import NODE_ENV, Node, RunOptions, build_graph

    env = dict(NODE_ENV)
    if spec.kind == "plain":
        common: tuple[str, ...] = ("--rate", repr(spec.rate), "--modules", str(spec.modules), "--robot", spec.robot)
        if spec.zenoh_config:
            common += ("--config", spec.zenoh_config)
        if spec.client_mode:
            common += ("--zenoh-mode", "client")
        base = (sys.executable, "-m", "deploy.loopbench.baseline")
        nodes = [Node("world", "world", (*base, "world", *common, "--seed", str(spec.seed), "--pegs", spec.pegs),
                      spec.rate, (), 1.0,
                      env={**env, PROBE_ENV: str(probes["world"])}),
                 Node("head", "head", (*base, "head", *common), spec.rate, (), 1.0,
                      env={**env, PROBE_ENV: str(probes["head"])})]
        nodes += [Node(f"module{i}", "module", (*base, "module", *common, "--index", str(i)), spec.rate, (), 1.0)
                  for i in range(spec.modules)]
        return nodes
    from sim_world.trial import start_phase

    phase = start_phase(spec.seed, spec.pegs, modules=spec.modules)
    options = RunOptions(robot=spec.robot, modules=spec.modules, controller=spec.controller, mode="realtime",
                         rate=spec.rate, seed=spec.seed, duration=3600.0, initial_phase=phase, pegs=spec.pegs,
                         stop_on_escape=False)
    nodes = []
    flags = (("--config", spec.zenoh_config) if spec.zenoh_config else ()) + \
        (("--zenoh-mode", "client") if spec.client_mode else ())
    for node in build_graph(options).nodes:
        node = dataclasses.replace(node, command=(*node.command, *flags))
        if node.role in ("head", "world"):
            node = dataclasses.replace(node, command=(sys.executable, "-m", "deploy.loopbench.probe", *node.command[1:]),
                                       env={**node.env, PROBE_ENV: str(probes[node.role])})
        elif node.role == "module" and spec.module_wrapper and spec.kind == "proto":
            run = (spec.module_wrapper,) if spec.module_wrapper.endswith(".py") else ("-m", spec.module_wrapper)
            node = dataclasses.replace(node, command=(sys.executable, *run, *node.command[1:]))
        nodes.append(node)
    return nodes


def run_once(spec: RunSpec, log_dir: Path, say=print) -> dict:
    """Start the graph, wait for the world's first tick, measure, stop every group; the figures."""
    import zenoh

    from deploy.launching.launch import Supervisor
    from transport.config import SessionSettings, build_config, free_tcp_endpoint
    from transport.runtime import parse_events

    log_dir.mkdir(parents=True, exist_ok=True)
    probes = {r: log_dir / f"{r}.probe.json" for r in ("head", "world")}
    for p in probes.values():
        p.unlink(missing_ok=True)
    hub = free_tcp_endpoint()
    if spec.kind == "plain":
        from deploy.loopbench.baseline import plain_config

        conf = plain_config(hub, serve=True, mode="router" if spec.client_mode else "peer")
        extra = {}
    else:
        conf = build_config(SessionSettings(robot=spec.robot, hub=hub, serve_hub=True,
                                            mode="router" if spec.client_mode else None))
        extra = {"world": ["--wait-for-all", "--startup-timeout", repr(spec.startup_timeout),
                           "--json", str(log_dir / "world.json")]}
    period = 1.0 / spec.rate
    load_before = load()
    sup = Supervisor(hub, log_dir, extra=extra)
    out: dict[str, Any] = {"kind": spec.kind, "topology": "star" if spec.client_mode else "mesh", "modules": spec.modules,
           "rate_hz": spec.rate, "seconds": spec.seconds,
           "warmup_s": spec.warmup, "load_before": load_before}
    session = zenoh.open(conf)
    t_start = time.monotonic()
    try:
        for node in _nodes(spec, probes):
            sup.start(node)
        world = sup.running["world"]
        deadline = time.monotonic() + spec.startup_timeout + 30.0
        first = None
        while first is None:
            if time.monotonic() > deadline:
                raise RuntimeError(f"{spec.kind}: the world did not start within {spec.startup_timeout} s "
                                   f"(logs in {log_dir})")
            ended = sup.check()
            if ended or world.proc.poll() is not None:
                names = [r.node.name for r in ended] or ["world"]
                raise RuntimeError(f"{spec.kind}: {names} exited during start-up (logs in {log_dir})")
            try:
                line = world.lines.get(timeout=0.1)
            except queue.Empty:
                continue
            if line and line.startswith("{") and "progress" in line:
                first = time.monotonic()
        out["startup_s"] = round(first - t_start, 2)
        time.sleep(spec.warmup)
        pids = {name: run.proc.pid for name, run in sup.running.items()}
        cpu0 = {name: proc_cpu_s(pid) for name, pid in pids.items()}
        busy0 = machine_busy()
        t0 = time.monotonic()
        time.sleep(spec.seconds)
        t1 = time.monotonic()
        cpu1 = {name: proc_cpu_s(pid) for name, pid in pids.items()}
        busy1 = machine_busy()
        rss = {name: proc_rss_mb(pid) for name, pid in pids.items()}
        pss_uss = {name: proc_pss_uss_mb(pid) for name, pid in pids.items()}
        dead = [r.node.name for r in sup.check()]
        if world.proc.poll() is not None:
            dead.append("world")
        out["died_during_run"] = dead  # e.g. the world's trial stopped (unstable): the window is partial
    finally:
        sup.stop_all(STOP_GRACE)
        session.close()
    out["load_after"] = load()
    out["machine_busy_share"] = round((busy1[0] - busy0[0]) / max(1.0, busy1[1] - busy0[1]), 3)
    wall = t1 - t0

    def cpu_share(name):
        a, b = cpu0.get(name), cpu1.get(name)
        return None if a is None or b is None else (b - a) / wall

    modules = [f"module{i}" for i in range(spec.modules)]
    mod_cpu = [c for c in (cpu_share(m) for m in modules) if c is not None]
    mod_rss = [r for r in (rss.get(m) for m in modules) if r is not None]
    out["cpu_share"] = {
        "head": _round(cpu_share("head")), "world": _round(cpu_share("world")),
        "module_mean": _round(sum(mod_cpu) / len(mod_cpu)) if mod_cpu else None,
        "module_max": _round(max(mod_cpu)) if mod_cpu else None,
        "all_processes": _round(sum(c for c in (cpu_share(n) for n in pids) if c is not None)),
    }
    out["rss_mb"] = {"head": _round(rss.get("head"), 1), "world": _round(rss.get("world"), 1),
                     "module_mean": _round(sum(mod_rss) / len(mod_rss), 1) if mod_rss else None,
                     "module_max": _round(max(mod_rss), 1) if mod_rss else None}
    mod_pss = [p for p in (pss_uss.get(m, (None, None))[0] for m in modules) if p is not None]
    mod_uss = [u for u in (pss_uss.get(m, (None, None))[1] for m in modules) if u is not None]
    out["rss_mb"].update(module_pss_mean=_round(sum(mod_pss) / len(mod_pss), 1) if mod_pss else None,
                         module_private_mean=_round(sum(mod_uss) / len(mod_uss), 1) if mod_uss else None)
    records = {}
    for role, path in probes.items():
        if not path.exists():
            raise RuntimeError(f"{spec.kind}: no probe record from the {role} (logs in {log_dir})")
        records[role] = json.loads(path.read_text())
    responders = set(range(0, spec.modules, 2))  # the active joints: the head subscribes to their feedback only
    out["fanin"] = fan_in(records["head"], responders, period, t0, t1)
    out["encoder_to_command"] = encoder_to_command(records["world"], responders, period, t0, t1)
    steps = [s for s, t in zip(records["head"].get("step_s", []), records["head"].get("step_t", [])) if t0 <= t <= t1]
    puts = [d for t, key, _f, d in records["head"]["tx"] if key.endswith("/head/shape") and t0 <= t <= t1]
    out["head_step_us"] = _us(steps) if steps else None
    cpu_steps = [s for s, t in zip(records["head"].get("step_cpu_s", []), records["head"].get("step_t", []))
                 if t0 <= t <= t1]
    out["head_step_cpu_us"] = _us(cpu_steps) if cpu_steps else None
    out["head_put_us"] = _us(puts)
    if spec.kind == "plain":
        out["skipped_ticks"] = {r: {"skipped": records[r]["extra"].get("missed_ticks"),
                                    "share": _share(records[r]["extra"])} for r in ("head", "world")}
    else:
        events, span = {}, {}
        for name in ["head", "world", *modules]:
            path = log_dir / f"{name}.log"
            ev = parse_events(path.read_text(errors="replace")) if path.exists() else []
            events[name] = ev
            ts = [e["t"] for e in ev if e.get("event") in ("up", "first_tick", "stopped")]
            span[name] = (max(ts) - min(ts)) if len(ts) >= 2 else 0.0
        out["skipped_ticks"] = skipped_ticks(events, span, spec.rate)
    out["log_dir"] = str(log_dir)
    return out


def _share(extra: dict):
    ticks = (extra.get("ticks") or 0) + (extra.get("missed_ticks") or 0)
    return round(extra.get("missed_ticks", 0) / ticks, 5) if ticks else None


def _us(values: list[float]) -> dict:
    s = stats_ms(values)
    return {k: (round(v * 1e3, 1) if isinstance(v, float) else v) for k, v in s.items()}


def _round(v, nd=3):
    return None if v is None else round(v, nd)


# -- lockstep throughput ------------------------------------------------------------------
def lockstep_throughput(modules: int, seed: int, duration: float, controller: str, log_dir: Path) -> dict:
    """Simulated s per wall s: the distributed lockstep trial (snake launch) and the in-process one."""
    from deploy.launching.graph import RunOptions
    from deploy.launching.launch import launch
    from sim_world.params import RobotParams
    from sim_world.trial import TrialConfig, run_trial, start_phase

    phase = start_phase(seed, modules=modules)
    load_before = load()
    options = RunOptions(modules=modules, controller=controller, mode="lockstep", seed=seed, duration=duration,
                         initial_phase=phase, stop_on_escape=False)
    meter = TickCpu()
    res = launch(options, log_dir / "lockstep.json", log_dir=log_dir / "lockstep", show_status=False,
                 on_progress=meter.see)
    if res.result is None:
        raise RuntimeError(f"lockstep launch exited {res.code} (logs in {res.log_dir})")
    d = res.result
    robot = RobotParams() if modules == RobotParams().n_modules else RobotParams(n_modules=modules)
    config = TrialConfig(controller=controller, seed=seed, duration=duration, robot=robot, stop_on_escape=False)
    ip = run_trial(config)
    dist_rt = d["sim_time_s"] / max(d["wall_time_s"], 1e-9)
    ip_rt = ip.sim_time_s / max(ip.wall_time_s, 1e-9)
    return {"modules": modules, "seed": seed, "sim_s": d["sim_time_s"], "load_before": load_before,
            "distributed": {"wall_s": round(d["wall_time_s"], 3), "realtime_factor": round(dist_rt, 3),
                            "wall_s_with_startup": round(res.wall_s, 2)},
            "in_process": {"wall_s": round(ip.wall_time_s, 3), "realtime_factor": round(ip_rt, 3)},
            "distributed_over_in_process": round(dist_rt / ip_rt, 4),
            "same_result": bool(abs(d["distance_m"] - ip.distance_m) < 1e-12 and d["sim_time_s"] == ip.sim_time_s),
            "critical_path": meter.result(), "load_after": load()}


#: Sequential message hops of one lockstep tick k -> k+1: two branches leave the world's
#: encoders of tick k and run in parallel; tick k+1 starts when both have arrived. The world
#: branch: world -> every module (encoders k), module -> world (command k), then the world steps
#: and sends the encoders of k+1. The head branch: active module -> head (feedback k), head ->
#: modules (state k+1). A CPG module's neighbour phases of k travel with its feedback (one hop).
#: ``hops_per_tick`` is the longer branch.
LOCKSTEP_HOPS = {
    "world": ("world->module encoders k", "module->world command k"),
    "head": ("active module->head feedback k", "head->module state k+1"),
}


def _node_kind(cmdline: list[str]) -> tuple[str, int | None] | None:
    """("world" | "head" | "module", module index) of a `snake` node's command line, or None."""
    at = next((i for i, a in enumerate(cmdline) if a == "snake_cli" or a.endswith("/snake")), None)
    kind = cmdline[at + 1] if at is not None and at + 1 < len(cmdline) else None
    if kind not in ("world", "head", "module"):
        return None
    if kind == "module" and "--index" in cmdline:
        i = cmdline.index("--index")
        return kind, int(cmdline[i + 1]) if i + 1 < len(cmdline) and cmdline[i + 1].isdigit() else None
    return kind, None


class TickCpu:
    """CPU s per lockstep tick of each process kind, from /proc/<pid>/stat (utime + stime).

    ``see`` is the launcher's progress callback (one call per world progress line, with the
    world's tick): it samples the CPU time of every child of this process. The figure of a
    process is its CPU between the first and the last sample over the ticks between them.
    """

    def __init__(self):
        self.first: dict[int, tuple[float, int]] = {}  # pid -> (cpu s, tick)
        self.last: dict[int, tuple[float, int]] = {}
        self.kinds: dict[int, tuple[str, int | None]] = {}
        self.wall: list[tuple[float, int]] = []  # (world's wall s, tick) of the first and the last call

    def see(self, progress: dict) -> None:
        tick = progress.get("tick")
        if not isinstance(tick, int):
            return
        wall = progress.get("wall")
        if isinstance(wall, (int, float)):
            self.wall = [self.wall[0] if self.wall else (float(wall), tick), (float(wall), tick)]
        for pid in _children(os.getpid()):
            if pid not in self.kinds:
                try:
                    with open(f"/proc/{pid}/cmdline", "rb") as f:
                        kind = _node_kind(f.read().decode(errors="replace").split("\0"))
                except OSError:
                    continue
                if kind is None:
                    continue
                self.kinds[pid] = kind
            cpu = proc_cpu_s(pid)
            if cpu is None:
                continue
            self.first.setdefault(pid, (cpu, tick))
            self.last[pid] = (cpu, tick)

    def result(self) -> dict:
        per: dict[str, list[float]] = {"world": [], "head": [], "active_module": [], "pitch_module": []}
        for pid, (kind, index) in self.kinds.items():
            (c0, k0), (c1, k1) = self.first.get(pid, (0.0, 0)), self.last.get(pid, (0.0, 0))
            if k1 <= k0:
                continue
            name = kind if kind != "module" else ("pitch_module" if index is not None and index % 2 else
                                                  "active_module")
            per[name].append((c1 - c0) / (k1 - k0))
        (w0, t0), (w1, t1) = self.wall if len(self.wall) == 2 else ((0.0, 0), (0.0, 0))
        return {"cpu_ms_per_tick": {k: (round(1e3 * sum(v) / len(v), 3) if v else None) for k, v in per.items()},
                "wall_ms_per_tick": round(1e3 * (w1 - w0) / (t1 - t0), 3) if t1 > t0 else None,
                "processes": {k: len(v) for k, v in per.items()},
                "hops_per_tick": max(len(h) for h in LOCKSTEP_HOPS.values()),
                "hops": {k: list(v) for k, v in LOCKSTEP_HOPS.items()}}


def _children(pid: int) -> list[int]:
    """Direct children of ``pid`` (/proc/<pid>/task/*/children)."""
    out: list[int] = []
    try:
        tasks = os.listdir(f"/proc/{pid}/task")
    except OSError:
        return out
    for tid in tasks:
        try:
            with open(f"/proc/{pid}/task/{tid}/children") as f:
                out += [int(x) for x in f.read().split()]
        except (OSError, ValueError):
            continue
    return out


# -- tables ---------------------------------------------------------------------------
def _f(v, fmt="{:.2f}"):
    return "-" if v is None else fmt.format(v)


def run_row(r: dict) -> str:
    fi, ec = r["fanin"], r["encoder_to_command"]
    sk = r["skipped_ticks"]
    kind = r["kind"] + (" (star)" if r.get("topology") == "star" else "") + \
        (" (world ended early)" if r.get("died_during_run") else "")
    return (f"| {kind} | {r['modules']} | {r['rate_hz']:.0f} | {_f(fi['ms']['p50'])} | {_f(fi['ms']['p99'])} | "
            f"{_f(fi['ms']['max'])} | {_f(_pct100(fi['missed_share']), '{:.2f}')} | "
            f"{_f(ec['ms']['p50'])} | {_f(ec['ms']['p99'])} | {_f(ec['ms']['max'])} | "
            f"{_f(_pct100(ec['missed_share']), '{:.2f}')} | "
            f"{_f(_pct(sk.get('head')), '{:.1f}')} / {_f(_pct(sk.get('module')), '{:.1f}')} / "
            f"{_f(_pct(sk.get('world')), '{:.1f}')} | "
            f"{_f(_pct100(r['cpu_share']['module_mean']), '{:.1f}')} | "
            f"{_f(r['rss_mb']['module_max'], '{:.1f}')} | "
            f"{_f(r['head_step_us']['p50'] if r.get('head_step_us') else None, '{:.0f}')} | "
            f"{_f(100 * r['machine_busy_share'], '{:.0f}')} | {r['load_before'][0]:.1f} -> {r['load_after'][0]:.1f} |")


def _pct100(share):
    return None if share is None else 100 * share


def _pct(entry):
    return None if not entry or entry.get("share") is None else 100 * entry["share"]


RUN_HEADER = ("| loop | modules | Hz | fan-in p50 ms | p99 | max | missed % | enc->cmd p50 ms | p99 | max | "
              "missed % | skipped ticks % head / module / world | CPU % per module | RSS MB per module (max) | "
              "head step µs p50 | machine busy % | load 1-min before -> after |\n"
              "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")


def markdown(result: dict) -> str:
    lines = [RUN_HEADER] + [run_row(r) for r in result.get("runs", [])]
    if result.get("ratios"):
        lines += ["", "| loop | Hz | modules | fan-in p99 / plain's | fan-in p50 / plain's | enc->cmd p99 / plain's | "
                  "module CPU / plain's | missed - plain's (points) |", "|---|---|---|---|---|---|---|---|"]
        for q in result["ratios"]:
            lines.append(f"| {q['kind']} | {q['rate_hz']:.0f} | {q['modules']} | {_f(q['fanin_p99'])} | "
                         f"{_f(q['fanin_p50'])} | {_f(q['enc_cmd_p99'])} | {_f(q['module_cpu'])} | "
                         f"{_f(_pct100(q['missed_over_plain']))} |")
    steps = [r for r in result.get("runs", []) if r.get("head_step_bench_us") and r.get("head_step_us")]
    if steps:
        lines += ["", "| head step | Hz | modules | in the head p50 µs (wall) | its CPU p50 µs | controller bench µs | "
                  "wall / bench | one step a period, alone: CPU µs | in the head CPU / that |",
                  "|---|---|---|---|---|---|---|---|---|"]
        for r in steps:
            wall, cpu, bench = r["head_step_us"]["p50"], (r.get("head_step_cpu_us") or {}).get("p50"), \
                r["head_step_bench_us"]
            cold = r.get("head_step_cold_bench_us")
            lines.append(f"| {r['kind']} | {r['rate_hz']:.0f} | {r['modules']} | {_f(wall, '{:.0f}')} | "
                         f"{_f(cpu, '{:.0f}')} | {_f(bench, '{:.0f}')} | {_f(wall / bench)} | {_f(cold, '{:.0f}')} | "
                         f"{_f(None if cpu is None or not cold else cpu / cold)} |")
    ls = result.get("lockstep")
    if ls:
        lines += ["", "| lockstep trial | modules | sim s | wall s | sim s per wall s | load 1-min |",
                  "|---|---|---|---|---|---|",
                  f"| distributed | {ls['modules']} | {ls['sim_s']:.1f} | {ls['distributed']['wall_s']:.1f} | "
                  f"{ls['distributed']['realtime_factor']:.2f} | {ls['load_before'][0]:.1f} |",
                  f"| in-process | {ls['modules']} | {ls['sim_s']:.1f} | {ls['in_process']['wall_s']:.1f} | "
                  f"{ls['in_process']['realtime_factor']:.2f} | {ls['load_after'][0]:.1f} |"]
        cp = ls.get("critical_path")
        if cp:
            cpu = cp["cpu_ms_per_tick"]
            lines += ["", "| lockstep critical path | world | head | active module | pitch module | hops per tick |"
                      " wall ms per tick |", "|---|---|---|---|---|---|---|",
                      f"| CPU ms per tick | {_f(cpu['world'], '{:.3f}')} | {_f(cpu['head'], '{:.3f}')} | "
                      f"{_f(cpu['active_module'], '{:.3f}')} | {_f(cpu['pitch_module'], '{:.3f}')} | "
                      f"{cp['hops_per_tick']} | {_f(cp['wall_ms_per_tick'])} |"]
    return "\n".join(lines)


def ratios(runs: list[dict]) -> list[dict]:
    out = []
    for i, r in enumerate(runs):
        if r["kind"] == "plain":
            continue
        plain = [(abs(j - i), j) for j, p in enumerate(runs)
                 if p["kind"] == "plain" and p["rate_hz"] == r["rate_hz"] and p["modules"] == r["modules"]]
        if not plain:
            continue
        p = runs[min(plain)[1]]  # the plain run beside it (--repeat alternates the order)

        def ratio(a, b):
            return None if a is None or not b else float(f"{a / b:.3g}")  # 3 significant digits

        missed, plain_missed = r["fanin"]["missed_share"], p["fanin"]["missed_share"]
        out.append({"kind": r["kind"], "rate_hz": r["rate_hz"], "modules": r["modules"],
                    "module_cpu": ratio(r["cpu_share"]["module_mean"], p["cpu_share"]["module_mean"]),
                    "missed_over_plain": None if missed is None or plain_missed is None
                    else round(missed - plain_missed, 5),
                    "fanin_p99": ratio(r["fanin"]["ms"]["p99"], p["fanin"]["ms"]["p99"]),
                    "fanin_p50": ratio(r["fanin"]["ms"]["p50"], p["fanin"]["ms"]["p50"]),
                    "enc_cmd_p99": ratio(r["encoder_to_command"]["ms"]["p99"], p["encoder_to_command"]["ms"]["p99"])})
    return out


def targets(result: dict) -> dict:
    """Each target this result can judge: met (True/False) with the figure. A target judged on
    several runs (--repeat) is met when every run meets it, and its value lists theirs."""
    judged: dict[str, list] = {}

    def judge(key: str, value, met: bool) -> None:
        judged.setdefault(key, []).append((value, met))

    for r in result.get("runs", []):
        if r["kind"] != "ours":
            continue
        size = f"{r['modules']}x{r['rate_hz']:.0f}hz"
        if r["rss_mb"]["module_max"] is not None:
            judge(f"rss_le_40mb_{size}", r["rss_mb"]["module_max"],
                  r["rss_mb"]["module_max"] <= TARGETS["rss_mb_per_module_max"])
        step, bench = (r.get("head_step_us") or {}).get("p50"), r.get("head_step_bench_us")
        if step is not None and bench:
            value = float(f"{step / bench:.3g}")
            judge(f"head_step_ratio_{size}", value, value <= TARGETS["head_step_ratio_max"])
    for q in result.get("ratios", []):
        if q["kind"] != "ours":
            continue
        size = f"{q['modules']}x{q['rate_hz']:.0f}hz"
        judge(f"fanin_p99_ratio_{size}", q["fanin_p99"], _le(q["fanin_p99"], TARGETS["fanin_p99_ratio_max"]))
        judge(f"module_cpu_ratio_{size}", q["module_cpu"], _le(q["module_cpu"], TARGETS["module_cpu_ratio_max"]))
        judge(f"missed_over_plain_{size}", q["missed_over_plain"],
              _le(q["missed_over_plain"], TARGETS["missed_over_plain_max"]))
    ls = result.get("lockstep")
    if ls:
        value = float(f"{1 / ls['distributed_over_in_process']:.3g}")  # distributed wall / in-process wall
        judge("lockstep_wall_ratio", value, value <= TARGETS["lockstep_wall_ratio_max"])
    return {key: {"value": runs[0][0] if len(runs) == 1 else [v for v, _ in runs], "met": all(m for _, m in runs)}
            for key, runs in judged.items()}


def _le(v, lim):
    return v is not None and v <= lim


# -- entry points -----------------------------------------------------------------------
def _common(ap: argparse.ArgumentParser) -> None:
    ap.add_argument("--seconds", type=float, default=10.0, help="measured window per run, s (default 10)")
    ap.add_argument("--warmup", type=float, default=2.0, help="s after the first tick before measuring (default 2)")
    ap.add_argument("--controller", default="amp-wave-phase")
    ap.add_argument("--pegs", default="none", choices=("none", "irregular", "square", "hex"),
                    help="peg field of the realtime runs' world (default none: no run ends early as unstable)")
    ap.add_argument("--json", type=Path, default=None, help="write the figures here")
    ap.add_argument("--log-dir", type=Path, default=None, help="logs and probe records (default: a temp dir)")
    # experiments: a prototype script run instead of `snake module` (an extra "proto" run beside ours),
    # a Zenoh JSON5 file for every process
    ap.add_argument("--module-wrapper", default=None, help=argparse.SUPPRESS)
    ap.add_argument("--zenoh-config", default=None, help=argparse.SUPPRESS)
    ap.add_argument("--client-mode", action="store_true",
                    help=f"every process a Zenoh client of the hub's router (a star), as above {STAR_ABOVE} "
                         "modules, instead of a peer mesh; the plain loop too")


def _finish(result: dict, args) -> int:
    result["targets"] = targets(result)
    result["machine"] = {"cpus": os.cpu_count(), "load_end": load()}
    table = markdown(result)
    result["markdown"] = table
    print(table)
    if result["targets"]:
        print("\ntargets: " + ", ".join(f"{k} {'met' if v['met'] else 'MISSED'} ({v['value']})"
                                        for k, v in result["targets"].items()))
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(result, indent=1))
    return 1 if result.get("errors") else 0


def _attempt(result: dict, spec: RunSpec, log_dir: Path) -> dict | None:
    """One run into result["runs"], or its failure into result["errors"] (the bench goes on)."""
    try:
        r = run_once(spec, log_dir)
    except RuntimeError as err:
        _say(f"bench: run failed: {err}")
        result.setdefault("errors", []).append({"kind": spec.kind, "modules": spec.modules, "rate_hz": spec.rate,
                                                "error": str(err)})
        return None
    if spec.kind == "ours":
        warm, cold = controller_bench_us(spec.controller, spec.modules, 1.0 / spec.rate)
        r["head_step_bench_us"], r["head_step_cold_bench_us"] = round(warm, 1), round(cold, 1)
    result["runs"].append(r)
    return r


def controller_bench_us(controller: str, modules: int, period: float) -> tuple[float, float]:
    """The head step of this controller in this process now (µs): `snake bench controller`'s
    figure (back to back, the median of batches), the reference of the step measured inside
    the run just ended, and the CPU time of a step taken once per ``period`` (1 s of them)."""
    from head_planner.bench import cold_head_step_us, warm_head_step_us

    return (warm_head_step_us(controller, modules, batches=11, per_batch=100),
            cold_head_step_us(controller, modules, period, steps=int(round(1.0 / period))))


def _say(text: str) -> None:
    print(text, file=sys.stderr, flush=True)


def runnable_rate(rate: float) -> str | None:
    """None if the PyBullet world can run at ``rate``, else why not (its period must be whole physics steps)."""
    from sim_world.params import WorldParams

    dt = WorldParams().physics_dt
    steps = (1.0 / rate) / dt
    if abs(steps - round(steps)) > 1e-9 or round(steps) < 1:
        return (f"{rate:g} Hz: the control period {1e3 / rate:g} ms is not a whole number of the world's "
                f"{1e3 * dt:g} ms physics steps (runnable: 800/k Hz, e.g. 100, 200, 400)")
    return None


def loop_main(argv: list[str] | None = None) -> int:
    """`snake bench loop [--rates 100 200 500] [--modules 18] [--seconds S] [--json FILE]`."""
    ap = argparse.ArgumentParser(prog="snake bench loop", description="Realtime loop latency: ours vs plain Zenoh.")
    ap.add_argument("--rates", type=float, nargs="+", default=[100.0, 200.0, 400.0],
                    help="control rates, Hz (default 100 200 400: the world's 1.25 ms physics step rules out 500)")
    ap.add_argument("--modules", type=int, default=18)
    ap.add_argument("--repeat", type=int, default=1, help="runs of each kind per rate (alternating order)")
    ap.add_argument("--no-baseline", action="store_true", help="ours only")
    _common(ap)
    args = ap.parse_args(argv)
    if not 2 <= args.modules <= 256 or args.seconds <= 0 or any(r <= 0 for r in args.rates):
        print("snake bench loop: --modules 2..256, positive --seconds and --rates", file=sys.stderr)
        return 2
    root = Path(args.log_dir or tempfile.mkdtemp(prefix="snake-bench-loop-"))
    result: dict[str, Any] = {"bench": "loop", "load_start": load(), "runs": [], "skipped_rates": {}}
    n = 0
    for rate in args.rates:
        why = runnable_rate(rate)
        if why:
            _say(f"bench loop: skipping {why}")
            result["skipped_rates"][f"{rate:g}"] = why
            continue
        for rep in range(args.repeat):
            kinds = ["ours"] if args.no_baseline else (["ours", "plain"] if n % 2 == 0 else ["plain", "ours"])
            if args.module_wrapper:
                kinds.insert(1, "proto")
            n += 1
            for kind in kinds:
                spec = RunSpec(kind, args.modules, rate, args.seconds, args.warmup, args.controller,
                               pegs=args.pegs, module_wrapper=args.module_wrapper, zenoh_config=args.zenoh_config,
                               client_mode=args.client_mode or args.modules > STAR_ABOVE)
                _say(f"bench loop: {kind}, {args.modules} modules, {rate:.0f} Hz, {args.seconds:.0f} s "
                     f"(load {load()[0]:.1f})")
                r = _attempt(result, spec, root / f"{kind}-{rate:.0f}hz-{args.modules}-{rep}")
                if r is not None:
                    _say(run_row(r))
    result["ratios"] = ratios(result["runs"])
    return _finish(result, args)


def scale_main(argv: list[str] | None = None) -> int:
    """`snake bench scale [--modules 18 36 72] [--rate 100] [--seconds S] [--json FILE]`, and lockstep throughput."""
    ap = argparse.ArgumentParser(prog="snake bench scale", description="More module processes; lockstep throughput.")
    ap.add_argument("--modules", type=int, nargs="+", default=[18, 36, 72])
    ap.add_argument("--rate", type=float, default=100.0)
    ap.add_argument("--baseline", action="store_true", help="also the plain-Zenoh loop at every size")
    ap.add_argument("--lockstep-modules", type=int, default=18)
    ap.add_argument("--lockstep-duration", type=float, default=10.0,
                    help="s of simulated time of the lockstep trials (0: skip them)")
    ap.add_argument("--seed", type=int, default=1, help="trial seed of every run (default 1: runs its whole duration)")
    _common(ap)
    args = ap.parse_args(argv)
    if any(not 2 <= m <= 256 for m in args.modules) or args.rate <= 0 or args.seconds <= 0:
        print("snake bench scale: --modules 2..256, positive --rate and --seconds", file=sys.stderr)
        return 2
    if runnable_rate(args.rate):
        print(f"snake bench scale: {runnable_rate(args.rate)}", file=sys.stderr)
        return 2
    root = Path(args.log_dir or tempfile.mkdtemp(prefix="snake-bench-scale-"))
    result: dict[str, Any] = {"bench": "scale", "load_start": load(), "runs": []}
    for m in args.modules:
        for kind in (["ours", "plain"] if args.baseline else ["ours"]) + (["proto"] if args.module_wrapper else []):
            _say(f"bench scale: {kind}, {m} modules, {args.rate:.0f} Hz, {args.seconds:.0f} s (load {load()[0]:.1f})")
            spec = RunSpec(kind, m, args.rate, args.seconds, args.warmup, args.controller, seed=args.seed,
                           pegs=args.pegs, startup_timeout=60.0 + 3.0 * m, module_wrapper=args.module_wrapper,
                           zenoh_config=args.zenoh_config, client_mode=args.client_mode or m > STAR_ABOVE)
            r = _attempt(result, spec, root / f"{kind}-{args.rate:.0f}hz-{m}")
            if r is not None:
                _say(run_row(r))
    result["ratios"] = ratios(result["runs"])
    if args.lockstep_duration > 0:
        _say(f"bench scale: lockstep trial, {args.lockstep_modules} modules, seed {args.seed}, "
             f"{args.lockstep_duration:.0f} s sim, distributed then in-process (load {load()[0]:.1f})")
        result["lockstep"] = lockstep_throughput(args.lockstep_modules, args.seed, args.lockstep_duration,
                                                 args.controller, root)
    return _finish(result, args)
