"""`snake bench fig6` statistics and output, on synthetic trial rows (no physics)."""
import io
import math

import numpy as np
import pytest

from sim_world.bench.fig6 import (Job, Progress, board_config, bootstrap_mean_ci, fig6_main, least_successes,
                                  markdown_table, paired_ratio_ci, standard_error, summarize, targets,
                                  targets_table, wilson_interval)


def _row(controller, seed, cpm, escaped=True, jams=0, unstable=False, loads=None, excursions=None):
    return {"controller": controller, "seed": seed, "cycles_per_meter": cpm, "escaped": escaped, "jams": jams,
            "unstable": unstable, "distance_m": 1.0, "sim_time_s": 10.0, "loads": loads, "excursions": excursions}


def _board(means: dict, n: int = 30, spread: dict | None = None, escapes: dict | None = None, seed: int = 3):
    """Synthetic trials: per controller, n seeds of cycles per metre around a mean."""
    rng = np.random.default_rng(seed)
    rows = []
    for name, mean in means.items():
        sd = (spread or {}).get(name, 0.1 * mean)
        escaped = (escapes or {}).get(name, n)
        for i in range(n):
            rows.append(_row(name, 10_000 + i, float(abs(mean + sd * rng.standard_normal())), i < escaped))
    return rows


def test_bootstrap_interval_brackets_the_mean_and_is_seeded():
    x = np.random.default_rng(1).normal(5.0, 1.0, 40)
    lo, hi = bootstrap_mean_ci(x)
    assert lo < x.mean() < hi
    half = 1.96 * standard_error(x)  # the normal interval, roughly
    assert hi - lo == pytest.approx(2 * half, rel=0.15)
    assert bootstrap_mean_ci(x) == (lo, hi)
    assert bootstrap_mean_ci(x, seed=5) != (lo, hi)


def test_bootstrap_of_constant_values_is_a_point():
    assert bootstrap_mean_ci([2.0, 2.0, 2.0]) == (2.0, 2.0)


def test_paired_ratio_uses_the_pairs():
    base = np.random.default_rng(2).uniform(5, 50, 30)  # seeds differ a lot
    ratio, lo, hi = paired_ratio_ci(0.5 * base * (1 + 0.01 * np.random.default_rng(4).standard_normal(30)), base)
    assert ratio == pytest.approx(0.5, rel=0.01)
    assert 0.49 < lo < 0.5 < hi < 0.51  # the pairing removes the seed-to-seed spread
    with pytest.raises(ValueError):
        paired_ratio_ci([1.0, 2.0], [1.0])


def test_wilson_interval():
    lo, hi = wilson_interval(15, 30)
    assert lo == pytest.approx(0.3315, abs=1e-3) and hi == pytest.approx(0.6685, abs=1e-3)
    assert wilson_interval(30, 30)[1] == 1.0
    assert wilson_interval(30, 30)[0] == pytest.approx(30 / (30 + 1.959964**2))
    assert least_successes(30, 0.90) is None  # 30/30 gives 0.886 at 95 %
    k = least_successes(30, 0.30)
    assert wilson_interval(k, 30)[0] >= 0.30 > wilson_interval(k - 1, 30)[0]


def test_summary_fields():
    rows = [_row("amp", 10_000 + i, 10.0 + i, escaped=i < 3, jams=i % 2, unstable=i == 0,
                 loads={"mean_abs_torque": 0.1, "p95_abs_torque": 0.5 + i, "max_abs_torque": 1.0 + i},
                 excursions={"amplitude_min": 0.5 - 0.1 * i, "amplitude_max": 1.0, "omega_s_min": 8.0,
                             "omega_s_max": 9.0 + i, "phase_deviation_max": 0.1 * i}) for i in range(4)]
    rows += [_row("serpenoid", 10_000 + i, 20.0) for i in range(4)]
    amp, serp = summarize(rows, ["amp", "serpenoid"], floor=2.0)
    assert amp["mean_cycles_per_meter"] == 11.5 and amp["median_cycles_per_meter"] == 11.5
    assert amp["escaped"] == 3 and amp["escape_rate"] == 0.75 and amp["jams"] == 2 and amp["unstable"] == 1
    assert amp["sem_cycles_per_meter"] == pytest.approx(np.std([10, 11, 12, 13], ddof=1) / 2)
    assert amp["loads"] == {"mean_p95_abs_torque": 2.0, "mean_max_abs_torque": 2.5, "max_abs_torque": 4.0}
    assert amp["excursions"]["amplitude_min"] == pytest.approx(0.2)
    assert amp["excursions"]["omega_s_max"] == 12.0 and amp["excursions"]["phase_deviation_max"] == pytest.approx(0.3)
    assert serp["loads"] is None and serp["excursions"] is None
    assert serp["ci95_cycles_per_meter"] == [20.0, 20.0] and serp["ratio_to_slip_free"] == 10.0
    table = markdown_table([amp, serp], 2.0, list(range(10_000, 10_004)))
    assert "| amp | 11.50 [" in table and "| serpenoid |" in table and "0.20..1.00" in table


GOOD = {"cpg-central": 30.0, "cpg-decentral": 40.0, "serpenoid": 50.0, "amp": 20.0, "amp-wave": 15.0,
        "amp-wave-phase": 10.0, "central": 20.0, "decentral": 25.0}


def _by_id(found):
    return {t["id"]: t for t in found}


def test_targets_hold_on_a_board_that_meets_them():
    rows = _board(GOOD, spread={"amp-wave-phase": 0.5, "serpenoid": 10.0, "cpg-central": 6.0},
                  escapes={"serpenoid": 12})
    found = _by_id(targets(rows))
    assert all(found[k]["holds"] for k in "abcdefg"), targets_table(list(found.values()))
    b = found["b"]["checks"][0]
    assert b["holds_at_95"] is False and b["needs"] is None  # 30/30 cannot clear 90 % at 95 % with 30 trials
    assert "cpg-central" in found["d"]["claim"]  # the better CPG is the lower mean
    c = found["c"]["checks"][0]
    assert c["estimate"] == pytest.approx(0.2, rel=0.05) and c["ci95"][1] < 0.6


