"""`snake bench fig6` and `snake bench spacing`: the paper's peg-array comparison (Fig. 6) and
the regular-array sweep it leaves to future work.

Every controller runs on the same seeds (the same pegs and initial conditions), in
worker processes (spawned, one PyBullet client each). Evaluation seeds start at
10000; seeds 0-999 are for tuning (README, "Tuning").
"""
from __future__ import annotations

import argparse
import json
import math
import multiprocessing
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

FIG6_CONTROLLERS = ("cpg-central", "cpg-decentral", "serpenoid", "amp", "amp-wave", "amp-wave-phase",
                    "central", "decentral")
EVALUATION_SEED = 10_000


def bessel_j0(x: float) -> float:
    """J0 by its power series (|x| < 3 here), to keep scipy off the dependency list."""
    term, total, k = 1.0, 1.0, 0
    while abs(term) > 1e-17:
        k += 1
        term *= -(x / 2) ** 2 / k**2
        total += term
    return total


def slip_free_cycles_per_meter(body_length: float, omega_s: float, winding_angle: float = math.pi / 4) -> float:
    """The floor: one arc-wavelength of travel per cycle, times the straight-to-arc ratio J0(α)."""
    wavelength = 2 * math.pi / omega_s * body_length
    return 1.0 / (wavelength * bessel_j0(winding_angle))


def _run_one(job: tuple) -> dict:
    """Worker: one trial, its JSON and the few extra figures the bench needs."""
    controller, seed, duration, pegs, overrides = job
    from sim_world.trial import TrialConfig, run_trial

    config = TrialConfig(controller=controller, seed=seed, duration=duration, overrides=overrides)
    if pegs is not None:
        config = replace(config, pegs=replace(config.pegs, **pegs))
    result = run_trial(config)
    out = result.to_json()
    out["pegs_xy"] = result.pegs_xy.tolist()
    out["spacing"] = config.pegs.spacing
    return out


def progress(done: int, total: int, started: float, label: str = "") -> None:
    width = 30
    filled = int(width * done / max(total, 1))
    elapsed = time.monotonic() - started
    eta = elapsed / done * (total - done) if done else float("nan")
    sys.stderr.write(f"\r[{'#' * filled}{'.' * (width - filled)}] {done}/{total} "
                     f"{elapsed:5.0f} s elapsed, eta {eta:4.0f} s {label[:30]:30s}")
    sys.stderr.flush()
    if done == total:
        sys.stderr.write("\n")


def run_jobs(jobs: list[tuple], n_workers: int) -> list[dict]:
    """Run trials on n_workers spawned processes with a progress bar; results in job order."""
    started = time.monotonic()
    results: list[dict | None] = [None] * len(jobs)
    progress(0, len(jobs), started)
    if n_workers <= 1:
        for i, job in enumerate(jobs):
            results[i] = _run_one(job)
            progress(i + 1, len(jobs), started, f"{job[0]} {job[1]}")
        return results
    with multiprocessing.get_context("spawn").Pool(n_workers) as pool:
        pending = {pool.apply_async(_run_one, (job,)): i for i, job in enumerate(jobs)}
        done = 0
        while pending:
            for handle in [h for h in pending if h.ready()]:
                i = pending.pop(handle)
                results[i] = handle.get()
                done += 1
                progress(done, len(jobs), started, f"{jobs[i][0]} {jobs[i][1]}")
            time.sleep(0.05)
    return results


