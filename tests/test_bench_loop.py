"""`snake bench loop` and `snake bench scale` in a tiny configuration: the JSON has its fields, sane values.

Real processes over real Zenoh (loopback, named endpoints), 4 modules, about
1 s measured per run; the bench stops every process group it started.
"""
from __future__ import annotations

import json

import pytest

from systemrun import finish, processes_with, start

pytestmark = pytest.mark.timeout(120)


def _bench(tmp_path, *argv, timeout=90.0) -> dict:
    out = tmp_path / "bench.json"
    proc = start("bench", *argv, "--json", str(out), "--log-dir", str(tmp_path / "logs"))
    code, stdout, err = finish(proc, timeout)
    assert code == 0, f"exit {code}\n{err[-3000:]}"
    assert "| loop |" in stdout  # the Markdown table
    assert processes_with(str(tmp_path)) == []  # every process group stopped
    return json.loads(out.read_text())


def _check_run(r: dict, kind: str, modules: int, rate: float) -> None:
    assert (r["kind"], r["modules"], r["rate_hz"]) == (kind, modules, rate)
    assert r["died_during_run"] == []
    assert len(r["load_before"]) == 3 and len(r["load_after"]) == 3
    period_ms = 1e3 / rate
    fi = r["fanin"]
    # about one broadcast per period over the window (a loaded machine skips some)
    assert 0.3 * r["seconds"] * rate <= fi["broadcasts"] <= 1.2 * r["seconds"] * rate + 2
    assert fi["ms"]["n"] > 0 and 0 < fi["ms"]["p50"] <= fi["ms"]["p99"] <= fi["ms"]["max"] < 1000
    assert 0.0 <= fi["missed_share"] <= 1.0
    assert fi["ms"]["p50"] < 3 * period_ms  # fan-in completes within a few periods
    ec = r["encoder_to_command"]
    assert ec["commands"] >= len(range(0, modules, 2)) * 0.3 * r["seconds"] * rate  # the active modules
    assert 0 < ec["ms"]["p50"] <= ec["ms"]["p99"] <= ec["ms"]["max"] and 0.0 <= ec["missed_share"] <= 1.0
    assert 0 < r["cpu_share"]["module_mean"] < 1.0 and 0 < r["cpu_share"]["head"] < 1.0
    assert 10 < r["rss_mb"]["module_max"] < 500 and r["rss_mb"]["module_mean"] <= r["rss_mb"]["module_max"]
    assert 0.0 <= r["machine_busy_share"] <= 1.0


def test_bench_loop_tiny(tmp_path):
    d = _bench(tmp_path, "loop", "--modules", "4", "--rates", "100", "--seconds", "1", "--warmup", "0.5")
    assert d["bench"] == "loop" and [r["kind"] for r in d["runs"]] == ["ours", "plain"]
    for r in d["runs"]:
        _check_run(r, r["kind"], 4, 100.0)
    ours = d["runs"][0]
    assert ours["head_step_us"]["n"] > 0 and 0 < ours["head_step_us"]["p50"] < 50_000
    assert set(ours["skipped_ticks"]) == {"head", "world", "module"}
    (q,) = d["ratios"]
    plain = d["runs"][1]
    assert q["fanin_p99"] == pytest.approx(ours["fanin"]["ms"]["p99"] / plain["fanin"]["ms"]["p99"], rel=1e-2)
    assert q["module_cpu"] == pytest.approx(ours["cpu_share"]["module_mean"] / plain["cpu_share"]["module_mean"],
                                            rel=1e-2)
    assert q["missed_over_plain"] == pytest.approx(
        ours["fanin"]["missed_share"] - plain["fanin"]["missed_share"], abs=1e-5)
    # the head's step against the controller bench of the same run, in wall and CPU time
    assert ours["head_step_bench_us"] > 0 and 0 < ours["head_step_cpu_us"]["p50"] < 50_000
    assert ours["head_step_cold_bench_us"] > 0
    ratio = d["targets"]["head_step_ratio_4x100hz"]["value"]
    assert ratio == pytest.approx(ours["head_step_us"]["p50"] / ours["head_step_bench_us"], rel=1e-2)
    assert {"rss_le_40mb_4x100hz", "fanin_p99_ratio_4x100hz", "module_cpu_ratio_4x100hz",
            "missed_over_plain_4x100hz"} <= set(d["targets"])
    assert "fan-in p99" in d["markdown"] and "controller bench" in d["markdown"]


def test_bench_scale_tiny(tmp_path):
    d = _bench(tmp_path, "scale", "--modules", "4", "--rate", "100", "--seconds", "1", "--warmup", "0.5",
               "--lockstep-modules", "4", "--lockstep-duration", "0.5")
    assert d["bench"] == "scale"
    (r,) = d["runs"]
    _check_run(r, "ours", 4, 100.0)
    ls = d["lockstep"]
    assert ls["sim_s"] == pytest.approx(0.5, abs=0.01) and ls["same_result"] is True
    assert ls["distributed"]["realtime_factor"] > 0 and ls["in_process"]["realtime_factor"] > 0
    assert ls["distributed_over_in_process"] == pytest.approx(
        ls["distributed"]["realtime_factor"] / ls["in_process"]["realtime_factor"], rel=1e-2)
    assert d["targets"]["lockstep_wall_ratio"]["value"] == pytest.approx(1 / ls["distributed_over_in_process"],
                                                                         rel=1e-2)