def test_targets_fail_where_the_board_misses_them():
    means = dict(GOOD, **{"amp-wave-phase": 28.0, "amp-wave": 10.0})
    found = _by_id(targets(_board(means, escapes={"serpenoid": 29, "amp-wave-phase": 20})))
    for key in "abcdfg":
        assert found[key]["holds"] is False, key


def test_a_ratio_target_needs_its_interval_below_the_threshold():
    # a mean ratio of 0.55 with seeds so noisy that the interval straddles 0.6: not held
    rng = np.random.default_rng(7)
    rows = [_row("serpenoid", s, float(rng.uniform(1, 100))) for s in range(10_000, 10_010)]
    rows += [_row("amp-wave-phase", s, float(rng.uniform(1, 100)) * 0.55) for s in range(10_000, 10_010)]
    c = _by_id(targets(rows))["c"]
    lo, hi = c["checks"][0]["ci95"]
    assert lo < 0.6 < hi and c["holds"] is False


def test_targets_without_their_controllers_are_not_applicable():
    found = _by_id(targets(_board({"serpenoid": 50.0, "amp-wave-phase": 10.0}, n=5)))
    assert found["c"]["holds"] is not None
    assert found["d"]["holds"] is None and found["g"]["holds"] is None and found["f"]["holds"] is None
    assert "n/a" in targets_table(list(found.values()))


def test_progress_without_a_terminal_prints_plain_lines():
    now = [0.0]
    stream = io.StringIO()
    bar = Progress(100, stream=stream, clock=lambda: now[0])
    for done in range(1, 101):
        now[0] += 0.1
        bar.update(done, "amp 10000")
    out = stream.getvalue()
    assert "\r" not in out and "\x1b" not in out
    lines = out.splitlines()
    assert len(lines) == 10 and lines[-1].startswith("100/100 trials (100 %)")


def test_progress_without_a_terminal_reports_every_30_seconds():
    now = [0.0]
    stream = io.StringIO()
    bar = Progress(1000, stream=stream, clock=lambda: now[0])
    for done in range(1, 6):
        now[0] += 31.0
        bar.update(done)
    assert len(stream.getvalue().splitlines()) == 5


def test_progress_on_a_terminal_redraws_in_place():
    class Tty(io.StringIO):
        def isatty(self):
            return True

    stream = Tty()
    bar = Progress(3, stream=stream)
    for done in range(1, 4):
        bar.update(done)
    assert stream.getvalue().count("\r") == 3 and stream.getvalue().endswith("\n")


def test_board_config_takes_the_board():
    from sim_world.boards import board

    slick = board("slick")
    config = board_config(*Job("amp", 10_001, 5.0, "slick", {"kind": "hex", "spacing": 0.3}))
    assert config.world == slick.world and config.pegs.kind == "hex" and config.pegs.spacing == 0.3
    assert config.pegs.field_radius == slick.pegs.field_radius and config.seed == 10_001


@pytest.mark.parametrize("argv", [["--trials", "0"], ["--controller", "nope"], ["--board", "nope"]])
def test_bad_arguments_exit_2(argv):
    with pytest.raises(SystemExit) as info:
        fig6_main(argv)
    assert info.value.code == 2


def test_nan_free_table_for_one_trial():
    rows = summarize([_row("amp", 10_000, 3.0)], ["amp"], 1.0)
    assert math.isnan(rows[0]["sem_cycles_per_meter"])
    assert "| amp | 3.00 [3.00, 3.00] | – |" in markdown_table(rows, 1.0, [10_000])


def test_a_board_variant_is_set_field_by_field_and_bad_settings_are_refused():
    from sim_world.bench.fig6 import board_config, parse_settings

    settings = parse_settings(["pegs.spacing=0.2", "world.mu_peg=0.1", "pegs.kind=hex", "robot.k_spring=10",
                               "robot.encoder_noise=0"])
    assert settings == {"pegs": {"spacing": 0.2, "kind": "hex"}, "world": {"mu_peg": 0.1},
                        "robot": {"k_spring": 10.0, "encoder_noise": 0.0}}
    config = board_config("serpenoid", 1, 5.0, "paper", **settings)
    assert config.pegs.spacing == 0.2 and config.world.mu_peg == 0.1 and config.pegs.kind == "hex"
    assert config.robot.k_spring == 10.0 and config.robot.peak_torque == 7.0
    for bad in ("pegs.spacingg=0.2", "world.mu_peg=abc", "gravity=1", "pegs.spacing", "world.mu_peg=nan",
                "robot.peak_torque=0", "robot.k_spring=-1", "robot.n_modules=1.5", "robot.spring_damping=-0.1"):
        with pytest.raises(ValueError, match="--set"):
            parse_settings([bad])


def test_overrides_name_a_controller_and_are_checked_as_it_takes_them():
    from sim_world.bench.fig6 import parse_overrides

    assert parse_overrides(['amp-wave-phase={"steepness": 30}']) == {"amp-wave-phase": {"steepness": 30}}
    assert parse_overrides(None) == {}
    for bad in ('amp-wave-phase', 'amp-wave-phase={"steepness": 30', 'nosuch={}', 'amp={"nosuch": 1}',
                'amp={"steepness": "x"}'):
        with pytest.raises(ValueError):
            parse_overrides([bad])
    with pytest.raises(ValueError, match="twice"):
        parse_overrides(['amp={}', 'amp={}'])
