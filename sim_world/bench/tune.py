"""`snake bench tune`: an Optuna study of one controller's gains on the tuning seeds.

One study per controller and board: a seeded TPE sampler proposes a gain set, its
seeds run in batches on a pool of spawned workers, and the running mean cycles per
metre goes to Optuna after each batch, so the median pruner stops a bad gain set
early. The objective is the mean cycles per metre over the tuning seeds (the paper's
metric, which a jam or a blow-up dominates). Tuning seeds lie below 10000; the
evaluation seeds of `snake bench fig6` (from 10000) never enter a study.

The study lives in an RDB (SQLite file by default): a run resumes it, and several
machines pointing `--storage` at one database share it; `--budget` is the study's
total number of trials, the same for every controller.

Search space. Amplitude and ωs gains are drawn as (stiffness K, natural frequency ωn,
damping ratio ζ) of the loop the admittance closes with the SEA spring: a pushed joint
adds k_spring ΣJ² to the parameter's stiffness, so M = (K + k_spring c)/ωn² and
B = 2ζ√((K + k_spring c) M), with c the typical ΣJ² of the parameter (LOOP_SHARE).
The temporal phase and the CPG offsets are drawn by their free admittance, ωn = √(K/M)
and ζ = B/(2√(KM)), so every phase gain set returns after a push within a few seconds.
Half-wave controllers add the steepness m; CPGs draw the coupling w and the feedback gains.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sim_world.bench.fig6 import DEFAULT_BOARD, EVALUATION_SEED, Job, board_names, run_jobs, worker_pool
from sim_world.params import RobotParams

K_SPRING = RobotParams().k_spring  # N·m/rad
#: typical Σ_i J_i² of a parameter over the joints it couples (A: ~3 joints at sin²;
#: ωs: A cos φ (s - e_j) over a half-wave); 0: the free admittance
LOOP_SHARE = {"amplitude": 1.5, "omega_s": 0.03, "phase": 0.0, "offset": 0.0}


@dataclass(frozen=True)
class Dimension:
    """One searched number: its Optuna name, range and scale."""

    name: str
    low: float
    high: float
    log: bool = True


#: (K, ωn, ζ) ranges of each compliant shape parameter's eq. (7) gains
SHAPE_RANGES = {
    "amplitude": ((0.3, 30.0), (2.0, 10.0), (0.7, 1.5)),
    "omega_s": ((0.02, 2.0), (2.0, 10.0), (0.7, 1.5)),
    "phase": ((0.1, 10.0), (1.5, 4.0), (0.6, 1.2)),
    "offset": ((0.1, 10.0), (1.0, 10.0), (0.5, 1.5)),
}
STEEPNESS_RANGE = (15.0, 80.0)
CPG_DIMENSIONS = (Dimension("coupling", 1.0, 20.0), Dimension("offset_feedback_gain", 0.005, 3.0),
                  Dimension("amplitude_feedback_gain", 0.01, 3.0))
DEFAULT_BUDGET = 60


def _gain_dimensions(parameter: str) -> list[Dimension]:
    (k_lo, k_hi), (w_lo, w_hi), (z_lo, z_hi) = SHAPE_RANGES[parameter]
    return [Dimension(f"{parameter}_K", k_lo, k_hi), Dimension(f"{parameter}_wn", w_lo, w_hi),
            Dimension(f"{parameter}_zeta", z_lo, z_hi, log=False)]


def search_space(controller: str) -> list[Dimension]:
    """The dimensions searched for a named controller (empty: nothing to tune)."""
    from head_planner.controller import controller_params
    from head_planner.core.params import CPGParams

    params = controller_params(controller)
    if isinstance(params, CPGParams):
        return list(CPG_DIMENSIONS) + _gain_dimensions("offset")
    dims = [d for name in ("amplitude", "omega_s", "phase", "offset") if name in params.compliant
            for d in _gain_dimensions(name)]
    if params.basis == "halfwave" and params.compliant:
        dims.append(Dimension("steepness", *STEEPNESS_RANGE))
    return dims


def gains(stiffness: float, natural_frequency: float, damping_ratio: float, loop_share: float = 0.0) -> dict:
    """Eq. (7) gains whose loop with the SEA spring (share `loop_share`; 0: free) has ωn and ζ."""
    loaded = stiffness + K_SPRING * loop_share
    mass = loaded / natural_frequency**2
    return {"mass": mass, "damping": 2 * damping_ratio * math.sqrt(loaded * mass), "stiffness": stiffness}


def overrides_from_params(params: dict[str, float], base: dict | None = None) -> dict:
    """Controller overrides of one point of the search space, on top of `base`."""
    out = dict(base or {})
    for parameter in SHAPE_RANGES:
        if f"{parameter}_K" in params:
            out[f"{parameter}_gains"] = gains(params[f"{parameter}_K"], params[f"{parameter}_wn"],
                                              params[f"{parameter}_zeta"], LOOP_SHARE[parameter])
    for name in ("steepness",) + tuple(d.name for d in CPG_DIMENSIONS):
        if name in params:
            out[name] = float(params[name])
    return out


def shipped_point(controller: str, space: list[Dimension]) -> dict[str, float]:
    """The shipped preset as a point of the search space (clipped into it): a study's first trial."""
    from head_planner.controller import controller_params

    params = controller_params(controller)
    point: dict[str, float] = {}
    for parameter in SHAPE_RANGES:
        gains_of = getattr(params, f"{parameter}_gains", None)
        if gains_of is None or f"{parameter}_K" not in {d.name for d in space}:
            continue
        loaded = gains_of.stiffness + K_SPRING * LOOP_SHARE[parameter]
        point[f"{parameter}_K"] = gains_of.stiffness
        point[f"{parameter}_wn"] = math.sqrt(loaded / gains_of.mass)
        point[f"{parameter}_zeta"] = gains_of.damping / (2 * math.sqrt(loaded * gains_of.mass))
    for d in space:
        if d.name not in point and hasattr(params, d.name):
            point[d.name] = float(getattr(params, d.name))
    return {d.name: min(max(point[d.name], d.low), d.high) for d in space if d.name in point}


