"""`snake bench fig6` and `snake bench spacing`: the paper's peg-board comparison (Fig. 6) and
the regular-array sweep it leaves to future work.

Every controller runs on the same seeds (the same pegs and initial conditions), in
worker processes (spawned, one PyBullet client each). Evaluation seeds start at
10000; seeds below 10000 are for tuning (`snake bench tune`), and no study sees these.
The statistics (bootstrap intervals, Wilson intervals, the targets) are pure functions
of the trials' JSON.
"""
from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import math
import multiprocessing
import shlex
import sys
import time
from pathlib import Path
from typing import Any, Callable, Iterator, NamedTuple, TextIO

import numpy as np

from sim_world.boards import BOARD_NAMES, DEFAULT_BOARD, board as named_board
from sim_world.trial import TrialConfig

FIG6_CONTROLLERS = ("cpg-central", "cpg-decentral", "serpenoid", "amp", "amp-wave", "amp-wave-phase",
                    "central", "decentral")
#: the spacing sweep's: the better CPG and the two half-wave controllers that differ only in the phase
SPACING_CONTROLLERS = ("cpg-central", "amp-wave", "amp-wave-phase")
CPG_CONTROLLERS = ("cpg-central", "cpg-decentral")
EVALUATION_SEED = 10_000
BOOTSTRAP_RESAMPLES = 10_000
BOOTSTRAP_SEED = 0
LEVEL = 0.95


# --------------------------------------------------------------------------- boards

def board_names() -> tuple[str, ...]:
    """The named boards of sim_world.boards (the choices of `--board`)."""
    return BOARD_NAMES


# --------------------------------------------------------------------------- workers

class Job(NamedTuple):
    """One trial: controller, seed and time limit on a board; `pegs`, `world` and `robot` replace
    fields of its PegParams, WorldParams and RobotParams."""

    controller: str
    seed: int
    duration: float
    board: str = DEFAULT_BOARD
    pegs: dict | None = None
    overrides: dict | None = None
    world: dict | None = None
    robot: dict | None = None


def board_config(controller: str, seed: int, duration: float, board: str = DEFAULT_BOARD,
                 pegs: dict | None = None, overrides: dict | None = None, world: dict | None = None,
                 robot: dict | None = None, **fields: Any) -> TrialConfig:
    """The TrialConfig of a trial on a named board; `pegs`, `world` and `robot` replace fields of
    its PegParams, WorldParams and RobotParams (a variant, as the calibration sweeps them)."""
    from sim_world.params import RobotParams

    chosen = named_board(board)
    peg_params = dataclasses.replace(chosen.pegs, **pegs) if pegs else chosen.pegs
    world_params = dataclasses.replace(chosen.world, **world) if world else chosen.world
    robot_params = dataclasses.replace(RobotParams(), **robot) if robot else RobotParams()
    return TrialConfig(controller=controller, seed=seed, duration=duration, pegs=peg_params, world=world_params,
                       robot=robot_params, overrides=overrides, **fields)


#: RobotParams fields that may be 0 (an exact encoder, no noise, no rubber loss); the others must be > 0
_MAY_BE_ZERO = frozenset({"encoder_resolution", "encoder_noise", "spring_damping"})


