"""`snake bench compliance`: the scaled gains and the table, on synthetic trial rows (no physics)."""
import pytest

from head_planner.controller import controller_params
from head_planner.core.admittance import Admittance
from sim_world.bench.compliance import arm_label, dose_table, main, scaled_gains
from sim_world.bench.fig6 import summarize


def test_scaling_keeps_each_free_admittances_frequency_and_damping_ratio():
    base = controller_params("amp-wave-phase")
    scaled = controller_params("amp-wave-phase", scaled_gains("amp-wave-phase", 4.0))
    for name in ("amplitude", "omega_s", "phase"):
        a, b = getattr(base, f"{name}_gains"), getattr(scaled, f"{name}_gains")
        assert b.stiffness == pytest.approx(4 * a.stiffness)
        assert b.stiffness / b.mass == pytest.approx(a.stiffness / a.mass)  # ωn²
        assert b.damping**2 / (b.stiffness * b.mass) == pytest.approx(a.damping**2 / (a.stiffness * a.mass))  # 4ζ²
    assert scaled.offset_gains == base.offset_gains == Admittance(**vars(base.offset_gains))  # not compliant: untouched


def test_only_the_compliant_parameters_are_scaled():
    assert set(scaled_gains("amp", 2.0)) == {"amplitude_gains"}


@pytest.mark.parametrize("controller, scale", [("serpenoid", 1.0), ("cpg-central", 1.0), ("amp", 0.0),
                                               ("amp", float("nan")), ("nope", 1.0)])
def test_what_cannot_be_scaled_is_a_value_error(controller, scale):
    with pytest.raises(ValueError):
        scaled_gains(controller, scale)


@pytest.mark.parametrize("argv", [["--controller", "serpenoid"], ["--scales", "-1"], ["--trials", "0"],
                                  ["--seeds", "-3"], ["--scales", "2", "2"]])
def test_bad_arguments_exit_2(argv):
    with pytest.raises(SystemExit) as info:
        main(argv)
    assert info.value.code == 2


def _row(controller, seed, cpm, escaped):
    return {"controller": controller, "seed": seed, "cycles_per_meter": cpm, "escaped": escaped, "jams": 0,
            "unstable": False, "distance_m": 1.0, "sim_time_s": 10.0, "loads": None, "excursions": None}


def test_the_table_pairs_each_scale_with_the_open_loop():
    arms = {"serpenoid": None, arm_label("amp", 2.0): 2.0}
    results = [_row("serpenoid", s, 4.0, s % 2 == 0) for s in range(10)] + \
              [_row("amp K×2", s, 2.0, True) for s in range(10)]
    table = dose_table(summarize(results, list(arms), 1.5), results, arms)
    assert "| serpenoid | 5/10 [24, 76 %] |  | 4.00 [4.00, 4.00] | 4.00 | 1 |" in table
    assert "| amp K×2 | 10/10 [72, 100 %] | 5 / 0 | 2.00 [2.00, 2.00] | 2.00 | 0.50 [0.50, 0.50] |" in table


def test_the_scales_apply_to_a_base_set_of_gains():
    base = {"phase_gains": {"mass": 1.0, "damping": 2.0, "stiffness": 3.0}, "steepness": 30.0}
    scaled = scaled_gains("amp-wave-phase", 2.0, base)
    assert scaled["phase_gains"] == {"mass": 2.0, "damping": 4.0, "stiffness": 6.0} and scaled["steepness"] == 30.0
    assert scaled["amplitude_gains"] == scaled_gains("amp-wave-phase", 2.0)["amplitude_gains"]
