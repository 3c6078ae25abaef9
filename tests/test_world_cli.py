"""`snake trial` / `snake bench world` arguments: clear errors, non-zero exits, outputs."""
import json
import subprocess
import sys
from pathlib import Path

import pytest

from sim_world.cli import bench_world_main, trial_main

ROOT = Path(__file__).resolve().parents[1]


def test_unknown_controller_is_a_clear_error(capsys):
    assert trial_main(["--controller", "no-such-thing", "--seed", "1"]) == 2
    err = capsys.readouterr().err
    assert "no-such-thing" in err and "amp-wave-phase" in err  # names the valid choices


@pytest.mark.parametrize("argv", [
    ["--seed", "1"],  # no controller
    ["--controller", "serpenoid", "--pegs", "zigzag"],
    ["--controller", "serpenoid", "--board", "cork"],
    ["--controller", "serpenoid", "--duration", "-3"],
    ["--controller", "serpenoid", "--spacing", "0"],
    ["--controller", "serpenoid", "--seed", "one"],
    ["--controller", "serpenoid", "--overrides", "[1, 2]"],
])
def test_bad_arguments_exit_2(argv, capsys):
    with pytest.raises(SystemExit) as exit_info:
        trial_main(argv)
    assert exit_info.value.code == 2
    assert "error" in capsys.readouterr().err


def test_bad_controller_override_is_a_clear_error(capsys):
    assert trial_main(["--controller", "serpenoid", "--overrides", '{"no_such_gain": 1}', "--duration", "1"]) == 2
    assert "no_such_gain" in capsys.readouterr().err


def test_trial_writes_json_and_plot(tmp_path, capsys):
    out, png = tmp_path / "t.json", tmp_path / "t.png"
    assert trial_main(["--controller", "serpenoid", "--seed", "4", "--duration", "2", "--pegs", "hex",
                       "--spacing", "0.2", "--json", str(out), "--plot", str(png)]) == 0
    data = json.loads(out.read_text())
    for key in ("controller", "seed", "cycles_per_meter", "distance_m", "sim_time_s", "wall_time_s",
                "escaped", "jams", "trajectory"):
        assert key in data
    assert data["controller"] == "serpenoid" and data["seed"] == 4 and data["sim_time_s"] == pytest.approx(2.0)
    assert len(data["trajectory"]["x"]) == len(data["trajectory"]["t"]) > 30  # 20 Hz
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "cycles/m" in capsys.readouterr().out


def test_trial_runs_on_a_named_board_with_overrides(tmp_path):
    out = tmp_path / "s.json"
    assert trial_main(["--controller", "serpenoid", "--seed", "2", "--duration", "1", "--board", "slick",
                       "--json", str(out)]) == 0
    data = json.loads(out.read_text())
    assert data["pegs"]["board"] == "slick" and data["pegs"]["mu_peg"] == 0.02 and data["pegs"]["field_radius"] == 1.5
    assert set(data["loads"]) == {"mean_abs_torque", "p95_abs_torque", "max_abs_torque"}
    assert trial_main(["--controller", "serpenoid", "--seed", "2", "--duration", "1", "--board", "regular",
                       "--spacing", "0.3", "--json", str(out)]) == 0
    data = json.loads(out.read_text())
    assert data["pegs"]["board"] is None and data["pegs"]["kind"] == "hex"  # overridden: a custom board


def test_bench_world_reports_real_time_factor_and_breakdown(capsys):
    assert bench_world_main(["--controller", "serpenoid", "--duration", "1"]) == 0
    out = capsys.readouterr().out
    assert "x real time" in out and "stepSimulation" in out and "controller step" in out


def test_snake_entry_point_dispatches_with_exit_codes():
    run = subprocess.run([sys.executable, "-m", "snake_cli", "trial", "--controller", "nope"],
                         cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert run.returncode == 2 and "unknown controller 'nope'" in run.stderr
