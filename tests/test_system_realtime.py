"""Realtime: every process on its own wall clock; the best controller's distributed gait escapes the pegs.

At 200 Hz the 20 processes saturate this 2-core machine (docs/benchmarks.md, "Where the
time goes"), so the run is at 100 Hz. A realtime run is not deterministic: most runs of
seeds 3 and 6 escape, and a run on a loaded machine can jam or blow up. So the gait gets
up to three runs (seeds 6, 3, then 6 again: a realtime run of one seed is not a replay of
the last), and one must escape.
"""
from systemrun import launch


def realtime_run(tmp_path, seed: int) -> dict:
    result = launch(tmp_path / f"seed{seed}", "--mode", "realtime", "--rate", "100", "--controller",
                    "amp-wave-phase", "--seed", str(seed), "--duration", "30", "--robot", f"realtime{seed}")
    print(f"realtime run, seed {seed}:", {k: result.get(k) for k in ("escaped", "cycles_per_meter", "sim_time_s",
                                                                     "unstable")},
          "world missed ticks", result["distributed"].get("missed_ticks"),
          "stalls", result["distributed"].get("stalls"), "longest", result["distributed"].get("longest_stall_s"))
    assert result["distributed"]["mode"] == "realtime"
    assert (result["distributed"]["stalls"] > 0) == (result["distributed"]["longest_stall_s"] > 0.05)
    assert result["distributed"]["max_abs_command"] <= 1.57  # every run, the failed ones too
    return result


def test_realtime_run_of_the_best_controller_escapes(tmp_path):
    for attempt, seed in enumerate((6, 3, 6)):
        result = realtime_run(tmp_path / f"try{attempt}", seed)
        if result["escaped"]:
            break
    assert result["escaped"] and not result["unstable"], result["sim_time_s"]
    assert result["cycles_per_meter"] < 4 * 1.531  # within 4x the slip-free floor
    # the escaping run was a whole robot: every module fresh at once, the loops at rate, the gait on.
    # (Judged on that run only: a try that blows up early in a loaded start may not have seen every
    # module fresh, and checking it would end the test before its next try.)
    rec = result["launch"]
    assert rec["modules_fresh_max"] == 18
    assert rec["loop_rate_hz_median"] > 20.0, rec
    assert "ok" in rec["statuses_seen"]