def parse_settings(items: list[str] | None) -> dict[str, dict]:
    """`--set pegs.FIELD=VALUE`, `world.FIELD=VALUE` or `robot.FIELD=VALUE` -> {"pegs": .., "world": ..,
    "robot": ..} field dicts (ValueError with a one-line reason if bad)."""
    from sim_world.params import RobotParams, WorldParams
    from sim_world.pegs import PegParams

    defaults: dict[str, PegParams | WorldParams | RobotParams] = {"pegs": PegParams(), "world": WorldParams(),
                                                                  "robot": RobotParams()}
    known = {target: {f.name for f in dataclasses.fields(d)} for target, d in defaults.items()}
    out: dict[str, dict] = {target: {} for target in defaults}
    for item in items or []:
        target, _, rest = item.partition(".")
        name, eq, text = rest.partition("=")
        if target not in known or not eq or name not in known[target]:
            raise ValueError(f"--set {item!r}: expected pegs.FIELD=VALUE, world.FIELD=VALUE or robot.FIELD=VALUE "
                             f"with FIELD one of {', '.join(sorted(known.get(target, known['pegs'])))}")
        default = getattr(defaults[target], name)
        try:
            value: Any = text if isinstance(default, str) else type(default)(text)
        except ValueError:
            raise ValueError(f"--set {item!r}: {text!r} is not a {type(default).__name__}") from None
        if isinstance(value, float) and not math.isfinite(value):
            raise ValueError(f"--set {item!r}: the value must be finite")
        if target == "robot" and not (value >= 0 if name in _MAY_BE_ZERO else value > 0):
            raise ValueError(f"--set {item!r}: robot.{name} must be {'>= 0' if name in _MAY_BE_ZERO else '> 0'}")
        out[target][name] = value
    return out


def _run_one(job: Job) -> dict:
    """Worker: one trial, its JSON and the few extra figures the bench needs."""
    from sim_world.trial import run_trial

    config = board_config(*job)
    result = run_trial(config)
    out = result.to_json()
    out["pegs_xy"] = result.pegs_xy.tolist()
    out["spacing"] = config.pegs.spacing
    out["board"] = job.board
    return out


