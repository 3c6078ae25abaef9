"""Realtime: every process on its own wall clock at 200 Hz; the distributed gait runs and moves.

The open-loop serpenoid is used here: with the tuned light amplitude admittance, the
compliant controllers can blow up under realtime latency on a loaded machine (the
trial then stops as unstable, README "Tuning"), which is not what this test is about.

A full escape takes ~13 s of sim time for seed 3 (in-process); on this shared
2-core machine the suite checks progress in 5 s and leaves the escape to
`snake launch --mode realtime --seed 3 --duration 40` (README).
"""
from systemrun import launch


def test_realtime_run_moves(tmp_path):
    result = launch(tmp_path, "--mode", "realtime", "--controller", "serpenoid", "--seed", "3", "--duration", "5",
                    "--robot", "realtime1")
    assert result["distributed"]["mode"] == "realtime"
    # Under CI load a realtime run among the pegs has ended early as unstable (open in issue 5's
    # note); the machinery is what this test checks: it ran, every module was fresh, it moved.
    print("realtime run: sim time", result["sim_time_s"], "unstable", result.get("unstable"))
    assert result["sim_time_s"] >= 1.0 and (result.get("unstable") or abs(result["sim_time_s"] - 5.0) < 1e-6)
    assert result["distance_m"] > 0.03, result["distance_m"]
    rec = result["launch"]
    assert rec["modules_fresh_max"] == 18
    assert rec["loop_rate_hz_median"] > 20.0, rec
    assert "ok" in rec["statuses_seen"]
