"""The loop bench's ratios and targets, pure: which runs are compared, and what is judged met."""
from __future__ import annotations

import pytest

from deploy.loopbench.bench import ratios, targets


def _run(kind: str, p99: float, cpu: float, missed: float, step_us: float | None = None, bench_us=None) -> dict:
    run = {"kind": kind, "modules": 18, "rate_hz": 100.0, "fanin": {"ms": {"p50": p99 / 3, "p99": p99},
                                                                     "missed_share": missed},
           "encoder_to_command": {"ms": {"p99": 1.0}}, "cpu_share": {"module_mean": cpu},
           "rss_mb": {"module_max": 39.0}}
    if step_us is not None:
        run.update(head_step_us={"p50": step_us}, head_step_bench_us=bench_us)
    return run


def test_each_run_of_ours_is_compared_with_the_plain_run_beside_it():
    runs = [_run("ours", 6.0, 0.06, 0.02, 120.0, 100.0), _run("plain", 4.0, 0.05, 0.0),
            _run("plain", 2.0, 0.04, 0.01), _run("ours", 2.8, 0.05, 0.015, 200.0, 100.0)]
    first, second = ratios(runs)
    assert (first["fanin_p99"], first["module_cpu"], first["missed_over_plain"]) == (1.5, 1.2, 0.02)
    assert (second["fanin_p99"], second["module_cpu"], second["missed_over_plain"]) == (1.4, 1.25, 0.005)
    judged = targets({"runs": runs, "ratios": [first, second]})
    # a target over repeated runs is met only when every run meets it
    assert judged["fanin_p99_ratio_18x100hz"] == {"value": [1.5, 1.4], "met": True}
    assert judged["module_cpu_ratio_18x100hz"] == {"value": [1.2, 1.25], "met": True}
    assert judged["missed_over_plain_18x100hz"] == {"value": [0.02, 0.005], "met": False}
    assert judged["head_step_ratio_18x100hz"] == {"value": [1.2, 2.0], "met": False}
    assert judged["rss_le_40mb_18x100hz"]["met"] is True


def test_lockstep_target_is_the_wall_time_ratio():
    judged = targets({"runs": [], "lockstep": {"distributed_over_in_process": 0.25}})
    assert judged["lockstep_wall_ratio"] == {"value": pytest.approx(4.0), "met": False}


def test_the_head_step_references_step_the_controller():
    from head_planner.bench import cold_head_step_us, head_stepper

    step, state = head_stepper("amp-wave-phase", 18)
    assert state is not None and state.n_windows > 1
    step()  # a step from the state 2 s into a run
    cpg_step, cpg_state = head_stepper("cpg-central", 18)
    assert cpg_state is None and cpg_step() is not None
    assert 0 < cold_head_step_us("amp-wave-phase", 18, period=0.001, steps=5) < 1e6
