"""The `snake` command: one entry point, each subcommand a `main(argv) -> int` in its package.

Subcommands are imported lazily so that `snake module` on a module computer never
imports PyBullet or plotting libraries.
"""
from __future__ import annotations

import importlib
import sys

#: subcommand -> "package.module:function"; `bench` has its own second level.
COMMANDS = {
    "shape": "head_planner.shape_bench:main",
    "trial": "sim_world.cli:trial_main",
    "demo": "deploy.demo:demo_main",
    "module": "modules.process:main",
    "head": "head_planner.process:main",
    "world": "sim_world.process:main",
    "launch": "deploy.launch:launch_main",
    "record": "deploy.record:main",
    "replay": "deploy.replay:main",
    "status": "deploy.status:main",
    "plot": "deploy.plots:main",
    "deploy": "deploy.cli:main",
    "faults": "deploy.faults:main",
}
BENCHES = {
    "controller": "head_planner.bench:main",
    "world": "sim_world.cli:bench_world_main",
    "fig6": "sim_world.bench_fig6:fig6_main",
    "spacing": "sim_world.bench_fig6:spacing_main",
    "tune": "sim_world.tune:main",
    "loop": "deploy.bench_loop:loop_main",
    "scale": "deploy.bench_loop:scale_main",
}


def _load(target: str):
    module_name, func = target.split(":")
    return getattr(importlib.import_module(module_name), func)


def _usage() -> str:
    names = ", ".join(sorted(COMMANDS) + ["bench"])
    benches = ", ".join(sorted(BENCHES))
    return f"usage: snake COMMAND [ARGS]\n  commands: {names}\n  snake bench {{{benches}}} [ARGS]"


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if not argv or argv[0] in ("-h", "--help"):
        print(_usage())
        return 0 if argv else 2
    command, rest = argv[0], argv[1:]
    if command == "bench":
        if not rest or rest[0] not in BENCHES:
            print(f"snake bench: choose one of {', '.join(sorted(BENCHES))}", file=sys.stderr)
            return 2
        target, rest = BENCHES[rest[0]], rest[1:]
    elif command in COMMANDS:
        target = COMMANDS[command]
    else:
        print(f"snake: unknown command {command!r}\n{_usage()}", file=sys.stderr)
        return 2
    try:
        return int(_load(target)(rest) or 0)
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