def summarize(results: list[dict], controllers: list[str], floor: float) -> list[dict]:
    """Per controller: mean and standard error of cycles per metre, escapes, jams, ratio to the floor."""
    rows = []
    for name in controllers:
        mine = [r for r in results if r["controller"] == name]
        cpm = np.array([r["cycles_per_meter"] for r in mine])
        sem = float(cpm.std(ddof=1) / math.sqrt(len(cpm))) if len(cpm) > 1 else float("nan")
        rows.append({
            "controller": name, "trials": len(mine), "mean_cycles_per_meter": float(cpm.mean()),
            "sem_cycles_per_meter": sem, "median_cycles_per_meter": float(np.median(cpm)),
            "escaped": int(sum(r["escaped"] for r in mine)), "jams": int(sum(r["jams"] for r in mine)),
            "unstable": int(sum(r.get("unstable", False) for r in mine)),
            "ratio_to_slip_free": float(cpm.mean() / floor),
            "mean_distance_m": float(np.mean([r["distance_m"] for r in mine])),
            "mean_sim_time_s": float(np.mean([r["sim_time_s"] for r in mine])),
        })
    return rows


def markdown_table(rows: list[dict], floor: float, seeds: list[int]) -> str:
    lines = [f"Seeds {seeds[0]}..{seeds[-1]} ({len(seeds)} trials per controller). "
             f"Slip-free floor: {floor:.3f} cycles/m.", "",
             "| controller | cycles/m (mean ± s.e.) | median | × floor | escaped | jams | unstable | mean distance (m) |",
             "|---|---|---|---|---|---|---|---|",
             f"| slip-free limit | {floor:.3f} | | 1.00 | | | | |"]
    for r in rows:
        lines.append(f"| {r['controller']} | {r['mean_cycles_per_meter']:.2f} ± {r['sem_cycles_per_meter']:.2f} "
                     f"| {r['median_cycles_per_meter']:.2f} | {r['ratio_to_slip_free']:.2f} "
                     f"| {r['escaped']}/{r['trials']} | {r['jams']} | {r['unstable']} | {r['mean_distance_m']:.2f} |")
    return "\n".join(lines) + "\n"


def _common_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--seeds", type=int, default=EVALUATION_SEED, metavar="FIRST",
                        help=f"first seed (default {EVALUATION_SEED}: evaluation seeds; 0-999 are for tuning)")
    parser.add_argument("--out", type=Path, default=Path("out/fig6"), metavar="DIR")
    parser.add_argument("--jobs", type=int, default=2, help="worker processes (default 2, one per core)")
    parser.add_argument("--duration", type=float, default=120.0, help="trial time limit, s (default 120)")
    parser.add_argument("--controller", action="append", help="repeatable; default: the Fig. 6 set")


def _check(parser, args) -> list[str]:
    from head_planner.controller import CONTROLLER_NAMES

    controllers = args.controller or list(FIG6_CONTROLLERS)
    unknown = [c for c in controllers if c not in CONTROLLER_NAMES]
    if unknown:
        parser.error(f"unknown controller(s) {unknown}; choose from {', '.join(CONTROLLER_NAMES)}")
    if args.jobs < 1 or args.duration <= 0:
        parser.error("--jobs must be >= 1 and --duration > 0")
    return controllers


def fig6_main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="snake bench fig6", description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=10)
    _common_arguments(parser)
    args = parser.parse_args(argv)
    controllers = _check(parser, args)
    if args.trials < 1:
        parser.error("--trials must be >= 1")
    from head_planner.body import DEFAULT_MODULES, MODULE_LENGTH_M
    from head_planner.params import WaveParams

    floor = slip_free_cycles_per_meter(DEFAULT_MODULES * MODULE_LENGTH_M, WaveParams().omega_s)
    seeds = list(range(args.seeds, args.seeds + args.trials))
    started = time.monotonic()
    results = run_jobs([(c, s, args.duration, None, None) for c in controllers for s in seeds], args.jobs)
    wall = time.monotonic() - started
    rows = summarize(results, controllers, floor)
    args.out.mkdir(parents=True, exist_ok=True)
    table = markdown_table(rows, floor, seeds)
    (args.out / "table.md").write_text(table + f"\nWall time: {wall:.0f} s on {args.jobs} workers.\n")
    (args.out / "table.json").write_text(json.dumps(
        {"seeds": seeds, "slip_free_cycles_per_meter": floor, "wall_time_s": wall, "rows": rows,
         "trials": [{k: v for k, v in r.items() if k != "pegs_xy"} for r in results]}, indent=1))
    from sim_world.bench_plots import plot_fig6_bars, plot_best_controller, plot_trajectories

    plot_fig6_bars(rows, floor, args.out / "fig6.png")
    plot_trajectories(results, controllers, args.out / "trajectories.png")
    best = best_compliant(rows)
    plot_best_controller(best, seeds[0], args.duration, args.out)
    print(table)
    print(f"wall time {wall:.0f} s; outputs in {args.out}/ (table.md, table.json, fig6.png, "
          f"trajectories.png, best_*.png; best compliant controller: {best})")
    return 0