def tuning_seeds(first: int, count: int) -> list[int]:
    """The tuning seeds first..first+count-1; ValueError unless all lie in 0..9999."""
    if count < 1:
        raise ValueError(f"--trials must be >= 1, got {count}")
    if first < 0 or first + count > EVALUATION_SEED:
        raise ValueError(f"tuning seeds {first}..{first + count - 1} must lie in 0..{EVALUATION_SEED - 1}; "
                         f"seeds from {EVALUATION_SEED} are for evaluation")
    return list(range(first, first + count))


def study_identity(args: argparse.Namespace, seeds: list[int]) -> dict:
    """What a study's trials depend on; a resumed study must match it."""
    return {"controller": args.controller, "board": args.board, "seeds": [seeds[0], len(seeds)],
            "duration": args.duration, "base": args.base}


def sqlite_parent(storage: str) -> Path | None:
    """The directory an sqlite:/// URL's file lives in (None for other URLs and in-memory)."""
    prefix = "sqlite:///"
    if not storage.startswith(prefix) or storage[len(prefix):] in ("", ":memory:"):
        return None
    return Path(storage[len(prefix):]).parent


def make_objective(controller: str, seeds: list[int], duration: float, board: str, base: dict,
                   batch: int, n_workers: int, pool, space: list[Dimension]):
    """The study's objective: mean cycles per metre over `seeds`, reported batch by batch."""
    import optuna

    def objective(trial) -> float:
        params = {d.name: trial.suggest_float(d.name, d.low, d.high, log=d.log) for d in space}
        overrides = overrides_from_params(params, base)
        trial.set_user_attr("overrides", overrides)
        cpm: list[float] = []
        escaped = unstable = 0
        for start in range(0, len(seeds), batch):
            chunk = seeds[start:start + batch]
            results = run_jobs([Job(controller, s, duration, board, None, overrides) for s in chunk],
                               n_workers, pool=pool, show_progress=False)
            cpm += [float(r["cycles_per_meter"]) for r in results]
            escaped += sum(bool(r["escaped"]) for r in results)
            unstable += sum(bool(r.get("unstable", False)) for r in results)
            trial.set_user_attr("cycles_per_meter", cpm)
            trial.set_user_attr("escaped", escaped)
            trial.set_user_attr("unstable", unstable)
            running = float(np.mean(cpm))
            if len(cpm) < len(seeds):
                trial.report(running, step=len(cpm))
                if trial.should_prune():
                    raise optuna.TrialPruned(f"running mean {running:.2f} after {len(cpm)} seeds")
        return float(np.mean(cpm))

    return objective


