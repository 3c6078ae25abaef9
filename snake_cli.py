"""The `snake` command: one entry point, each subcommand a `main(argv) -> int` in its package.

Subcommands are imported lazily so that `snake module` on a module computer never
imports PyBullet or plotting libraries; `snake --help` and `snake bench --help` list
them from the tables below and import none of them.
"""
from __future__ import annotations

import importlib
import sys
from typing import Callable

DIST_NAME = "snake-shape-control"

#: subcommand -> ("package.module:function", one-line description); `bench` has its own second level.
COMMANDS: dict[str, tuple[str, str]] = {
    "shape": ("head_planner.shape_bench:main", "the controller alone against scripted pushes, no physics"),
    "trial": ("deploy.launching.launch:trial_main", "one simulated trial, in process or distributed (--mode)"),
    "demo": ("deploy.launching.demo:demo_main", "the distributed system in one command: a lockstep trial, 20 processes"),
    "module": ("modules.process:main", "one SEA module's process (read encoders, update, command the motor)"),
    "head": ("head_planner.process:main", "the head process: feedback in, shape state out"),
    "world": ("sim_world.process:main", "the PyBullet world standing in for the robot"),
    "launch": ("deploy.launching.launch:launch_main", "serve the hub, start and supervise a run's processes"),
    "record": ("deploy.recording.record:main", "record a robot's key space into an MCAP file"),
    "replay": ("deploy.recording.replay:main", "republish a recording on a robot's key space"),
    "status": ("deploy.recording.status:main", "a live table of a running robot"),
    "plot": ("deploy.recording.plots:main", "the figures of a recorded run or a result file"),
    "deploy": ("deploy.cli:main", "put the robot on its computers (certs, render, push, router, ...)"),
    "faults": ("deploy.faultlab.faults:main", "inject faults into a realtime run, measure what the system did"),
}
BENCH_DESCRIPTION = "benchmarks (snake bench --help lists them)"
BENCHES: dict[str, tuple[str, str]] = {
    "controller": ("head_planner.bench:main", "microseconds per head step and per module setpoint"),
    "world": ("sim_world.cli:bench_world_main", "real-time factor of one simulated trial, then where the time goes"),
    "fig6": ("sim_world.bench.fig6:fig6_main", "the paper's peg-array comparison (Fig. 6)"),
    "spacing": ("sim_world.bench.fig6:spacing_main", "cycles per metre against peg spacing, per lattice and controller"),
    "compliance": ("sim_world.bench.compliance:main",
                   "a compliant controller's gains scaled against the open-loop wave: does compliance matter"),
    "tune": ("sim_world.bench.tune:main", "an Optuna study of a controller's gains on the tuning seeds"),
    "loop": ("deploy.loopbench.bench:loop_main", "the distributed loop's latency, misses, CPU and memory"),
    "scale": ("deploy.loopbench.bench:scale_main", "more module processes: the loop's rates and lockstep throughput"),
    "messages": ("transport.bench:main", "strict decode and encode of every message type against a bare msgpack unpackb"),
}


def _load(target: str | tuple[str, str]) -> Callable[[list[str]], int | None]:
    spec = target[0] if isinstance(target, tuple) else target
    module_name, func = spec.split(":")
    return getattr(importlib.import_module(module_name), func)


def version() -> str:
    from importlib.metadata import PackageNotFoundError
    from importlib.metadata import version as dist_version

    try:
        return dist_version(DIST_NAME)
    except PackageNotFoundError:
        return "unknown (not installed)"


def _table(rows: dict[str, str]) -> str:
    width = max(len(name) for name in rows)
    return "\n".join(f"  {name:<{width}}  {text}" for name, text in rows.items())


def _usage() -> str:
    rows = {name: text for name, (_, text) in COMMANDS.items()}
    rows["bench"] = BENCH_DESCRIPTION
    return ("usage: snake [--version] [--help] COMMAND [ARGS]\n\n"
            "Shape-based compliant control of a series-elastic snake robot over Zenoh.\n\n"
            f"commands:\n{_table(rows)}\n\n"
            "`snake COMMAND --help` describes a command's options.")


def _bench_usage() -> str:
    return ("usage: snake bench BENCH [ARGS]\n\n"
            f"benches:\n{_table({name: text for name, (_, text) in BENCHES.items()})}\n\n"
            "`snake bench BENCH --help` describes a bench's options.")


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if not argv:
        print(_usage(), file=sys.stderr)
        return 2
    if argv[0] in ("-h", "--help"):
        print(_usage())
        return 0
    if argv[0] in ("-V", "--version"):
        print(f"snake {version()}")
        return 0
    command, rest = argv[0], argv[1:]
    if command == "bench":
        if rest[:1] in (["-h"], ["--help"]):
            print(_bench_usage())
            return 0
        if not rest or rest[0] not in BENCHES:
            what = f"unknown bench {rest[0]!r}\n" if rest else ""
            print(f"snake bench: {what}{_bench_usage()}", file=sys.stderr)
            return 2
        target, rest = BENCHES[rest[0]][0], rest[1:]
    elif command in COMMANDS:
        target = COMMANDS[command][0]
    else:
        print(f"snake: unknown command {command!r}\n{_usage()}", file=sys.stderr)
        return 2
    from transport.runtime import own_process_exit

    own_process_exit()  # this process is the command's: its exit may be bounded (transport.runtime.exit_within)
    try:
        return int(_load(target)(rest) or 0)
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