class Progress:
    """Progress of `total` trials on `stream`: a bar redrawn in place on a terminal, else a
    plain line every `every_fraction` of the work or `every_seconds`, whichever comes first."""

    def __init__(self, total: int, stream: TextIO | None = None, label: str = "trials",
                 every_fraction: float = 0.1, every_seconds: float = 30.0,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.total, self.label, self.clock = total, label, clock
        self.stream = sys.stderr if stream is None else stream
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.every_fraction, self.every_seconds = every_fraction, every_seconds
        self.started = self.last_time = clock()
        self.last_done = 0

    def _eta(self, done: int, elapsed: float) -> str:
        return f"{elapsed / done * (self.total - done):.0f} s" if done else "?"

    def update(self, done: int, note: str = "") -> None:
        now = self.clock()
        elapsed = now - self.started
        if self.tty:
            width = 30
            filled = int(width * done / max(self.total, 1))
            self.stream.write(f"\r[{'#' * filled}{'.' * (width - filled)}] {done}/{self.total} "
                              f"{elapsed:5.0f} s elapsed, eta {self._eta(done, elapsed):>6s} {note[:30]:30s}")
            if done >= self.total:
                self.stream.write("\n")
        else:
            step = max(1, math.ceil(self.every_fraction * self.total))
            due = (done >= self.total or done - self.last_done >= step
                   or (done > self.last_done and now - self.last_time >= self.every_seconds))
            if not due:
                return
            self.stream.write(f"{done}/{self.total} {self.label} ({100 * done / max(self.total, 1):.0f} %), "
                              f"{elapsed:.0f} s elapsed, eta {self._eta(done, elapsed)}\n")
            self.last_done, self.last_time = done, now
        self.stream.flush()


@contextlib.contextmanager
def worker_pool(n_workers: int) -> Iterator[object | None]:
    """A pool of n_workers spawned processes (None for one worker: trials run in this process)."""
    if n_workers <= 1:
        yield None
        return
    with multiprocessing.get_context("spawn").Pool(n_workers) as pool:
        yield pool


def run_jobs(jobs: list[Job], n_workers: int, pool=None, show_progress: bool = True) -> list[dict]:
    """Run trials on `pool` (or a pool of n_workers made here); results in job order."""
    if pool is None and n_workers > 1:
        with worker_pool(n_workers) as made:
            return run_jobs(jobs, n_workers, made, show_progress)
    bar = Progress(len(jobs)) if show_progress else None
    results: dict[int, dict] = {}  # job index -> its trial
    if pool is None:
        for i, job in enumerate(jobs):
            results[i] = _run_one(job)
            if bar:
                bar.update(i + 1, f"{job.controller} {job.seed}")
        return [results[i] for i in range(len(jobs))]
    pending = {pool.apply_async(_run_one, (job,)): i for i, job in enumerate(jobs)}
    done = 0
    while pending:
        for handle in [h for h in pending if h.ready()]:
            i = pending.pop(handle)
            results[i] = handle.get()
            done += 1
            if bar:
                bar.update(done, f"{jobs[i].controller} {jobs[i].seed}")
        time.sleep(0.05)
    return [results[i] for i in range(len(jobs))]


# --------------------------------------------------------------------------- statistics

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


def standard_error(values) -> float:
    """Standard error of the mean (nan below two values)."""
    x = np.asarray(values, dtype=float)
    return float(x.std(ddof=1) / math.sqrt(len(x))) if len(x) > 1 else float("nan")


def _percentiles(samples: np.ndarray, level: float) -> tuple[float, float]:
    tail = 100 * (1 - level) / 2
    lo, hi = np.nanpercentile(samples, [tail, 100 - tail])
    return float(lo), float(hi)


def bootstrap_mean_ci(values, resamples: int = BOOTSTRAP_RESAMPLES, level: float = LEVEL,
                      seed: int = BOOTSTRAP_SEED) -> tuple[float, float]:
    """Percentile bootstrap interval of the mean (seeded, so the same values give the same interval)."""
    x = np.asarray(values, dtype=float)
    if len(x) == 0:
        return float("nan"), float("nan")
    idx = np.random.default_rng(seed).integers(0, len(x), size=(resamples, len(x)))
    return _percentiles(x[idx].mean(axis=1), level)


def _mean(x: np.ndarray) -> np.ndarray:
    return x.mean(axis=-1)


def _std(x: np.ndarray) -> np.ndarray:
    return x.std(axis=-1, ddof=1)


def paired_ratio_ci(a, b, statistic: Callable[[np.ndarray], np.ndarray] = _mean,
                    resamples: int = BOOTSTRAP_RESAMPLES, level: float = LEVEL,
                    seed: int = BOOTSTRAP_SEED) -> tuple[float, float, float]:
    """(ratio, lo, hi): statistic(a) / statistic(b) and its paired percentile bootstrap interval.

    a[i] and b[i] are one seed's values; a resample draws seeds, keeping the pairs.
    """
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if len(a) != len(b) or len(a) == 0:
        raise ValueError(f"paired samples need the same positive length, got {len(a)} and {len(b)}")
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = float(statistic(a) / statistic(b))
        idx = np.random.default_rng(seed).integers(0, len(a), size=(resamples, len(a)))
        lo, hi = _percentiles(statistic(a[idx]) / statistic(b[idx]), level)
    return ratio, lo, hi


def wilson_interval(successes: int, n: int, level: float = LEVEL) -> tuple[float, float]:
    """Wilson score interval of a binomial rate (two-sided, `level` in 0.90, 0.95, 0.99)."""
    if n <= 0:
        return float("nan"), float("nan")
    z = {0.90: 1.6448536, 0.95: 1.9599640, 0.99: 2.5758293}[round(level, 2)]
    p = successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z / (1 + z * z / n) * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return max(0.0, centre - half), min(1.0, centre + half)


def least_successes(n: int, threshold: float, level: float = LEVEL) -> int | None:
    """Fewest successes of n whose Wilson interval lies at or above `threshold` (None: no count does)."""
    return next((k for k in range(n + 1) if wilson_interval(k, n, level)[0] >= threshold), None)


def _excursions(mine: list[dict]) -> dict | None:
    ex = [r["excursions"] for r in mine if r.get("excursions")]
    if not ex:
        return None
    return {"amplitude_min": min(e["amplitude_min"] for e in ex), "amplitude_max": max(e["amplitude_max"] for e in ex),
            "omega_s_min": min(e["omega_s_min"] for e in ex), "omega_s_max": max(e["omega_s_max"] for e in ex),
            "phase_deviation_max": max(e["phase_deviation_max"] for e in ex)}


def _loads(mine: list[dict]) -> dict | None:
    loads = [r["loads"] for r in mine if r.get("loads")]
    if not loads:
        return None
    return {"mean_p95_abs_torque": float(np.mean([x["p95_abs_torque"] for x in loads])),
            "mean_max_abs_torque": float(np.mean([x["max_abs_torque"] for x in loads])),
            "max_abs_torque": float(max(x["max_abs_torque"] for x in loads))}


def summarize(results: list[dict], controllers: list[str], floor: float, seed: int = BOOTSTRAP_SEED) -> list[dict]:
    """Per controller: cycles per metre (mean, 95 % bootstrap interval, s.e., median), escapes,
    jams, blow-ups, loads (N·m) and shape-parameter excursions."""
    rows = []
    for name in controllers:
        mine = [r for r in results if r["controller"] == name]
        cpm = np.array([r["cycles_per_meter"] for r in mine], dtype=float)
        escaped = int(sum(bool(r["escaped"]) for r in mine))
        rows.append({
            "controller": name, "trials": len(mine), "mean_cycles_per_meter": float(cpm.mean()),
            "ci95_cycles_per_meter": list(bootstrap_mean_ci(cpm, seed=seed)),
            "sem_cycles_per_meter": standard_error(cpm), "median_cycles_per_meter": float(np.median(cpm)),
            "escaped": escaped, "escape_rate": escaped / len(mine),
            "escape_rate_ci95": list(wilson_interval(escaped, len(mine))),
            "jams": int(sum(r["jams"] for r in mine)),
            "unstable": int(sum(bool(r.get("unstable", False)) for r in mine)),
            "ratio_to_slip_free": float(cpm.mean() / floor),
            "mean_distance_m": float(np.mean([r["distance_m"] for r in mine])),
            "mean_sim_time_s": float(np.mean([r["sim_time_s"] for r in mine])),
            "loads": _loads(mine), "excursions": _excursions(mine),
        })
    return rows


def paired_values(results: list[dict], a: str, b: str) -> tuple[np.ndarray, np.ndarray, list[int]]:
    """Cycles per metre of controllers a and b on the seeds both ran, in seed order."""
    of_a = {r["seed"]: r["cycles_per_meter"] for r in results if r["controller"] == a}
    of_b = {r["seed"]: r["cycles_per_meter"] for r in results if r["controller"] == b}
    seeds = sorted(set(of_a) & set(of_b))
    return np.array([of_a[s] for s in seeds]), np.array([of_b[s] for s in seeds]), seeds


def ratio_check(results: list[dict], a: str, b: str, threshold: float, what: str = "mean",
                 seed: int = BOOTSTRAP_SEED) -> dict:
    """Ratio of a's to b's mean (what "mean") or standard error ("s.e.": the s.d. ratio on shared seeds)."""
    x, y, seeds = paired_values(results, a, b)
    if not seeds:
        return {"label": f"{what} {a} / {what} {b}", "estimate": None, "ci95": None, "threshold": threshold,
                "side": "below", "seeds": 0, "holds": False}
    ratio, lo, hi = paired_ratio_ci(x, y, _mean if what == "mean" else _std, seed=seed)
    return {"label": f"{what} {a} / {what} {b}", "estimate": ratio, "ci95": [lo, hi], "threshold": threshold,
            "side": "below", "seeds": len(seeds), "holds": bool(hi < threshold)}


def _rate_check(results: list[dict], name: str, threshold: float, failures: bool) -> dict:
    mine = [r for r in results if r["controller"] == name]
    n = len(mine)
    k = sum((not r["escaped"]) if failures else bool(r["escaped"]) for r in mine)
    lo, hi = wilson_interval(k, n)
    # A rate target is a level, not a comparison: it holds on the rate measured, and the
    # Wilson interval says how sure (`holds_at_95`: its lower end clears the threshold).
    return {"label": f"{'failure' if failures else 'escape'} rate {name}", "estimate": k / n if n else None,
            "ci95": [lo, hi], "threshold": threshold, "side": "at least", "seeds": n,
            "holds": bool(n and k / n >= threshold), "holds_at_95": bool(lo >= threshold),
            "needs": least_successes(n, threshold)}


def better_cpg(rows: list[dict]) -> str | None:
    """The CPG with the lower mean cycles per metre, among those that ran."""
    cpgs = [r for r in rows if r["controller"] in CPG_CONTROLLERS]
    return min(cpgs, key=lambda r: r["mean_cycles_per_meter"])["controller"] if cpgs else None


def targets(results: list[dict], seed: int = BOOTSTRAP_SEED) -> list[dict]:
    """The comparisons of docs/results.md, each with its checks and whether all hold.

    A rate target holds when the measured rate reaches its threshold (its Wilson interval
    shown, and whether that clears it too); a ratio target when the upper end of the
    paired bootstrap interval lies below it. A target
    whose controllers did not run has `holds` None.
    """
    ran = {r["controller"] for r in results}
    rows = [{"controller": c, "mean_cycles_per_meter": float(np.mean(
        [r["cycles_per_meter"] for r in results if r["controller"] == c]))} for c in sorted(ran)]
    cpg = better_cpg(rows) or ""  # "" when no CPG ran: never in `ran`, so its targets are missing
    cpg_name = cpg or "no CPG ran"
    awp, serp = "amp-wave-phase", "serpenoid"
    specs: list[tuple[str, str, list[str], Callable[[], list[dict]]]] = [
        ("a", "serpenoid fails to escape in >= 30 % of trials", [serp],
         lambda: [_rate_check(results, serp, 0.30, failures=True)]),
        ("b", "amp-wave-phase escapes in >= 90 % of trials", [awp],
         lambda: [_rate_check(results, awp, 0.90, failures=False)]),
        ("c", "amp-wave-phase mean <= 0.6 x serpenoid's", [awp, serp],
         lambda: [ratio_check(results, awp, serp, 0.6, seed=seed)]),
        ("d", f"amp-wave-phase mean <= 0.6 x the better CPG's ({cpg_name})", [awp, cpg],
         lambda: [ratio_check(results, awp, cpg, 0.6, seed=seed)]),
        ("e", f"amp-wave-phase s.e. below serpenoid's and the better CPG's ({cpg_name})", [awp, serp, cpg],
         lambda: [ratio_check(results, awp, serp, 1.0, "s.e.", seed),
                  ratio_check(results, awp, cpg, 1.0, "s.e.", seed)]),
        ("f", "mean amp >= amp-wave >= amp-wave-phase", ["amp", "amp-wave", awp],
         lambda: [ratio_check(results, "amp-wave", "amp", 1.0, seed=seed),
                  ratio_check(results, awp, "amp-wave", 1.0, seed=seed)]),
        ("g", "amp-wave-phase (half-wave windows) beats central and decentral", [awp, "central", "decentral"],
         lambda: [ratio_check(results, awp, "central", 1.0, seed=seed),
                  ratio_check(results, awp, "decentral", 1.0, seed=seed)]),
    ]
    out = []
    for key, claim, needed, checks in specs:
        if all(c in ran for c in needed):
            made = checks()
            out.append({"id": key, "claim": claim, "checks": made, "holds": all(c["holds"] for c in made)})
        else:
            missing = [c for c in needed if c not in ran]
            out.append({"id": key, "claim": claim, "checks": [], "holds": None,
                        "missing": [c or "a CPG" for c in missing]})
    return out


# --------------------------------------------------------------------------- tables

def fmt_number(x, spec: str = ".2f") -> str:
    """A table cell: the number formatted, or a dash for none or a non-finite one."""
    return "–" if x is None or (isinstance(x, float) and not math.isfinite(x)) else format(x, spec)


def markdown_table(rows: list[dict], floor: float, seeds: list[int], board: str = DEFAULT_BOARD) -> str:
    """The result table: cycles per metre, escapes, failures, loads and excursions per controller."""
    lines = [f"Board {board}, seeds {seeds[0]}..{seeds[-1]} ({len(seeds)} trials per controller). "
             f"Slip-free floor: {floor:.3f} cycles/m. Intervals: 95 %, bootstrap "
             f"({BOOTSTRAP_RESAMPLES} resamples) for means, Wilson for rates.", "",
             "| controller | cycles/m mean [95 % CI] | s.e. | median | × floor | escaped | jams | unstable "
             "| mean distance (m) |",
             "|---|---|---|---|---|---|---|---|---|",
             f"| slip-free limit | {floor:.3f} | | | 1.00 | | | | |"]
    for r in rows:
        lo, hi = r["ci95_cycles_per_meter"]
        lines.append(f"| {r['controller']} | {r['mean_cycles_per_meter']:.2f} [{lo:.2f}, {hi:.2f}] "
                     f"| {fmt_number(r['sem_cycles_per_meter'])} | {r['median_cycles_per_meter']:.2f} "
                     f"| {r['ratio_to_slip_free']:.2f} | {r['escaped']}/{r['trials']} | {r['jams']} "
                     f"| {r['unstable']} | {r['mean_distance_m']:.2f} |")
    lines += ["", "Loads (N·m, per-trial p95 and max of |τ| over the joints, mean over trials) and "
              "excursions of the shape parameters (over all trials):", "",
              "| controller | p95 \\|τ\\| | max \\|τ\\| (mean) | max \\|τ\\| (all) | A_j range (rad) "
              "| ωs,j range (rad/body) | max phase deviation (rad) |",
              "|---|---|---|---|---|---|---|"]
    for r in rows:
        ld, ex = r.get("loads") or {}, r.get("excursions")
        a = f"{ex['amplitude_min']:.2f}..{ex['amplitude_max']:.2f}" if ex else "–"
        w = f"{ex['omega_s_min']:.2f}..{ex['omega_s_max']:.2f}" if ex else "–"
        lines.append(f"| {r['controller']} | {fmt_number(ld.get('mean_p95_abs_torque'))} "
                     f"| {fmt_number(ld.get('mean_max_abs_torque'))} | {fmt_number(ld.get('max_abs_torque'))} | {a} | {w} "
                     f"| {fmt_number(ex['phase_deviation_max'] if ex else None)} |")
    return "\n".join(lines) + "\n"


def targets_table(found: list[dict]) -> str:
    """Markdown: each target, its checks with estimate and 95 % interval, and the verdicts."""
    lines = ["Targets (a rate holds when the measured rate reaches the threshold, with its 95 % Wilson "
             "interval; a ratio holds when its 95 % paired bootstrap interval lies below the threshold):", "",
             "| target | holds | check | estimate [95 % CI] | threshold | check holds |",
             "|---|---|---|---|---|---|"]
    for t in found:
        verdict = {True: "**yes**", False: "no", None: "n/a"}[t["holds"]]
        if not t["checks"]:
            lines.append(f"| ({t['id']}) {t['claim']} | {verdict} | not run: {', '.join(t['missing'])} | | | |")
        for i, c in enumerate(t["checks"]):
            ci = f" [{fmt_number(c['ci95'][0])}, {fmt_number(c['ci95'][1])}]" if c["ci95"] else ""
            note = ""
            if "needs" in c:
                note = (f"; its interval clears the threshold from {c['needs']}/{c['seeds']}" if c["needs"] is not None
                        else f"; its interval cannot clear the threshold with {c['seeds']} trials")
            head = f"({t['id']}) {t['claim']} | {verdict}" if i == 0 else " | "
            lines.append(f"| {head} | {c['label']} | {fmt_number(c['estimate'])}{ci}{note} "
                         f"| {'≥' if c['side'] == 'at least' else '<'} {c['threshold']:g} "
                         f"| {'yes' if c['holds'] else 'no'} |")
    return "\n".join(lines) + "\n"


def parse_overrides(items: list[str] | None) -> dict[str, dict]:
    """`--overrides NAME=JSON` -> {controller: overrides}, each checked as the controller takes it
    (ValueError with a one-line reason)."""
    from head_planner.controller import controller_params

    out: dict[str, dict] = {}
    for item in items or []:
        name, eq, text = item.partition("=")
        if not eq:
            raise ValueError(f"--overrides {item!r}: expected CONTROLLER=JSON")
        try:
            value = json.loads(text)
        except json.JSONDecodeError as err:
            raise ValueError(f"--overrides {item!r}: not JSON ({err.msg})") from None
        if name in out:
            raise ValueError(f"--overrides names {name!r} twice")
        controller_params(name, value)
        out[name] = value
    return out


def fig6_command(args: argparse.Namespace, controllers: list[str]) -> str:
    """The command line that regenerates a table, every option spelt out."""
    argv = ["snake", "bench", "fig6", "--trials", str(args.trials), "--seeds", str(args.seeds),
            "--board", args.board, "--duration", f"{args.duration:g}", "--jobs", str(args.jobs),
            "--out", str(args.out)]
    for item in args.set or []:
        argv += ["--set", item]
    for item in args.overrides or []:
        argv += ["--overrides", item]
    for name in controllers:
        argv += ["--controller", name]
    return shlex.join(argv)


# --------------------------------------------------------------------------- commands

def _common_arguments(parser: argparse.ArgumentParser, out: str, controllers: tuple[str, ...]) -> None:
    parser.add_argument("--seeds", type=int, default=EVALUATION_SEED, metavar="FIRST",
                        help=f"first seed (default {EVALUATION_SEED}: evaluation seeds; below are for tuning)")
    parser.add_argument("--board", default=DEFAULT_BOARD, choices=board_names(),
                        help=f"peg board (default {DEFAULT_BOARD})")
    parser.add_argument("--out", type=Path, default=Path(out), metavar="DIR", help=f"default {out}")
    parser.add_argument("--jobs", type=int, default=2, help="worker processes (default 2, one per core)")
    parser.add_argument("--duration", type=float, default=120.0, help="trial time limit, s (default 120)")
    parser.add_argument("--controller", action="append", help=f"repeatable; default: {' '.join(controllers)}")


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
    parser = argparse.ArgumentParser(
        prog="snake bench fig6",
        description="The paper's Fig. 6 on a peg board: every controller on the same evaluation seeds; "
                    "cycles per metre with 95 % bootstrap intervals, loads, excursions and the targets.")
    parser.add_argument("--trials", type=int, default=30, help="seeds per controller (default 30)")
    parser.add_argument("--set", action="append", metavar="pegs.FIELD=VALUE",
                        help="a board or robot variant: replace a PegParams, WorldParams or RobotParams field "
                             "(repeatable), e.g. --set world.mu_peg=0.1 --set pegs.spacing=0.2 "
                             "--set robot.k_spring=10")
    parser.add_argument("--overrides", action="append", metavar="CONTROLLER=JSON",
                        help="gains other than a controller's preset (repeatable), e.g. a tuning study's best: "
                             "--overrides 'amp-wave-phase={\"steepness\": 30}'")
    _common_arguments(parser, "out/fig6", FIG6_CONTROLLERS)
    args = parser.parse_args(argv)
    controllers = _check(parser, args)
    try:
        settings = {target: fields or None for target, fields in parse_settings(args.set).items()}
        board_config(controllers[0], args.seeds, args.duration, args.board, overrides=None, **settings)
        gains = parse_overrides(args.overrides)
        if set(gains) - set(controllers):
            raise ValueError(f"--overrides for {sorted(set(gains) - set(controllers))}, which do not run")
    except ValueError as err:
        parser.error(str(err))
    label = " ".join([args.board, *(f"+ {item}" for item in args.set or []),
                      *(f"+ {name} with its --overrides" for name in gains)])
    if args.trials < 1:
        parser.error("--trials must be >= 1")
    if args.seeds < EVALUATION_SEED:
        print(f"note: seeds from {args.seeds} include tuning seeds (below {EVALUATION_SEED})", file=sys.stderr)
    from head_planner.body import DEFAULT_MODULES, MODULE_LENGTH_M
    from head_planner.core.params import WaveParams

    floor = slip_free_cycles_per_meter(DEFAULT_MODULES * MODULE_LENGTH_M, WaveParams().omega_s)
    seeds = list(range(args.seeds, args.seeds + args.trials))
    started = time.monotonic()
    results = run_jobs([Job(c, s, args.duration, args.board, overrides=gains.get(c), **settings)
                        for c in controllers for s in seeds], args.jobs)
    wall = time.monotonic() - started
    rows = summarize(results, controllers, floor)
    found = targets(results)
    args.out.mkdir(parents=True, exist_ok=True)
    command = fig6_command(args, controllers)
    table = markdown_table(rows, floor, seeds, label) + "\n" + targets_table(found)
    (args.out / "table.md").write_text(f"`{command}`\n\n{table}\nWall time: {wall:.0f} s on {args.jobs} workers.\n")
    (args.out / "table.json").write_text(json.dumps(
        {"command": command, "board": args.board, "settings": args.set or [], "seeds": seeds, "duration": args.duration,
         "slip_free_cycles_per_meter": floor, "wall_time_s": wall, "rows": rows, "targets": found,
         "trials": [{k: v for k, v in r.items() if k != "pegs_xy"} for r in results]}, indent=1))
    from sim_world.bench.plots import plot_best_controller, plot_fig6_bars, plot_trajectories

    plot_fig6_bars(rows, floor, args.out / "fig6.png", label)
    plot_trajectories(results, controllers, args.out / "trajectories.png")
    best = best_compliant(rows)
    plot_best_controller(board_config(best, seeds[0], args.duration, args.board, overrides=gains.get(best),
                                      record_controller=True, **settings), args.out)
    print(f"{command}\n\n{table}")
    print(f"wall time {wall:.0f} s; outputs in {args.out}/ (table.md, table.json, fig6.png, "
          f"trajectories.png, best_*.png; best compliant controller: {best})")
    return 0


def best_compliant(rows: list[dict]) -> str:
    """Most escapes, then lowest mean, among the shape-based controllers with compliant parameters.

    Its shape parameters and windows are what the plots show; an open-loop or CPG
    controller has none to show, even where it ranks first.
    """
    from head_planner.controller import controller_params
    from head_planner.core.params import ShapeParams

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
    _common_arguments(parser, "out/spacing", SPACING_CONTROLLERS)
    args = parser.parse_args(argv)
    controllers = args.controller or list(SPACING_CONTROLLERS)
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
            jobs += [Job(c, s, args.duration, args.board, pegs) for c in controllers for s in seeds]
    results = run_jobs(jobs, args.jobs)
    for job, result in zip(jobs, results):
        assert job.pegs is not None  # every job of the sweep names its pegs
        result["kind"] = job.pegs["kind"]
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "spacing.json").write_text(json.dumps(
        [{k: v for k, v in r.items() if k not in ("pegs_xy", "trajectory")} for r in results], indent=1))
    from sim_world.bench.plots import plot_spacing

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
