"""`snake bench tune`: search space, seeds rule, the study's storage and one tiny study."""
import json
import math

import pytest

from head_planner.controller import controller_params
from sim_world.bench.tune import (K_SPRING, LOOP_SHARE, SHAPE_RANGES, gains, main, overrides_from_params,
                            search_space, sqlite_parent, tuning_seeds)


def _names(controller):
    return {d.name for d in search_space(controller)}


def test_search_space_per_controller():
    assert _names("amp") == {"amplitude_K", "amplitude_wn", "amplitude_zeta", "steepness"}
    assert _names("amp-wave") == _names("amp") | {"omega_s_K", "omega_s_wn", "omega_s_zeta"}
    assert _names("amp-wave-phase") == _names("amp-wave") | {"phase_K", "phase_wn", "phase_zeta"}
    assert _names("central") == _names("decentral") == _names("amp-wave-phase") - {"steepness"}
    assert _names("gaussian-amp") == {"amplitude_K", "amplitude_wn", "amplitude_zeta"}
    cpg = {"coupling", "offset_feedback_gain", "amplitude_feedback_gain", "offset_K", "offset_wn", "offset_zeta"}
    assert _names("cpg-central") == _names("cpg-decentral") == cpg
    assert search_space("serpenoid") == []


def test_phase_is_drawn_by_its_free_admittance():
    (_, (w_lo, w_hi), (z_lo, z_hi)) = SHAPE_RANGES["phase"]
    assert 1.4 <= w_lo and w_hi <= 4.1 and 0.6 <= z_lo and z_hi <= 1.2
    for k, wn, zeta in [(0.1, w_lo, z_lo), (10.0, w_hi, z_hi), (1.0, 2.0, 0.9)]:
        g = overrides_from_params({"phase_K": k, "phase_wn": wn, "phase_zeta": zeta})["phase_gains"]
        assert math.sqrt(g["stiffness"] / g["mass"]) == pytest.approx(wn)
        assert g["damping"] / (2 * math.sqrt(g["stiffness"] * g["mass"])) == pytest.approx(zeta)
        assert 4 / (zeta * wn) < 5.0  # settles after a push within a few seconds (2 % time)


def test_amplitude_gains_close_the_loop_with_the_spring():
    g = overrides_from_params({"amplitude_K": 3.0, "amplitude_wn": 6.0, "amplitude_zeta": 1.0})["amplitude_gains"]
    loaded = 3.0 + K_SPRING * LOOP_SHARE["amplitude"]
    assert math.sqrt(loaded / g["mass"]) == pytest.approx(6.0)
    assert g["damping"] == pytest.approx(2 * math.sqrt(loaded * g["mass"]))
    assert gains(3.0, 6.0, 1.0, LOOP_SHARE["amplitude"]) == g


def test_overrides_build_valid_params_for_every_corner():
    for controller in ("amp-wave-phase", "cpg-central", "gaussian-amp", "decentral"):
        space = search_space(controller)
        for corner in ("low", "high"):
            params = {d.name: getattr(d, corner) for d in space}
            overrides = overrides_from_params(params, {"amplitude_bounds": [0.0, 1.5]} if controller == "amp" else None)
            built = controller_params(controller, json.loads(json.dumps(overrides)))  # JSON round trip
            for name, value in params.items():
                if name in ("steepness", "coupling", "offset_feedback_gain", "amplitude_feedback_gain"):
                    assert getattr(built, name) == value


def test_base_overrides_are_kept():
    out = overrides_from_params({"steepness": 30.0}, {"steepness": 50.0, "gaussian_width": 0.4})
    assert out == {"steepness": 30.0, "gaussian_width": 0.4}


def test_tuning_seeds_stay_below_evaluation():
    assert tuning_seeds(0, 40) == list(range(40))
    assert tuning_seeds(9960, 40)[-1] == 9999
    for first, count in [(9961, 40), (10_000, 1), (-1, 5), (0, 0)]:
        with pytest.raises(ValueError):
            tuning_seeds(first, count)


