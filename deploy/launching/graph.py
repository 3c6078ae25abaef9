"""The process graph of one robot as data (dora's dataflow.yml): nodes, commands, rates, timeouts, restarts.

`snake launch` starts what this describes on one computer; `snake deploy`
(later) will hand the same nodes to the robot's computers. A node's command
is exactly what its computer runs (``snake module --index 3 ...``); the
launcher only adds where the hub is. `to_json`/`from_json` give the graph
as a file (``snake launch --print-graph``, ``--graph FILE``).
"""
from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field

from transport.args import DEFAULT_INPUT_TIMEOUT, DEFAULT_RESEND, run_argv

RESTART_POLICIES = ("never", "on-failure")
#: measured on the 2-core machine: one worker thread per Zenoh runtime serves 20 processes best
ZENOH_RUNTIME = "(app:(worker_threads:1),rx:(worker_threads:1))"
#: The environment of every node (and of the robot's systemd units, deploy/render.py): Zenoh's
#: runtimes at one worker thread each, and glibc's malloc at two arenas instead of one per
#: thread: at 18 modules x 100 Hz a module's RSS was 39.3-39.6 MB against 40.1-41.1 MB, at the same
#: CPU (one arena: 39.3-39.4 MB, slower fan-in; docs/design.md).
NODE_ENV = {"ZENOH_RUNTIME": ZENOH_RUNTIME, "MALLOC_ARENA_MAX": "2"}


@dataclass(frozen=True)
class Node:
    """One process: its name, role, command line, rate, input timeout and restart policy."""

    name: str
    role: str  # world | head | module
    command: tuple[str, ...]  # argv, starting with "snake"
    rate_hz: float
    inputs: tuple[str, ...]  # the streams it waits for (documentation and status)
    input_timeout_s: float
    restart: str = "never"  # never | on-failure
    max_restarts: int = 0
    env: dict = field(default_factory=lambda: dict(NODE_ENV))

    def __post_init__(self):
        if self.restart not in RESTART_POLICIES:
            raise ValueError(f"node {self.name}: restart must be one of {RESTART_POLICIES}, got {self.restart!r}")


@dataclass(frozen=True)
class Graph:
    robot: str
    mode: str
    nodes: tuple[Node, ...]

    def node(self, name: str) -> Node:
        return next(n for n in self.nodes if n.name == name)

    def by_role(self, role: str) -> list[Node]:
        return [n for n in self.nodes if n.role == role]


@dataclass(frozen=True)
class RunOptions:
    """What `snake launch` is asked for; every node's flags come from here."""

    robot: str = "sea"
    modules: int = 18
    controller: str = "amp-wave-phase"
    mode: str = "lockstep"
    rate: float = 200.0
    seed: int = 0
    duration: float = 120.0
    pegs: str | None = None  # a peg kind on top of the board; None: the board's
    board: str | None = None  # named peg board (sim_world.boards); None: the world's default
    spacing: float | None = None
    overrides: dict | None = None
    initial_phase: float = 0.0  # the seed's (launch computes it, sim_world.trial.initial_conditions)
    input_timeout: float = DEFAULT_INPUT_TIMEOUT
    resend: float = DEFAULT_RESEND
    stop_on_escape: bool = True
    module_restart: str = "never"  # lockstep results are only reproducible without restarts


def build_graph(o: RunOptions) -> Graph:
    """World, head and one node per module, all with the same run flags."""
    common = run_argv(o.controller, o.modules, o.mode, o.rate, o.initial_phase, o.overrides, o.robot)
    timing = ["--input-timeout", repr(o.input_timeout), "--resend", repr(o.resend)]
    world = ["snake", "world", *common, *timing, "--seed", str(o.seed), "--duration", repr(o.duration)]
    if o.pegs is not None:
        world += ["--pegs", o.pegs]
    if o.board is not None:
        world += ["--board", o.board]
    if o.spacing is not None:
        world += ["--spacing", repr(o.spacing)]
    if not o.stop_on_escape:
        world.append("--no-stop-on-escape")
    nodes = [Node("world", "world", tuple(world), o.rate, ("module/*/command",), o.input_timeout),
             Node("head", "head", ("snake", "head", *common, *timing), o.rate, ("module/*/feedback", "world/clock"),
                  o.input_timeout)]
    for i in range(o.modules):
        inputs: tuple[str, ...] = ("world/encoders",) if i % 2 else ("world/encoders", "head/shape")
        if o.controller.startswith("cpg") and i % 2 == 0:
            inputs += ("module/i-2/neighbor", "module/i+2/neighbor")
        nodes.append(Node(f"module{i}", "module", ("snake", "module", "--index", str(i), *common, *timing),
                          o.rate, inputs, o.input_timeout, restart=o.module_restart,
                          max_restarts=3 if o.module_restart == "on-failure" else 0))
    return Graph(o.robot, o.mode, tuple(nodes))


def to_json(graph: Graph) -> str:
    return json.dumps(asdict(graph), indent=1)


def from_json(text: str) -> Graph:
    data = json.loads(text)
    nodes = tuple(Node(**{**n, "command": tuple(n["command"]), "inputs": tuple(n["inputs"])}) for n in data["nodes"])
    return Graph(data["robot"], data["mode"], nodes)
