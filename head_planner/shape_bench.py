"""`snake shape`: the controller alone against scripted pushes, no physics.

The joints follow their setpoints exactly; a push is an external torque on one
active joint (0-based from the head) over [T0, T1). Shows what the paper's
Figs. 1-4 show: parameters pushed off nominal and returning, the phase winding
up and unwinding, windows coupling joints over s and t. Without --push (or
--demo-push) the run is free: no torque at all.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import dataclass
from typing import Any

import numpy as np

from head_planner.body import active_joint_arc_lengths
from head_planner.controller import CONTROLLER_NAMES, make_controller


EXAMPLES = """examples:
  snake shape --controller amp-wave-phase --push 4:3:2:3.5        3 N·m on joint 4 over [2, 3.5) s
  snake shape --controller central --push 4:6:1:4 --duration 8      the phase held back, then unwinding (Fig. 4)
  snake shape --controller cpg-central --push 4:2:2:2.15            a short push: joint 4 yields toward it
  snake shape --demo-push --plot shape.png                          the demo push, drawn
"""


@dataclass(frozen=True)
class Push:
    joint: int
    torque: float  # N·m, τext on that joint
    start: float  # s
    end: float  # s


#: --demo-push: 3 N·m on the middle joint over [2, 3.5) s
DEMO_PUSH = Push(4, 3.0, 2.0, 3.5)


def parse_push(text: str) -> Push:
    """JOINT:TORQUE:T0:T1 -> Push, with a clear message on bad input."""
    parts = text.split(":")
    try:
        if len(parts) != 4:
            raise ValueError
        push = Push(int(parts[0]), float(parts[1]), float(parts[2]), float(parts[3]))
    except ValueError:
        raise argparse.ArgumentTypeError(f"push {text!r} is not JOINT:TORQUE:T0:T1 (e.g. 4:2.5:2:3)") from None
    if not (math.isfinite(push.torque) and 0 <= push.start < push.end):
        raise argparse.ArgumentTypeError(f"push {text!r} needs a finite torque and 0 <= T0 < T1")
    return push


def run_shape_bench(name: str, duration: float, rate: float, pushes: list[Push], n_modules: int = 18,
                    initial_phase: float = 0.0, overrides: dict | None = None) -> dict:
    """Run the controller against the pushes; the per-step record as a dict of lists."""
    joint_s = active_joint_arc_lengths(n_modules)
    for push in pushes:
        if not 0 <= push.joint < len(joint_s):
            raise ValueError(f"push joint {push.joint} out of range: the snake has {len(joint_s)} active joints")
    ctrl = make_controller(name, joint_s, initial_phase, overrides, record=True)
    dt = 1.0 / rate
    angles = np.zeros(len(joint_s))
    for k in range(round(duration * rate) + 1):
        t = k * dt
        torque = np.zeros(len(joint_s))
        for push in pushes:
            if push.start <= t < push.end:
                torque[push.joint] += push.torque
        angles = ctrl.step(angles, torque, t, dt)
    record: dict[str, Any] = dict(ctrl.trace())
    record["torque"] = None  # pushes are given, not per-step
    record.update(controller=name, rate_hz=rate, joint_s=joint_s.tolist(), omega_t=ctrl.omega_t,
                  initial_phase=initial_phase, nominal_omega_s=ctrl.params.wave.omega_s,
                  nominal_amplitude=ctrl.params.wave.amplitude,
                  pushes=[vars(p) for p in pushes])
    del record["torque"]
    record["excursions"] = ctrl.excursions()
    return record


def summarize(record: dict) -> str:
    t = np.array(record["t"])
    deviation = np.array(record["phase"]) - (record["initial_phase"] + record["omega_t"] * t)
    on_body = np.array(record["n_windows"])
    ex = record.get("excursions") or {}
    pushes = ", ".join(f"{p['torque']:g} N·m on joint {p['joint']} over [{p['start']:g}, {p['end']:g}) s"
                       for p in record.get("pushes", [])) or "none (free run)"
    text = (f"{record['controller']}: {len(t)} steps at {record['rate_hz']:g} Hz; pushes: {pushes}; "
            f"phase deviation min {deviation.min():+.3f} rad, final {deviation[-1]:+.4f} rad; "
            f"windows on body {on_body.min()}-{on_body.max()}")
    if ex:
        text += (f"; amplitude {ex['amplitude_min']:.3f}-{ex['amplitude_max']:.3f} rad, "
                 f"ωs {ex['omega_s_min']:.3f}-{ex['omega_s_max']:.3f} rad/body")
    return text


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="snake shape", description=__doc__.splitlines()[0], epilog=EXAMPLES,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--controller", default="amp-wave-phase", choices=CONTROLLER_NAMES, metavar="NAME",
                        help=f"one of: {', '.join(CONTROLLER_NAMES)}")
    parser.add_argument("--duration", type=float, default=8.0, help="seconds (default 8)")
    parser.add_argument("--rate", type=float, default=200.0, help="control rate, Hz (default 200)")
    parser.add_argument("--push", type=parse_push, action="append", default=[], metavar="JOINT:TORQUE:T0:T1",
                        help="τext (N·m) on an active joint (0 = head) over [T0, T1) s; repeatable (default: none)")
    parser.add_argument("--demo-push", action="store_true",
                        help=f"add the demo push {DEMO_PUSH.joint}:{DEMO_PUSH.torque:g}:{DEMO_PUSH.start:g}:{DEMO_PUSH.end:g}")
    parser.add_argument("--json", metavar="FILE", help="write the per-step record here")
    parser.add_argument("--plot", metavar="FILE.png", help="draw parameters, phase and windows")
    args = parser.parse_args(argv)
    if not (args.duration > 0 and 1 <= args.rate <= 10_000):
        parser.error("--duration must be > 0 and --rate within 1..10000 Hz")
    pushes = list(args.push) + ([DEMO_PUSH] if args.demo_push else [])
    try:
        record = run_shape_bench(args.controller, args.duration, args.rate, pushes)
    except ValueError as err:
        print(f"snake shape: {err}", file=sys.stderr)
        return 2
    print(summarize(record))
    if args.json:
        with open(args.json, "w") as f:
            json.dump(record, f)
        print(f"record: {args.json}")
    if args.plot:
        from head_planner.shape_plot import plot_shape_record
        plot_shape_record(record, args.plot)
        print(f"plot: {args.plot}")
    return 0
