"""Realtime: every process on its own wall clock; properties that hold on a busy machine.

At 200 Hz the 20 processes saturate this 2-core machine (docs/benchmarks.md, "Where the
time goes"), so the run is at 100 Hz, on the "slick" board (near-frictionless pegs,
sim_world.boards), where the wave makes its way out quickly. A realtime run shares the
CPU with whatever else runs, so the test judges what contention cannot excuse, not how
fast the gait escapes:

- no process crashes (`snake launch` exits 0 only then) and every command the world applied
  stayed within the joint limit, ±1.57 rad;
- the head's broadcasts reach every module: all 18 fresh at once in the launcher's samples,
  every active module reports ``ok`` (it obeyed a fresh broadcast), the loops run at rate;
- the world reports its own stalls consistently (a stall is a tick later than 50 ms);
- the body makes progress: at least ``PROGRESS_M`` from its start within the fixed sim time
  (seed 6, then seed 3 if a loaded start jams it: realtime runs are not replays).

The realtime factor, missed ticks and stalls are printed with the result.
"""
import json

from systemrun import launch

PROGRESS_M = 0.5  # m within DURATION s of sim time; an escape on the slick board is ~1.3 m
DURATION = 30.0


def events(path) -> list[dict]:
    return [json.loads(line.split("EVENT ", 1)[1]) for line in path.read_text(errors="replace").splitlines()
            if "EVENT " in line]


def realtime_run(tmp_path, seed: int) -> dict:
    result = launch(tmp_path, "--mode", "realtime", "--rate", "100", "--controller", "amp-wave-phase",
                    "--board", "slick", "--seed", str(seed), "--duration", str(DURATION), "--robot", f"realtime{seed}")
    d = result["distributed"]
    print(f"realtime run, seed {seed}:", {k: result.get(k) for k in ("escaped", "distance_m", "cycles_per_meter",
                                                                     "sim_time_s", "wall_time_s", "unstable")},
          f"{result['sim_time_s'] / max(result['wall_time_s'], 1e-9):.2f}x real time,",
          "world missed ticks", d.get("missed_ticks"), "stalls", d.get("stalls"), "longest", d.get("longest_stall_s"))
    assert d["mode"] == "realtime"
    assert (d["stalls"] > 0) == (d["longest_stall_s"] > 0.05)
    assert 0.0 < d["max_abs_command"] <= 1.57  # every run, a slow one too
    assert set(d["modes_applied"]) <= {"position", "hold", "limp"} and d["modes_applied"].get("position", 0) > 0
    rec = result["launch"]
    assert rec["modules_fresh_max"] == 18, rec
    assert rec["loop_rate_hz_median"] > 20.0, rec
    assert "ok" in rec["statuses_seen"]
    for m in range(0, 18, 2):  # every active module obeyed a fresh broadcast of the head
        statuses = {e["status"] for e in events(tmp_path / "logs" / f"module{m}.log") if e["event"] == "status"}
        assert "ok" in statuses, (m, statuses)
    return result


def test_realtime_run_is_safe_connected_and_makes_progress_on_a_busy_machine(tmp_path):
    for attempt, seed in enumerate((6, 3)):
        result = realtime_run(tmp_path / f"try{attempt}", seed)
        if result["distance_m"] >= PROGRESS_M and not result["unstable"]:
            break
    assert result["distance_m"] >= PROGRESS_M and not result["unstable"], \
        (result["distance_m"], result["sim_time_s"], result["unstable"])
