"""`snake demo`: the distributed system in one command, a lockstep trial through 20 processes.

amp-wave-phase on a seeded irregular peg array: one world, one head and 18
module processes over Zenoh on loopback. Seed 3 escapes after about 13 s of
simulated time (the in-process trial says so too), so the run stops on the
escape, or at the 30 s sim-time limit; it takes well under 2 minutes here.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from deploy.launching.graph import RunOptions
from deploy.launching.launch import launch

DEMO_SEED = 1  # a tuning seed on which amp-wave-phase escapes the paper board in 21 s of sim
DEMO_LIMIT = 30.0  # s of simulated time


PLAIN_EVERY = 5.0  # s of wall time between progress lines when stderr is not a terminal


def progress_text(progress: dict, width: int = 30) -> str:
    done = min(1.0, progress["t"] / progress["duration"])
    bar = "#" * int(done * width) + "-" * (width - int(done * width))
    return (f"[{bar}] {progress['t']:5.1f}/{progress['duration']:.0f} s sim, "
            f"{progress['displacement_m']:.2f} m, {progress['modules_alive']} modules")


def progress_bar(progress: dict, width: int = 30) -> str:
    """The progress line redrawn in place (a terminal: carriage return, clear to the end of the line)."""
    return "\r" + progress_text(progress, width) + "\x1b[K"


class ProgressPrinter:
    """Progress on stderr: a bar redrawn in place on a terminal, else a plain line every ``every`` s."""

    def __init__(self, stream=None, every: float = PLAIN_EVERY, clock=time.monotonic):
        self.stream = sys.stderr if stream is None else stream
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.every, self.clock = every, clock
        self.next_line = clock()
        self.drawn = False

    def __call__(self, progress: dict) -> None:
        if self.tty:
            print(progress_bar(progress), end="", file=self.stream, flush=True)
            self.drawn = True
        elif self.clock() >= self.next_line:
            self.next_line = self.clock() + self.every
            print(f"snake demo: {progress_text(progress)}", file=self.stream, flush=True)

    def close(self) -> None:
        """End the redrawn line (a terminal only: plain lines end themselves)."""
        if self.drawn:
            print(file=self.stream, flush=True)
            self.drawn = False


def demo_main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(prog="snake demo", description=__doc__.splitlines()[0])
    from sim_world.cli import seed_arg

    ap.add_argument("--seed", type=seed_arg, default=DEMO_SEED)
    ap.add_argument("--controller", default="amp-wave-phase")
    ap.add_argument("--duration", type=float, default=DEMO_LIMIT, help="sim-time limit, s (stops on escape)")
    ap.add_argument("--out", type=Path, default=Path("out"))
    args = ap.parse_args(argv)
    from sim_world.trial import start_phase

    from deploy.launching.launch import check_options

    if not args.duration > 0:
        ap.error(f"--duration must be positive, got {args.duration}")
    phase = start_phase(args.seed)
    options = RunOptions(controller=args.controller, seed=args.seed, duration=args.duration, initial_phase=phase,
                         robot="demo")
    try:
        check_options(options)
    except ValueError as err:
        print(f"snake demo: error: {err}", file=sys.stderr)
        return 2
    stem = args.out / f"demo_{args.controller}_{args.seed}"
    args.out.mkdir(parents=True, exist_ok=True)
    print(f"snake demo: {args.controller}, seed {args.seed}, irregular pegs, lockstep, 18 module processes "
          f"(stops on escape or at {args.duration:.0f} s sim)", file=sys.stderr)
    wall0 = time.monotonic()
    printer = ProgressPrinter()
    out = launch(options, json_path=stem.with_suffix(".json"), plot=stem.with_suffix(".png"),
                 log_dir=args.out / "demo_logs", show_status=False,
                 on_progress=printer)
    printer.close()
    if out.result is None:
        print(f"snake demo: the run failed (exit {out.code}); logs in {out.log_dir}", file=sys.stderr)
        return out.code or 1
    r = out.result
    print(f"cycles per metre: {r['cycles_per_meter']:.3f}")
    print(f"escaped: {r['escaped']} (after {r['sim_time_s']:.1f} s simulated)")
    print(f"wall time: {time.monotonic() - wall0:.1f} s ({r['sim_time_s'] / r['wall_time_s']:.2f}x real time "
          f"in the loop)")
    print(f"plot: {stem.with_suffix('.png')}")
    return 0