def test_evaluation_seeds_are_refused_in_one_line(capsys, tmp_path):
    assert main(["--controller", "amp", "--seeds", "9990", "--trials", "20",
                 "--storage", f"sqlite:///{tmp_path}/x.db"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "10000" in err and "evaluation" in err
    assert not (tmp_path / "x.db").exists()


def test_a_controller_without_gains_is_refused(capsys):
    assert main(["--controller", "serpenoid"]) == 2
    assert "no gains" in capsys.readouterr().err


def test_sqlite_parent():
    assert str(sqlite_parent("sqlite:///out/tune/amp.db")) == "out/tune"
    assert str(sqlite_parent("sqlite:////abs/x.db")) == "/abs"
    assert sqlite_parent("postgresql://u@h/db") is None and sqlite_parent("sqlite:///:memory:") is None


def test_show_of_a_missing_study_is_an_error(tmp_path, capsys):
    assert main(["--controller", "amp", "--show", "--storage", f"sqlite:///{tmp_path}/none.db"]) == 2
    assert "no study" in capsys.readouterr().err


def test_tiny_study_end_to_end(tmp_path, capsys):
    """Two Optuna trials of one seed at 2 s: stored in SQLite, resumed to its budget, shown."""
    import optuna

    storage = f"sqlite:///{tmp_path}/tune/amp.db"
    out = tmp_path / "best.json"
    argv = ["--controller", "amp", "--trials", "1", "--duration", "2", "--jobs", "1", "--budget", "2",
            "--storage", storage, "--out", str(out)]
    assert main(argv) == 0
    study = optuna.load_study(study_name="amp-paper", storage=storage)
    assert len(study.trials) == 2 and all(t.state.name == "COMPLETE" for t in study.trials)
    assert study.user_attrs["seeds"] == [0, 1] and study.user_attrs["board"] == "paper"
    best = json.loads(out.read_text())
    assert best["best"][0]["mean_cycles_per_meter"] == study.best_value
    controller_params("amp", best["best_overrides"])
    capsys.readouterr()
    assert main(argv) == 0  # the budget is spent: resumes, runs nothing
    assert len(optuna.load_study(study_name="amp-paper", storage=storage).trials) == 2
    assert "0 of 2 trials to run" in capsys.readouterr().out
    assert main(argv[:2] + ["--show", "--storage", storage, "--out", str(out)]) == 0
    assert f"trial {study.best_trial.number:3d}:" in capsys.readouterr().out
    assert main([*argv, "--duration", "3"]) == 2  # a resumed study must match its seeds, duration, board
    assert "is of" in capsys.readouterr().err


def test_a_bad_gain_set_is_pruned_after_its_warm_up(monkeypatch):
    """The objective reports the running mean per batch; a gain set far above the median stops early."""
    import optuna

    import sim_world.bench.tune as tune

    calls = []

    def fake_run_jobs(jobs, n_workers, pool=None, show_progress=True):
        calls.append(len(jobs))
        bad = len(calls) > 4 * 2  # from the fifth trial on (4 trials of 2 batches before)
        return [{"cycles_per_meter": 100.0 if bad else 10.0 + j.seed, "escaped": not bad} for j in jobs]

    monkeypatch.setattr(tune, "run_jobs", fake_run_jobs)
    space = tune.search_space("amp")
    objective = tune.make_objective("amp", list(range(10)), 2.0, "paper", {}, 5, 1, None, space)
    study = optuna.create_study(sampler=optuna.samplers.TPESampler(seed=1),
                                pruner=optuna.pruners.MedianPruner(n_startup_trials=4, n_warmup_steps=5))
    study.optimize(objective, n_trials=5)
    first, last = study.trials[0], study.trials[-1]
    assert first.state.name == "COMPLETE" and first.value == pytest.approx(14.5)
    assert first.intermediate_values == {5: pytest.approx(12.0)}  # the last batch is the value, not a report
    assert last.state.name == "PRUNED" and last.user_attrs["cycles_per_meter"] == [100.0] * 5
    assert calls == [5] * 9