def best_compliant(rows: list[dict]) -> str:
    """Most escapes, then lowest mean, among the shape-based controllers with compliant parameters.

    Its shape parameters and windows are what the plots show; an open-loop or CPG
    controller has none to show, even where it ranks first.
    """
    from head_planner.controller import controller_params
    from head_planner.params import ShapeParams

    def compliant(name: str) -> bool:
        params = controller_params(name)
        return isinstance(params, ShapeParams) and bool(params.compliant)

    candidates = [r for r in rows if compliant(r["controller"])] or rows
    return min(candidates, key=lambda r: (-r["escaped"], r["mean_cycles_per_meter"]))["controller"]


def spacing_main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="snake bench spacing",
                                     description="cycles per metre against peg spacing, per lattice and controller")
    parser.add_argument("--trials", type=int, default=3, help="seeds per point (default 3)")
    parser.add_argument("--spacings", type=float, nargs="+", default=[0.17, 0.19, 0.22, 0.26, 0.30])
    _common_arguments(parser)
    args = parser.parse_args(argv)
    controllers = args.controller or ["cpg-central", "amp-wave", "amp-wave-phase"]
    args.controller = controllers
    _check(parser, args)
    seeds = list(range(args.seeds, args.seeds + args.trials))
    kinds = ("square", "hex", "irregular")
    jobs = []
    for kind in kinds:
        for spacing in args.spacings:
            pegs = {"kind": kind, "spacing": spacing}
            if kind == "irregular":  # same density; keep the minimum gap feasible
                pegs["min_distance"] = min(0.15, 0.8 * spacing)
            jobs += [(c, s, args.duration, pegs, None) for c in controllers for s in seeds]
    results = run_jobs(jobs, args.jobs)
    for job, result in zip(jobs, results):
        result["kind"] = job[3]["kind"]
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "spacing.json").write_text(json.dumps(
        [{k: v for k, v in r.items() if k not in ("pegs_xy", "trajectory")} for r in results], indent=1))
    from sim_world.bench_plots import plot_spacing

    plot_spacing(results, controllers, kinds, args.spacings, args.out / "spacing.png")
    (args.out / "table.md").write_text(spacing_table(results, controllers, kinds, args.spacings, seeds))
    print(f"outputs in {args.out}/ (table.md, spacing.json, spacing.png)")
    return 0


def spacing_table(results: list[dict], controllers: list[str], kinds, spacings, seeds) -> str:
    """Markdown: mean cycles per metre (escapes of the seeds) per lattice, controller and spacing."""
    lines = [f"Seeds {seeds[0]}-{seeds[-1]} per point: mean cycles per metre (escapes of {len(seeds)}).", "",
             "| lattice | controller | " + " | ".join(f"{x:.2f} m" for x in spacings) + " |",
             "|---|---|" + "---|" * len(spacings)]
    for kind in kinds:
        for name in controllers:
            cells = []
            for spacing in spacings:
                point = [r for r in results
                         if r["kind"] == kind and r["controller"] == name and abs(r["spacing"] - spacing) < 1e-9]
                mean = sum(r["cycles_per_meter"] for r in point) / max(len(point), 1)
                cells.append(f"{mean:.1f} ({sum(bool(r['escaped']) for r in point)}/{len(point)})")
            lines.append(f"| {kind} | {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
