"""What a jam is, trial by trial: does the body repeat itself, and how hard do the pegs press on it.

For each seed, the in-process trial of a controller on the paper board, and per trial:

- escaped, jammed (neither, to the time limit) or unstable (the blow-up stop), and when it ended;
- **repeat after k periods** (k = 1, 2): the largest distance between any marker at t and the
  same marker at t + k nominal wave periods (2π/ωT), over the run's last ``--window`` s. 0 mm
  is an exact periodic orbit: the body thrashes and comes back to the same state every k
  cycles, for ever (the world is deterministic);
- **peg load**: the body-peg contacts' total normal force (N) and their number, medians over
  the run after its first 5 s (the start's settling), sampled every 0.1 s;
- the active joints' mean |τ| over the same span.

Run it as `python -m sim_world.experiments.jam_anatomy --controller serpenoid --seeds 0 --trials 8`;
the table goes to stdout.
"""
from __future__ import annotations

import argparse
import json
import math
import statistics
from dataclasses import replace
from multiprocessing import get_context

import numpy as np

SETTLE_S = 5.0  # s: the start's settling, left out of the load medians
SAMPLE_TICKS = 20  # 0.1 s at 200 Hz


def one(job: tuple[str, int, float, float, dict | None]) -> dict:
    """One trial with its markers and contact loads sampled (a worker)."""
    controller, seed, duration, window, overrides = job
    from head_planner.body import active_joint_indices
    from modules.sea import sea_external_torque
    from sim_world.trial import in_process_source, initial_conditions, make_named_controller, run_loop, trial_config

    config = replace(trial_config(seed), controller=controller, duration=duration, overrides=overrides)
    init = initial_conditions(config)
    ctrl = make_named_controller(config, init)
    active = active_joint_indices(config.robot.n_modules)
    markers, loads = [], []

    def on_tick(world, tick, at):
        if (tick + 1) % SAMPLE_TICKS:
            return
        t = (tick + 1) * config.control_dt
        markers.append(at.copy())
        if t >= SETTLE_S:
            count, force = world.peg_contacts()
            tau = sea_external_torque(world.motor, world.output, config.robot.k_spring)[active]
            loads.append((force, count, float(np.mean(np.abs(tau)))))

    result = run_loop(config, init, in_process_source(ctrl.step, config.robot, config.control_dt), ctrl.omega_t,
                      on_tick=on_tick)
    period = 2.0 * math.pi / ctrl.omega_t
    per_sample = SAMPLE_TICKS * config.control_dt
    xy = np.array(markers)  # (samples, n_modules, 2)
    tail = xy[-int(round(window / per_sample)):]
    repeats = []
    for k in (1, 2):
        lag = int(round(k * period / per_sample))
        repeats.append(float(np.max(np.linalg.norm(tail[lag:] - tail[:-lag], axis=2))) if len(tail) > lag else math.nan)
    if loads:
        force, count, tau = (statistics.median(column) for column in zip(*loads))
    else:
        force = count = tau = math.nan
    return {"seed": seed, "escaped": result.escaped, "unstable": result.unstable, "t_end": result.sim_time_s,
            "repeat_1": repeats[0], "repeat_2": repeats[1], "force": force, "contacts": count, "tau": tau}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m sim_world.experiments.jam_anatomy", description=__doc__.split("\n")[0])
    parser.add_argument("--controller", default="serpenoid")
    parser.add_argument("--seeds", type=int, default=0, metavar="FIRST", help="first seed (default 0)")
    parser.add_argument("--trials", type=int, default=8, help="seeds (default 8)")
    parser.add_argument("--duration", type=float, default=60.0, help="trial time limit, s (default 60)")
    parser.add_argument("--window", type=float, default=20.0, help="the run's last s judged for repeats (default 20)")
    parser.add_argument("--jobs", type=int, default=2, help="worker processes (default 2)")
    parser.add_argument("--overrides", type=json.loads, default=None, help="JSON gains other than the preset's")
    args = parser.parse_args(argv)
    if args.trials < 1 or args.jobs < 1 or not args.duration > args.window + SETTLE_S or not args.window > 0:
        parser.error("--trials and --jobs must be >= 1, and --duration must exceed --window + 5 s")
    from head_planner.controller import controller_params

    try:
        controller_params(args.controller, args.overrides)
    except ValueError as err:
        parser.error(str(err))
    jobs = [(args.controller, s, args.duration, args.window, args.overrides)
            for s in range(args.seeds, args.seeds + args.trials)]
    with get_context("spawn").Pool(args.jobs) as pool:
        rows = pool.map(one, jobs)
    label = f"{args.controller}{' with --overrides' if args.overrides else ''}"
    print(f"{label}, seeds {args.seeds}..{args.seeds + args.trials - 1}, {args.duration:g} s; repeats over "
          f"the last {args.window:g} s, loads after {SETTLE_S:g} s (medians)\n")
    print("| seed | outcome | ended (s) | repeat after 1 period (mm) | after 2 (mm) | peg normal force (N) "
          "| contacts | mean \\|τ\\| (N·m) |")
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        outcome = "escaped" if r["escaped"] else "unstable" if r["unstable"] else "jammed"
        repeat = (f"{1e3 * r['repeat_1']:.2f}", f"{1e3 * r['repeat_2']:.2f}") if outcome == "jammed" else ("–", "–")
        print(f"| {r['seed']} | {outcome} | {r['t_end']:.1f} | {repeat[0]} | {repeat[1]} "
              f"| {r['force']:.0f} | {r['contacts']:.0f} | {r['tau']:.2f} |")
    jammed = [r for r in rows if not (r["escaped"] or r["unstable"])]
    for label, group in (("escaped", [r for r in rows if r["escaped"]]), ("jammed", jammed),
                         ("unstable", [r for r in rows if r["unstable"]])):
        if group:
            print(f"\n{label}: {len(group)}; peg normal force median {statistics.median(r['force'] for r in group):.0f} N"
                  + ("" if label != "jammed" else
                     f"; exact repeats (< 1 mm after 1 or 2 periods): "
                     f"{sum(min(r['repeat_1'], r['repeat_2']) < 1e-3 for r in group)} of {len(group)}"), end="")
    print()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
