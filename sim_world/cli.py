"""The in-process trial's flags and runs: `snake trial` (deploy.launching.launch adds --mode), `snake bench world`."""
from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING

from sim_world.boards import BOARD_NAMES, DEFAULT_BOARD
from sim_world.pegs import PEG_KINDS
from transport.args import json_object, positive

if TYPE_CHECKING:
    from sim_world.trial import TrialResult


#: seeds are numpy SeedSequence entropy: non-negative integers (this bound keeps them in uint64)
MAX_SEED = 2**63 - 1


def seed_arg(text: str) -> int:
    """--seed: an integer 0..2^63-1, or a clear error."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if not 0 <= value <= MAX_SEED:
        raise argparse.ArgumentTypeError(f"must be 0..2^63-1, got {text}")
    return value


def trial_parser(prog: str) -> argparse.ArgumentParser:
    """The flags of one trial of the peg-array experiment."""
    parser = argparse.ArgumentParser(prog=prog, description="Run one trial of the peg-array experiment.")
    parser.add_argument("--controller", required=True, help="controller name (head_planner.controller)")
    parser.add_argument("--seed", type=seed_arg, default=0, help="trial seed: pegs and initial conditions")
    parser.add_argument("--board", choices=BOARD_NAMES, default=DEFAULT_BOARD,
                        help=f"named peg board (sim_world.boards), default {DEFAULT_BOARD}")
    parser.add_argument("--pegs", choices=PEG_KINDS, default=None, help="peg kind, overriding the board's")
    parser.add_argument("--spacing", type=positive, default=None,
                        help="peg spacing, m (lattice spacing, or irregular mean spacing), overriding the board's")
    parser.add_argument("--duration", type=positive, default=120.0, help="time limit, s of simulated time")
    parser.add_argument("--overrides", type=json_object, default=None, help="controller parameters, JSON object")
    parser.add_argument("--json", type=Path, default=None, help="write the result here")
    parser.add_argument("--plot", type=Path, default=None, help="write a top-view PNG here")
    return parser


def _config(args):
    from sim_world.trial import trial_config

    return trial_config(args.seed, args.pegs, args.spacing, board=args.board, controller=args.controller,
                        duration=args.duration, overrides=args.overrides)


def _summary(result) -> str:
    return (f"{result.controller} seed {result.seed}: {result.cycles_per_meter:.3f} cycles/m over "
            f"{result.distance_m:.3f} m, {'escaped' if result.escaped else 'did not escape'} after "
            f"{result.sim_time_s:.1f} s, {result.jams} jams, |tau_ext| p95 "
            f"{result.loads.get('p95_abs_torque', 0.0):.2f} N*m, wall {result.wall_time_s:.1f} s "
            f"({result.sim_time_s / max(result.wall_time_s, 1e-9):.1f}x real time)")


def _run(prog: str, args) -> TrialResult | None:
    """The trial of these flags, or None once the error is printed (exit status 2)."""
    from sim_world.trial import run_trial

    try:
        return run_trial(_config(args))
    except ValueError as err:  # unknown controller, bad overrides, impossible pegs
        print(f"{prog}: error: {err}", file=sys.stderr)
        return None


def _write_outputs(result, json_path: Path | None, plot_path: Path | None) -> None:
    if json_path is not None:
        json_path.parent.mkdir(parents=True, exist_ok=True)
        json_path.write_text(json.dumps(result.to_json(), indent=1))
    if plot_path is not None:
        from sim_world.plot import plot_trial

        plot_path.parent.mkdir(parents=True, exist_ok=True)
        plot_trial(result, plot_path)


def trial_main(argv: list[str]) -> int:
    """`snake trial --controller NAME --seed N [...]`, in this process."""
    return run_inprocess(trial_parser("snake trial").parse_args(argv))


def run_inprocess(args: argparse.Namespace) -> int:
    """The trial of trial_parser's flags, in this process: result files, then a summary line."""
    result = _run("snake trial", args)
    if result is None:
        return 2
    _write_outputs(result, args.json, args.plot)
    print(_summary(result))
    return 0


def bench_world_main(argv: list[str]) -> int:
    """`snake bench world`: real-time factor of one trial, then where the time goes."""
    from sim_world.trial import run_trial

    parser = argparse.ArgumentParser(prog="snake bench world", description=bench_world_main.__doc__)
    parser.add_argument("--controller", default="amp-wave-phase")
    parser.add_argument("--seed", type=seed_arg, default=0)
    parser.add_argument("--duration", type=positive, default=120.0)
    parser.add_argument("--board", choices=BOARD_NAMES, default=DEFAULT_BOARD)
    parser.add_argument("--pegs", choices=PEG_KINDS, default=None, help="peg kind, overriding the board's")
    args = parser.parse_args(argv)
    trial_args = trial_parser("snake bench world").parse_args(
        ["--controller", args.controller, "--seed", str(args.seed), "--duration", str(args.duration),
         "--board", args.board] + (["--pegs", args.pegs] if args.pegs else []))
    config = dataclasses.replace(_config(trial_args), stop_on_escape=False)
    try:
        plain = run_trial(config)
    except ValueError as err:
        print(f"snake bench world: error: {err}", file=sys.stderr)
        return 2
    print(f"trial: {args.controller}, seed {args.seed}, {args.board} board, {plain.pegs_kind} pegs "
          f"({len(plain.pegs_xy)}), "
          f"{plain.sim_time_s:.1f} s simulated in {plain.wall_time_s:.2f} s wall: "
          f"{plain.sim_time_s / plain.wall_time_s:.1f}x real time")
    from sim_world.world import STEP_GROUP, Timers

    # The share of the physics step, from a run that times that call alone: timing every call
    # (25 a physics step) adds its wrappers to the denominator (2-8 % of the wall time measured).
    step_only = Timers(only=(STEP_GROUP,))
    start = time.perf_counter()
    run_trial(config, timers=step_only)
    wall = time.perf_counter() - start
    physics = step_only[STEP_GROUP]
    print(f"stepSimulation: {physics:.2f} s of {wall:.2f} s wall (only it timed): {100 * physics / wall:.1f} % "
          f"(target >= 40 %); the rest is {(wall - physics) / physics:.2f}x the physics (target <= 1.5x)")
    timers = Timers()
    start = time.perf_counter()
    timed_result = run_trial(config, timers=timers)
    total = time.perf_counter() - start
    n_steps = int(round(timed_result.sim_time_s / config.world.physics_dt))
    print(f"where the time goes (every part timed, {total:.2f} s wall, the timers' own cost in the Python row; "
          f"{n_steps} physics steps of {config.world.physics_dt * 1e3:.2f} ms, control at {1 / config.control_dt:.0f} Hz):")
    rows = sorted(timers.items(), key=lambda kv: -kv[1])
    rows.append(("Python: world loop, trial runner, metrics", total - sum(timers.values())))
    for name, seconds in rows:
        print(f"  {name:44s} {seconds:7.2f} s  {100 * seconds / total:5.1f} %  "
              f"{1e6 * seconds / n_steps:6.1f} us/physics step")
    world_only = total - timers.get("controller step", 0.0)
    print(f"world alone (all but the controller step): {timed_result.sim_time_s / world_only:.1f}x real time")
    return 0