def trial_line(trial) -> str:
    """One line per finished trial: value or pruning point, escapes, blow-ups, parameters."""
    cpm = trial.user_attrs.get("cycles_per_meter", [])
    n = len(cpm)
    complete = trial.state.name == "COMPLETE"
    head = (f"{trial.value:8.2f} cycles/m" if complete
            else f"{trial.state.name.lower()} at {n} seeds" + (f" ({np.mean(cpm):.2f})" if n else ""))
    median = f", median {np.median(cpm):.2f}" if n else ""
    params = ", ".join(f"{k} {v:.4g}" for k, v in trial.params.items())
    return (f"trial {trial.number:3d}: {head}{median}, escaped {trial.user_attrs.get('escaped', 0)}/{n}, "
            f"unstable {trial.user_attrs.get('unstable', 0)}; {params}")


def best_trials(study, count: int = 5) -> list:
    """The study's complete trials, lowest mean cycles per metre first."""
    import optuna

    done = [t for t in study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,))]
    return sorted(done, key=lambda t: t.value)[:count]


def report(study, out: Path, count: int) -> None:
    """Print the study's counts and best trials; write the best overrides and the ranking to `out`."""
    import optuna

    states = [t.state for t in study.get_trials(deepcopy=False)]
    tally = ", ".join(f"{sum(s == state for s in states)} {state.name.lower()}" for state in
                      (optuna.trial.TrialState.COMPLETE, optuna.trial.TrialState.PRUNED,
                       optuna.trial.TrialState.FAIL, optuna.trial.TrialState.RUNNING))
    print(f"study {study.study_name}: {len(states)} trials ({tally}); {json.dumps(study.user_attrs)}")
    best = best_trials(study, count)
    for t in best:
        print(trial_line(t))
    if not best:
        print("no complete trial yet")
        return
    out.parent.mkdir(parents=True, exist_ok=True)
    ranked = [{"number": t.number, "mean_cycles_per_meter": t.value, "params": t.params,
               "overrides": t.user_attrs.get("overrides"), "escaped": t.user_attrs.get("escaped"),
               "unstable": t.user_attrs.get("unstable"), "cycles_per_meter": t.user_attrs.get("cycles_per_meter")}
              for t in best]
    out.write_text(json.dumps({"study": study.study_name, **study.user_attrs, "best_overrides": ranked[0]["overrides"],
                               "best": ranked}, indent=1))
    print(f"best overrides (trial {best[0].number}) in {out}: {json.dumps(ranked[0]['overrides'])}")


