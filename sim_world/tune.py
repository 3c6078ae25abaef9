"""`snake bench tune`: random search of a controller's gains on the tuning seeds only.

Honesty rule of the comparison: gains are chosen on seeds 0-999 and evaluated on
seeds from 10000. Each sample draws eq. (7) gains as (stiffness K, natural
frequency ωn, damping ratio ζ) of the loop the admittance closes with the SEA
spring: a pushed joint adds k_spring ΣJ² to the parameter's stiffness, so
M = (K + k_spring c)/ωn² and B = 2ζ√((K + k_spring c) M), with c the typical ΣJ²
of the parameter (below). Drawing ωn for K alone once gave tiny masses, an
admittance far faster than the spring, and blow-ups. CPG samples draw the
feedback gains. The objective is the mean cycles per metre (the paper's metric,
which a jam or a blow-up dominates), over the tuning seeds.
"""
from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np

from sim_world.bench_fig6 import run_jobs

#: log-uniform ranges: (K, ωn, ζ) per shape parameter; CPG gains
SHAPE_RANGES = {
    "amplitude": ((0.3, 30.0), (2.0, 10.0), (0.7, 1.5)),
    "omega_s": ((0.02, 2.0), (2.0, 10.0), (0.7, 1.5)),
    "phase": ((0.1, 10.0), (1.0, 6.0), (0.7, 1.5)),
}
CPG_RANGES = {"offset_feedback_gain": (0.01, 3.0), "amplitude_feedback_gain": (0.01, 3.0), "coupling": (1.0, 10.0)}
#: typical Σ_i J_i² of a parameter over the joints it couples (A: ~3 joints at sin²;
#: ωs: A cos φ (s - e_j) over a half-wave; Ωt: A cos φ over all 9 joints)
LOOP_SHARE = {"amplitude": 1.5, "omega_s": 0.03, "phase": 2.7}
K_SPRING = 20.0  # N·m/rad, sim_world.params.RobotParams.k_spring
COMPLIANT_OF = {"amp": ("amplitude",), "amp-wave": ("amplitude", "omega_s"),
                "amp-wave-phase": ("amplitude", "omega_s", "phase"), "gaussian-amp": ("amplitude",),
                "central": ("amplitude", "omega_s", "phase"), "decentral": ("amplitude", "omega_s", "phase")}


def _log_uniform(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(math.exp(rng.uniform(math.log(lo), math.log(hi))))


def gains(stiffness: float, natural_frequency: float, damping_ratio: float, loop_share: float = 0.0) -> dict:
    """Eq. (7) gains whose loop with the SEA spring has frequency ωn and damping ratio ζ."""
    loaded = stiffness + K_SPRING * loop_share
    mass = loaded / natural_frequency**2
    return {"mass": mass, "damping": 2 * damping_ratio * math.sqrt(loaded * mass), "stiffness": stiffness}


def sample_overrides(controller: str, rng: np.random.Generator, tune: tuple[str, ...], base: dict) -> dict:
    """One random point of the search space, on top of `base` (values tuned before)."""
    out = dict(base)
    if controller.startswith("cpg"):
        for name, (lo, hi) in CPG_RANGES.items():
            out[name] = _log_uniform(rng, lo, hi)
        return out
    for name in tune:
        k, wn, zeta = (_log_uniform(rng, *r) for r in SHAPE_RANGES[name])
        out[f"{name}_gains"] = gains(k, wn, zeta, LOOP_SHARE[name])
    if "steepness" in tune or controller in ("amp", "amp-wave", "amp-wave-phase"):
        out["steepness"] = _log_uniform(rng, 20.0, 80.0)
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="snake bench tune", description=__doc__.splitlines()[0])
    parser.add_argument("--controller", required=True)
    parser.add_argument("--samples", type=int, default=12)
    parser.add_argument("--trials", type=int, default=8, help="tuning seeds per sample")
    parser.add_argument("--seeds", type=int, default=0, help="first tuning seed (must stay below 1000)")
    parser.add_argument("--duration", type=float, default=60.0)
    parser.add_argument("--tune", nargs="*", default=None, help="parameters to search (default: all compliant)")
    parser.add_argument("--base", type=json.loads, default={}, help="JSON overrides held fixed")
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--search-seed", type=int, default=1)
    parser.add_argument("--out", type=Path, default=Path("out/tune"))
    args = parser.parse_args(argv)
    if args.seeds + args.trials > 1000:
        parser.error("tuning seeds must lie in 0-999; evaluation seeds start at 10000")
    tune = tuple(args.tune) if args.tune is not None else COMPLIANT_OF.get(args.controller, ())
    rng = np.random.default_rng(args.search_seed)
    candidates = [dict(args.base)] + [sample_overrides(args.controller, rng, tune, args.base)
                                      for _ in range(args.samples)]
    seeds = list(range(args.seeds, args.seeds + args.trials))
    jobs = [(args.controller, s, args.duration, None, c) for c in candidates for s in seeds]
    results = run_jobs(jobs, args.jobs)
    scored = []
    for i, overrides in enumerate(candidates):
        mine = results[i * len(seeds):(i + 1) * len(seeds)]
        cpm = [r["cycles_per_meter"] for r in mine]
        scored.append({"overrides": overrides, "mean_cycles_per_meter": float(np.mean(cpm)),
                       "unstable": int(sum(r.get("unstable", False) for r in mine)),
                       "median_cycles_per_meter": float(np.median(cpm)),
                       "escaped": int(sum(r["escaped"] for r in mine)), "cycles_per_meter": cpm})
    scored.sort(key=lambda r: r["mean_cycles_per_meter"])
    args.out.mkdir(parents=True, exist_ok=True)
    path = args.out / f"tune_{args.controller}.json"
    path.write_text(json.dumps({"controller": args.controller, "seeds": seeds, "duration": args.duration,
                                "ranked": scored}, indent=1))
    for r in scored[:5]:
        print(f"{r['mean_cycles_per_meter']:8.2f} cycles/m (median {r['median_cycles_per_meter']:.2f}, "
              f"escaped {r['escaped']}/{len(seeds)}, unstable {r['unstable']}): {json.dumps(r['overrides'])}")
    print(f"baseline (given overrides): {next(r['mean_cycles_per_meter'] for r in scored if r['overrides'] == args.base):.2f}; "
          f"all in {path}")
    return 0
