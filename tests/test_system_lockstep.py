"""Lockstep through real processes equals the in-process trial, bit for bit.

18 module processes, a head and a world over Zenoh on loopback: the same
cycles per metre (to 1e-9) and the same trajectory as `run_trial` for two
seeds; and a CPG run on a 6-module robot, which exercises the neighbour
exchange (Jacobi: tick k uses the neighbours' phases of tick k-1).
"""
import numpy as np
import pytest

from sim_world.params import RobotParams
from sim_world.trial import TrialConfig, run_trial
from systemrun import launch

DURATION = 2.5  # s of simulated time: enough for the compliant parameters to move off nominal


def assert_same(result: dict, expected) -> None:
    assert abs(result["cycles_per_meter"] - expected.cycles_per_meter) <= 1e-9
    assert result["sim_time_s"] == expected.sim_time_s
    traj = expected.to_json()["trajectory"]
    np.testing.assert_array_equal(result["trajectory"]["x"], traj["x"])
    np.testing.assert_array_equal(result["trajectory"]["y"], traj["y"])
    assert result["distributed"]["rejected"] == {}


@pytest.mark.parametrize("seed", [1, 2])
def test_18_module_processes_give_the_in_process_result(seed, tmp_path):
    expected = run_trial(TrialConfig(controller="amp-wave-phase", seed=seed, duration=DURATION))
    result = launch(tmp_path, "--seed", str(seed), "--duration", str(DURATION), "--robot", f"lockstep{seed}")
    assert_same(result, expected)
    assert result["distance_m"] > 0.02  # it moved, so equal trajectories mean something
    assert result["launch"]["modules_fresh_max"] == 18


def test_cpg_neighbour_exchange_gives_the_in_process_result(tmp_path):
    expected = run_trial(TrialConfig(controller="cpg-decentral", seed=4, duration=1.5,
                                     robot=RobotParams(n_modules=6)))
    result = launch(tmp_path, "--controller", "cpg-decentral", "--seed", "4", "--duration", "1.5",
                    "--modules", "6", "--robot", "lockstepcpg")
    assert_same(result, expected)
