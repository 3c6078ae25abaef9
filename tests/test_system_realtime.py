"""Realtime: every process on its own wall clock; the best controller's distributed gait escapes the pegs.

At 200 Hz the 20 processes saturate this 2-core machine (README, "Benchmarks of the
distributed loop"), so the run is at 100 Hz. A realtime run is not deterministic: in
session 2, 7 of 10 runs of seeds 3 and 6 escaped (1.7-4.0 cycles/m in 5-14 s of sim time),
two jammed (31-45 cycles/m at 30 s) and one, before the world kept wall time, ended as
unstable. So the gait gets up to three runs (seeds 6, 3, then 6 again: a realtime run of one
seed is not a replay of the last), and one must escape. Two runs were not enough once in CI
(session 4: seed 6 unstable at 1.85 s, seed 3 jammed with the world 688 ticks behind).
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
    # (Judged on that run only: in session 9's CI a try that blew up 0.71 s into a loaded start had
    # seen 12 modules fresh, and the check ended the test before its third try.)
    rec = result["launch"]
    assert rec["modules_fresh_max"] == 18
    assert rec["loop_rate_hz_median"] > 20.0, rec
    assert "ok" in rec["statuses_seen"]
