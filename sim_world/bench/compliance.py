"""`snake bench compliance`: does compliance change the outcome on a board? A dose-response.

One compliant controller runs with its eq. (7) gains scaled: M, B and K of every
compliant parameter times a factor s, so each free admittance keeps its ωn and ζ
while its steady deviation under a force, f / K, shrinks as 1/s. The open-loop
serpenoid (s -> ∞, the nominal wave) runs on the same seeds. If compliance gets the
snake through, the escapes rise above the serpenoid's at some scale. By default the
seeds are tuning seeds (from 0) at the tuning studies' 60 s, since a scale picked
from this table is a gain choice: evaluation seeds (from 10000) stay for Fig. 6.
"""
from __future__ import annotations

import argparse
import json
import math
import shlex
import time
from pathlib import Path

from sim_world.bench.fig6 import (DEFAULT_BOARD, Job, fmt_number, ratio_check, board_names, run_jobs,
                                  slip_free_cycles_per_meter, summarize)

OPEN_LOOP = "serpenoid"
DEFAULT_SCALES = (0.5, 1.0, 2.0, 5.0, 20.0)


def scaled_gains(controller: str, scale: float, base: dict | None = None) -> dict:
    """Overrides that scale M, B and K of each of ``controller``'s compliant parameters (with the
    overrides ``base``, which the result includes) by ``scale`` (ValueError for a controller with no
    eq. (7) gains to scale)."""
    from head_planner.controller import controller_params
    from head_planner.core.params import ShapeParams

    if not (math.isfinite(scale) and scale > 0):
        raise ValueError(f"a stiffness scale must be a positive number, got {scale}")
    params = controller_params(controller, base)
    if not isinstance(params, ShapeParams) or not params.compliant:
        raise ValueError(f"controller {controller!r} has no compliant shape parameters to scale")
    out = dict(base or {})
    for name in sorted(params.compliant):
        gains = getattr(params, f"{name}_gains")
        out[f"{name}_gains"] = {"mass": gains.mass * scale, "damping": gains.damping * scale,
                                "stiffness": gains.stiffness * scale}
    return out


def arm_label(controller: str, scale: float | None) -> str:
    return controller if scale is None else f"{controller} K×{scale:g}"


def discordant_escapes(results: list[dict], arm: str, reference: str = OPEN_LOOP) -> tuple[int, int]:
    """(seeds only ``arm`` escapes, seeds only ``reference`` escapes), over the seeds both ran."""
    of_arm = {r["seed"]: bool(r["escaped"]) for r in results if r["controller"] == arm}
    of_ref = {r["seed"]: bool(r["escaped"]) for r in results if r["controller"] == reference}
    seeds = set(of_arm) & set(of_ref)
    return (sum(of_arm[s] and not of_ref[s] for s in seeds), sum(of_ref[s] and not of_arm[s] for s in seeds))


