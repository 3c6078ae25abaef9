"""The run flags every process of a run shares (module, head, world, launch), and small argparse types.

Light on purpose (argparse and json only): a module computer imports it. The
Zenoh session flags are transport.config's add_config_arguments.
"""
from __future__ import annotations

import argparse
import json
import math

TIME_MODES = ("lockstep", "realtime")
DEFAULT_CONTROLLER = "amp-wave-phase"
DEFAULT_RATE = 200.0  # Hz, control
#: lockstep: how long a process waits for an input of a tick before going on without it (s)
DEFAULT_INPUT_TIMEOUT = 1.0
#: lockstep: a process waiting this long re-sends its last outputs (s); harmless duplicates
DEFAULT_RESEND = 0.2


def json_object(text: str) -> dict:
    """--overrides: a JSON object, or a clear error."""
    try:
        value = json.loads(text)
    except json.JSONDecodeError as err:
        raise argparse.ArgumentTypeError(f"not JSON ({err})") from None
    if not isinstance(value, dict):
        raise argparse.ArgumentTypeError("must be a JSON object, e.g. '{\"coupling\": 4.0}'")
    return value


def finite(text: str) -> float:
    """A finite number, or a clear error."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be finite, got {text}")
    return value


def positive(text: str) -> float:
    """A positive finite number, or a clear error."""
    value = finite(text)
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be a positive number, got {text}")
    return value


def non_negative(text: str) -> float:
    """A finite number >= 0, or a clear error."""
    value = finite(text)
    if not value >= 0:
        raise argparse.ArgumentTypeError(f"must be 0 or more, got {text}")
    return value


def add_run_arguments(parser: argparse.ArgumentParser, default_modules: int) -> argparse.ArgumentParser:
    """--controller, --modules (default: the body's default_modules), --mode, --rate, --initial-phase,
    --overrides, timeouts."""
    g = parser.add_argument_group("run")
    g.add_argument("--controller", default=DEFAULT_CONTROLLER, help=f"controller name (default {DEFAULT_CONTROLLER})")
    g.add_argument("--modules", type=int, default=default_modules,
                   help=f"modules on the robot (default {default_modules})")
    g.add_argument("--mode", choices=TIME_MODES, default="lockstep",
                   help="lockstep: the world's sim clock drives every process; realtime: wall clocks")
    g.add_argument("--rate", type=positive, default=DEFAULT_RATE, help="control rate, Hz (default 200)")
    g.add_argument("--initial-phase", type=finite, default=0.0, help="initial phase of the wave, rad")
    g.add_argument("--overrides", type=json_object, default=None, help="controller parameters, a JSON object")
    g.add_argument("--input-timeout", type=positive, default=DEFAULT_INPUT_TIMEOUT,
                   help="lockstep: wait this long (s) for a tick's input before going on without it")
    g.add_argument("--resend", type=positive, default=DEFAULT_RESEND,
                   help="lockstep: re-send the last outputs after waiting this long (s)")
    g.add_argument("--verbose", action="store_true", help="debug logging")
    return parser


def run_argv(controller: str, modules: int, mode: str, rate: float, initial_phase: float,
             overrides: dict | None, robot: str) -> list[str]:
    """The same flags as a command line, for the launcher and the graph (repr keeps floats exact)."""
    argv = ["--controller", controller, "--modules", str(modules), "--mode", mode, "--rate", repr(float(rate)),
            "--initial-phase", repr(float(initial_phase)), "--robot", robot]
    if overrides:
        argv += ["--overrides", json.dumps(overrides)]
    return argv