def _fail(message: str) -> int:
    print(f"snake bench tune: error: {message}", file=sys.stderr)
    return 2


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="snake bench tune",
        description="An Optuna study (seeded TPE, median pruner, RDB storage) of one controller's gains: "
                    "objective the mean cycles per metre over tuning seeds below 10000.")
    parser.add_argument("--controller", required=True)
    parser.add_argument("--board", default=DEFAULT_BOARD, choices=board_names(),
                        help=f"peg board (default {DEFAULT_BOARD})")
    parser.add_argument("--budget", type=int, default=DEFAULT_BUDGET,
                        help=f"Optuna trials of the study in all, resumed runs and machines included "
                             f"(default {DEFAULT_BUDGET}, the same for every controller)")
    parser.add_argument("--seeds", type=int, default=0, metavar="FIRST", help="first tuning seed (default 0)")
    parser.add_argument("--trials", type=int, default=40, help="tuning seeds per gain set (default 40)")
    parser.add_argument("--batch", type=int, default=10,
                        help="seeds between reports to the pruner (default 10)")
    parser.add_argument("--warmup", type=int, default=10,
                        help="seeds a gain set runs before it may be pruned (default 10)")
    parser.add_argument("--startup", type=int, default=5,
                        help="complete trials before the pruner acts (default 5)")
    parser.add_argument("--duration", type=float, default=60.0, help="trial time limit, s (default 60)")
    parser.add_argument("--base", type=json.loads, default={}, help="JSON overrides held fixed")
    parser.add_argument("--jobs", type=int, default=2, help="worker processes (default 2)")
    parser.add_argument("--sampler-seed", type=int, default=1, help="seed of the TPE sampler (default 1)")
    parser.add_argument("--storage", default=None,
                        help="study storage URL (default sqlite:///out/tune/<controller>.db)")
    parser.add_argument("--study-name", default=None, help="default <controller>-<board>")
    parser.add_argument("--out", type=Path, default=None,
                        help="best overrides JSON (default out/tune/<study-name>.json)")
    parser.add_argument("--show", action="store_true", help="list the study's best trials and run nothing")
    parser.add_argument("--top", type=int, default=5, help="best trials listed (default 5)")
    args = parser.parse_args(argv)
    try:
        seeds = tuning_seeds(args.seeds, args.trials)
        space = search_space(args.controller)
    except ValueError as err:
        return _fail(str(err))
    if not space:
        return _fail(f"controller {args.controller!r} has no gains to tune")
    if not isinstance(args.base, dict):
        return _fail(f"--base must be a JSON object, got {json.dumps(args.base)}")
    try:  # the base overrides as every trial will apply them, checked before any study starts
        from head_planner.controller import controller_params

        controller_params(args.controller, overrides_from_params(shipped_point(args.controller, space), args.base))
    except ValueError as err:
        return _fail(str(err))
    if args.jobs < 1 or args.batch < 1 or args.duration <= 0 or args.budget < 1:
        return _fail("--jobs, --batch and --budget must be >= 1 and --duration > 0")
    storage = args.storage or f"sqlite:///out/tune/{args.controller}.db"
    name = args.study_name or f"{args.controller}-{args.board}"
    out = args.out or Path("out/tune") / f"{name}.json"
    parent = sqlite_parent(storage)
    if parent is not None:
        parent.mkdir(parents=True, exist_ok=True)

    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    if args.show:
        try:
            study = optuna.load_study(study_name=name, storage=storage)
        except KeyError:
            return _fail(f"no study {name!r} in {storage}")
        report(study, out, args.top)
        return 0
    study = optuna.create_study(
        storage=storage, study_name=name, direction="minimize", load_if_exists=True,
        sampler=optuna.samplers.TPESampler(seed=args.sampler_seed, multivariate=True),
        pruner=optuna.pruners.MedianPruner(n_startup_trials=args.startup, n_warmup_steps=args.warmup))
    identity = study_identity(args, seeds)
    if not study.user_attrs:
        for key, value in identity.items():
            study.set_user_attr(key, value)
    elif study.user_attrs != identity:
        return _fail(f"study {name!r} in {storage} is of {json.dumps(study.user_attrs)}, not {json.dumps(identity)}; "
                     f"choose another --study-name")
    counted = (optuna.trial.TrialState.COMPLETE, optuna.trial.TrialState.PRUNED)
    if not study.get_trials(deepcopy=False):
        study.enqueue_trial(shipped_point(args.controller, space))  # the shipped gains as the baseline
    remaining = args.budget - len(study.get_trials(deepcopy=False, states=counted))
    print(f"study {name} in {storage}: {len(space)} dimensions, seeds {seeds[0]}..{seeds[-1]}, "
          f"{max(remaining, 0)} of {args.budget} trials to run")
    if remaining > 0:
        with worker_pool(args.jobs) as pool:
            objective = make_objective(args.controller, seeds, args.duration, args.board, args.base,
                                       args.batch, args.jobs, pool, space)
            study.optimize(objective, n_trials=remaining,
                           callbacks=[optuna.study.MaxTrialsCallback(args.budget, states=counted),
                                      lambda _study, trial: print(trial_line(trial), flush=True)])
    report(study, out, args.top)
    return 0
