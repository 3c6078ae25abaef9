"""`snake bench controller`: microseconds per head step and per module setpoint.

Each figure is the median over many batches of a forced controller (random
torques), for the 9 active joints of an 18-module snake, on one core.
"""
from __future__ import annotations

import argparse
import json
import statistics
import time

import numpy as np

from head_planner.body import active_joint_arc_lengths
from head_planner.controller import CONTROLLER_NAMES, controller_params
from head_planner.core.cpg import CentralFeedback, NeighborPhase, initial_oscillators, nominal_offset, oscillator_step, \
    uniform_spacing
from head_planner.cpg_central import central_feedback_step
from head_planner.head import head_step
from head_planner.core.module_side import joint_setpoint
from head_planner.core.params import CPGParams, ShapeParams
from head_planner.shape_state import initial_shape_state

TARGETS_US = {"head_step": 100.0, "module_setpoint": 20.0}


def _median_us(fn, batches: int, per_batch: int) -> float:
    samples = []
    for _ in range(batches):
        start = time.perf_counter_ns()
        for _ in range(per_batch):
            fn()
        samples.append((time.perf_counter_ns() - start) / per_batch / 1e3)
    return statistics.median(samples)


def head_stepper(name: str, n_modules: int, dt: float = 0.005):
    """One forced head step of the named controller per call (random torques, a state 2 s into
    a run for the shape-based ones), and the state it steps from (None for a CPG)."""
    joint_s = active_joint_arc_lengths(n_modules)
    params = controller_params(name)
    rng = np.random.default_rng(0)
    if isinstance(params, CPGParams):
        eps0 = nominal_offset(params, uniform_spacing(joint_s))
        tau, angles = np.full(len(joint_s), 0.5), np.full(len(joint_s), 0.2)
        central = CentralFeedback(eps0, 0.0, 0.0)
        return (lambda: central_feedback_step(central, params, eps0, tau, angles, dt)), None
    assert isinstance(params, ShapeParams), f"{name} is neither a CPG nor shape-based"
    state = initial_shape_state(params, joint_s, 0.0)
    for k in range(1, 400):
        state = head_step(state, params, joint_s, rng.normal(0, 1.5, len(joint_s)), k * dt, dt)
    tau = rng.normal(0, 1.5, len(joint_s))
    box = {"state": state}

    def one_head_step():
        st = box["state"]
        box["state"] = head_step(st, params, joint_s, tau, st.t + dt, dt)

    return one_head_step, state


def warm_head_step_us(name: str, n_modules: int, batches: int, per_batch: int) -> float:
    """The head step's µs, back to back (the median of batches): this bench's figure."""
    return _median_us(head_stepper(name, n_modules)[0], batches, per_batch)


def cold_head_step_us(name: str, n_modules: int, period: float, steps: int = 200) -> float:
    """Median CPU time (µs) of one head step taken once per control ``period``, sleeping between
    steps as a running head does. On a shared virtual machine a step after a sleep costs several
    times a step taken back to back (the caches, and the core's own state, are gone)."""
    step, _ = head_stepper(name, n_modules)
    samples = []
    for _ in range(steps):
        time.sleep(period)
        start = time.thread_time_ns()
        step()
        samples.append((time.thread_time_ns() - start) / 1e3)
    return statistics.median(samples)


def bench_shape(name: str, n_modules: int, batches: int, per_batch: int, dt: float = 0.005) -> dict:
    joint_s = active_joint_arc_lengths(n_modules)
    params = controller_params(name)
    assert isinstance(params, ShapeParams), f"{name} is not a shape-based controller"
    one_head_step, state = head_stepper(name, n_modules, dt)
    assert state is not None, "a shape-based head steps from a state"
    s_mid = float(joint_s[len(joint_s) // 2])
    head = _median_us(one_head_step, batches, per_batch)
    fresh = _median_us(lambda: joint_setpoint(state, params, s_mid, state.t), batches, per_batch)
    late = _median_us(lambda: joint_setpoint(state, params, s_mid, state.t + 0.003), batches, per_batch)
    return {"controller": name, "head_step_us": head, "module_setpoint_us": fresh,
            "module_setpoint_dead_reckoned_us": late, "windows": state.n_windows}


def bench_cpg(name: str, n_modules: int, batches: int, per_batch: int, dt: float = 0.005) -> dict:
    joint_s = active_joint_arc_lengths(n_modules)
    params = controller_params(name)
    assert isinstance(params, CPGParams), f"{name} is not a CPG"
    eps0 = nominal_offset(params, uniform_spacing(joint_s))
    osc = initial_oscillators(params, joint_s)
    msgs = [NeighborPhase(o.phase, 0.1, o.offset) for o in osc]
    central = CentralFeedback(eps0, 0.0, 0.0)
    head = _median_us(head_stepper(name, n_modules, dt)[0], batches, per_batch)
    module = _median_us(lambda: oscillator_step(osc[4], params, eps0, 0.5, 0.2, msgs[3], msgs[5], central, dt),
                        batches, per_batch)
    return {"controller": name, "head_step_us": head, "module_setpoint_us": module,
            "module_setpoint_dead_reckoned_us": None, "windows": None}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="snake bench controller", description=__doc__.splitlines()[0])
    parser.add_argument("--modules", type=int, default=18)
    parser.add_argument("--batches", type=int, default=31)
    parser.add_argument("--per-batch", type=int, default=200)
    parser.add_argument("--controller", action="append", choices=CONTROLLER_NAMES,
                        help="repeatable; default: all")
    parser.add_argument("--json", metavar="FILE")
    args = parser.parse_args(argv)
    rows = []
    for name in args.controller or CONTROLLER_NAMES:
        bench = bench_cpg if name.startswith("cpg") else bench_shape
        rows.append(bench(name, args.modules, args.batches, args.per_batch))
    print(f"{'controller':16s} {'head step µs':>13s} {'module setpoint µs':>19s} {'dead-reckoned µs':>17s} {'windows':>8s}")
    for r in rows:
        late = "-" if r["module_setpoint_dead_reckoned_us"] is None else f"{r['module_setpoint_dead_reckoned_us']:.1f}"
        print(f"{r['controller']:16s} {r['head_step_us']:13.1f} {r['module_setpoint_us']:19.1f} {late:>17s} "
              f"{r['windows'] if r['windows'] is not None else '-':>8}")
    worst_head = max(r["head_step_us"] for r in rows)
    worst_module = max(max(r["module_setpoint_us"], r["module_setpoint_dead_reckoned_us"] or 0) for r in rows)
    print(f"targets: head step <= {TARGETS_US['head_step']:.0f} µs (worst {worst_head:.1f}), "
          f"module setpoint <= {TARGETS_US['module_setpoint']:.0f} µs (worst {worst_module:.1f})")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"modules": args.modules, "rows": rows, "targets_us": TARGETS_US}, f, indent=1)
    return 0
