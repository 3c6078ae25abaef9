"""Peg fields: minimum gap, lattices, clearing around the initial pose, determinism."""
import dataclasses

import numpy as np
import pytest

from sim_world.geometry import place_body
from sim_world.params import RobotParams
from sim_world.pegs import PegParams, distance_to_polyline, make_field

R = RobotParams()


def _axis(heading=0.3):
    joints = np.zeros(R.n_modules)
    joints[::2] = np.pi / 4 * np.sin(3 * np.pi * (np.arange(0, 18, 2) + 0.5) / 18)
    return place_body(R, (0.02, -0.01), heading, joints)[1]


def _nearest(points):
    d = np.linalg.norm(points[:, None] - points[None], axis=2)
    np.fill_diagonal(d, np.inf)
    return d.min(axis=1)


def test_irregular_field_keeps_min_distance_density_and_boundary():
    params = PegParams()
    pegs = make_field(params, 7, (0, 0), _axis(), R.diameter / 2)
    assert _nearest(pegs).min() >= params.min_distance
    assert params.min_distance - 2 * params.radius > R.diameter  # the gap is wider than the body
    assert np.hypot(*pegs.T).max() <= params.field_radius
    target = np.pi * params.field_radius**2 / params.spacing**2
    assert 0.85 * target < len(pegs) <= target


def test_pegs_cleared_only_around_the_initial_pose():
    params = PegParams()
    axis = _axis()
    pegs = make_field(params, 3, (0, 0), axis, R.diameter / 2)
    keep_out = R.diameter / 2 + params.radius + params.clearance
    d = distance_to_polyline(pegs, axis)
    assert d.min() >= keep_out
    assert np.sum(d < keep_out + 0.1) >= 5  # pegs lie along the body from the start


def test_fields_are_deterministic_per_seed():
    a = make_field(PegParams(), 11, (0, 0), _axis(), R.diameter / 2)
    b = make_field(PegParams(), 11, (0, 0), _axis(), R.diameter / 2)
    c = make_field(PegParams(), 12, (0, 0), _axis(), R.diameter / 2)
    np.testing.assert_array_equal(a, b)
    assert a.shape != c.shape or not np.array_equal(a, c)


@pytest.mark.parametrize("kind,neighbours", [("square", 4), ("hex", 6)])
def test_lattices_have_the_given_spacing(kind, neighbours):
    params = PegParams(kind=kind, spacing=0.2, clearance=0.0)
    far_axis = np.array([[10.0, 10.0], [10.5, 10.0]])  # nothing to clear
    pegs = make_field(params, 1, (0, 0), far_axis, R.diameter / 2)
    np.testing.assert_allclose(np.median(_nearest(pegs)), 0.2, rtol=1e-9)
    d = np.linalg.norm(pegs[:, None] - pegs[None], axis=2)
    inner = np.hypot(*pegs.T) < params.field_radius - 0.3
    assert np.all(np.sum(np.abs(d[inner] - 0.2) < 1e-9, axis=1) == neighbours)


def test_bad_fields_raise():
    with pytest.raises(ValueError, match="unknown peg kind"):
        make_field(PegParams(kind="zigzag"), 0, (0, 0), _axis(), R.diameter / 2)
    with pytest.raises(ValueError, match="wider than the body"):
        make_field(dataclasses.replace(PegParams(), min_distance=0.085), 0, (0, 0), _axis(), R.diameter / 2)
    assert make_field(PegParams(kind="none"), 0, (0, 0), _axis(), R.diameter / 2).shape == (0, 2)


@pytest.mark.parametrize("kind", ["irregular", "hex", "square"])
def test_the_fit_placement_puts_the_body_between_unchanged_pegs(kind):
    from sim_world.pegs import peg_field
    from sim_world.trial import TrialConfig, initial_conditions, initial_joint_angles

    for seed in (0, 10000, 10003):
        config = TrialConfig(seed=seed, pegs=PegParams(kind=kind))
        init = initial_conditions(config)
        assert np.hypot(*init.center) <= config.position_jitter
        axis = place_body(R, init.center, init.heading, initial_joint_angles(config, init))[1]
        field = peg_field(config.pegs, seed, (0, 0), R.diameter / 2)
        built = make_field(config.pegs, seed, (0, 0), axis, R.diameter / 2)
        np.testing.assert_array_equal(built, field)  # no peg removed for the robot
        gap = distance_to_polyline(field, axis).min() - R.diameter / 2 - config.pegs.radius
        assert config.pegs.clearance <= gap < 0.15  # clear of every peg, and among them


def test_the_clear_placement_keeps_the_first_draw_and_removes_pegs():
    from sim_world.trial import TrialConfig, initial_conditions

    fit = TrialConfig(seed=2)
    clear = TrialConfig(seed=2, pegs=PegParams(placement="clear", clearance=0.03))
    assert initial_conditions(fit) != initial_conditions(clear)  # seed 2's first draw touches pegs
    assert initial_conditions(clear) == initial_conditions(dataclasses.replace(clear, pegs=PegParams(kind="none")))


def test_a_field_without_room_for_the_body_is_a_clear_error():
    from sim_world import trial

    crowded = trial.TrialConfig(seed=1, pegs=PegParams(kind="square", spacing=0.09))
    with pytest.raises(ValueError, match="no start pose among the square pegs"):
        trial.initial_conditions(crowded, max_draws=200)
    with pytest.raises(ValueError, match="unknown placement"):
        trial.initial_conditions(trial.TrialConfig(pegs=PegParams(placement="tossed")))