def dose_table(rows: list[dict], results: list[dict], scales: dict[str, float | None]) -> str:
    """Markdown: per arm, escapes (Wilson) and the seeds on which only it or only the open loop escapes,
    mean and median cycles per metre, the paired ratio of the mean to the open loop's, jams, blow-ups,
    loads and excursions."""
    lines = ["| arm | escaped [95 % CI] | escapes only here / only serpenoid | cycles/m mean [95 % CI] | median "
             "| mean / serpenoid [95 % CI] | jams | unstable | p95 \\|τ\\| (N·m) | A_j range (rad) "
             "| ωs,j range (rad/body) | max phase dev. (rad) |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for row in rows:
        name = row["controller"]
        lo, hi = row["escape_rate_ci95"]
        lo_m, hi_m = row["ci95_cycles_per_meter"]
        if scales[name] is None:
            ratio, discordant = "1", ""
        else:
            discordant = "{} / {}".format(*discordant_escapes(results, name))
            check = ratio_check(results, name, OPEN_LOOP, 1.0)
            lo_r, hi_r = check["ci95"] or (None, None)  # None: no seed in common
            ratio = f"{fmt_number(check['estimate'])} [{fmt_number(lo_r)}, {fmt_number(hi_r)}]"
        ex = row["excursions"] or {}
        ranges = (f"{ex['amplitude_min']:.2f}..{ex['amplitude_max']:.2f} | {ex['omega_s_min']:.2f}..{ex['omega_s_max']:.2f}"
                  f" | {ex['phase_deviation_max']:.2f}") if ex else " | | "
        lines.append(f"| {name} | {row['escaped']}/{row['trials']} [{100 * lo:.0f}, {100 * hi:.0f} %] | {discordant} "
                     f"| {fmt_number(row['mean_cycles_per_meter'])} [{fmt_number(lo_m)}, {fmt_number(hi_m)}] "
                     f"| {fmt_number(row['median_cycles_per_meter'])} | {ratio} | {row['jams']} | {row['unstable']} "
                     f"| {fmt_number((row['loads'] or {}).get('mean_p95_abs_torque'))} | {ranges} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="snake bench compliance",
        description="A compliant controller with its eq. (7) gains (M, B, K) scaled, beside the open-loop "
                    "serpenoid on the same seeds: escapes, cycles per metre and excursions per scale.")
    parser.add_argument("--controller", default="amp-wave-phase", help="compliant controller (default amp-wave-phase)")
    parser.add_argument("--scales", type=float, nargs="+", default=list(DEFAULT_SCALES),
                        help=f"stiffness scales s (default {' '.join(f'{s:g}' for s in DEFAULT_SCALES)})")
    parser.add_argument("--trials", type=int, default=40, help="seeds per arm (default 40)")
    parser.add_argument("--seeds", type=int, default=0, metavar="FIRST", help="first seed (default 0: tuning seeds)")
    parser.add_argument("--duration", type=float, default=60.0, help="trial time limit, s (default 60)")
    parser.add_argument("--board", default=DEFAULT_BOARD, choices=board_names(), help=f"default {DEFAULT_BOARD}")
    parser.add_argument("--base", type=json.loads, default={},
                        help="JSON overrides of the controller's preset that the scales apply to (default none)")
    parser.add_argument("--jobs", type=int, default=2, help="worker processes (default 2)")
    parser.add_argument("--out", type=Path, default=Path("out/compliance"), metavar="DIR",
                        help="default out/compliance")
    args = parser.parse_args(argv)
    if args.trials < 1 or args.jobs < 1 or not args.duration > 0 or args.seeds < 0:
        parser.error("--trials and --jobs must be >= 1, --duration > 0 and --seeds >= 0")
    if len(set(args.scales)) != len(args.scales):
        parser.error(f"--scales has a value twice: {' '.join(f'{s:g}' for s in args.scales)}")
    try:
        arms: dict[str, float | None] = {arm_label(args.controller, s): s for s in args.scales}
        if not isinstance(args.base, dict):
            raise ValueError(f"--base must be a JSON object, got {json.dumps(args.base)}")
        overrides = {name: scaled_gains(args.controller, s, args.base) for name, s in arms.items() if s is not None}
    except ValueError as err:
        parser.error(str(err))
    arms = {OPEN_LOOP: None, **arms}
    seeds = list(range(args.seeds, args.seeds + args.trials))
    jobs = [(name, Job(OPEN_LOOP if s is None else args.controller, seed, args.duration, args.board,
                       None, overrides.get(name))) for name, s in arms.items() for seed in seeds]
    started = time.monotonic()
    results = run_jobs([job for _, job in jobs], args.jobs)
    wall = time.monotonic() - started
    for (name, _), result in zip(jobs, results):
        result["controller"] = name  # the arm: the paired statistics group by it
    from head_planner.body import DEFAULT_MODULES, MODULE_LENGTH_M
    from head_planner.core.params import WaveParams

    floor = slip_free_cycles_per_meter(DEFAULT_MODULES * MODULE_LENGTH_M, WaveParams().omega_s)
    rows = summarize(results, list(arms), floor)
    command = shlex.join(["snake", "bench", "compliance", "--controller", args.controller, "--scales",
                          *(f"{s:g}" for s in args.scales), "--trials", str(args.trials), "--seeds", str(args.seeds),
                          "--duration", f"{args.duration:g}", "--board", args.board, "--out", str(args.out),
                          *(["--base", json.dumps(args.base)] if args.base else [])])
    table = (f"Board {args.board}, seeds {seeds[0]}..{seeds[-1]}, {args.duration:g} s trials; "
             f"K×s scales M, B and K of every compliant parameter of {args.controller}.\n\n"
             + dose_table(rows, results, arms))
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "table.md").write_text(f"`{command}`\n\n{table}\nWall time: {wall:.0f} s on {args.jobs} workers.\n")
    (args.out / "table.json").write_text(json.dumps(
        {"command": command, "controller": args.controller, "scales": args.scales, "board": args.board,
         "seeds": seeds, "duration": args.duration, "rows": rows,
         "trials": [{k: v for k, v in r.items() if k not in ("pegs_xy", "trajectory")} for r in results]}, indent=1))
    print(f"{command}\n\n{table}\nwall time {wall:.0f} s; outputs in {args.out}/ (table.md, table.json)")
    return 0
