"""Peg fields and boards: gaps, lattices, determinism, and putting the body down among the pegs."""
import dataclasses

import numpy as np
import pytest

from sim_world.boards import BOARD_NAMES, board, board_name
from sim_world.geometry import body_core, place_body
from sim_world.params import RobotParams, WorldParams
from sim_world.pegs import PegParams, TOUCH_GAP, distance_to_polyline, irregular_pegs, outer_radius, peg_field, \
    settle_pegs

R = RobotParams()
BODY_R = R.diameter / 2


def _nearest(points):
    d = np.linalg.norm(points[:, None] - points[None], axis=2)
    np.fill_diagonal(d, np.inf)
    return d.min(axis=1)


def test_the_paper_board_has_pinch_points_and_uneven_gaps_at_the_half_wave_scale():
    paper = board("paper")
    assert paper.pegs == PegParams() and paper.world == WorldParams()  # the defaults
    pegs = peg_field(paper.pegs, 7)
    gap = _nearest(pegs) - 2 * paper.pegs.radius
    assert R.diameter < gap.min() < 1.2 * R.diameter  # pinch points the body barely passes
    assert np.percentile(gap, 95) > 0.12 and gap.max() > 0.18  # and wide holes
    assert np.hypot(*pegs.T).max() <= paper.pegs.field_radius
    target = np.pi * paper.pegs.field_radius**2 / paper.pegs.spacing**2
    assert len(pegs) == round(target)  # far below saturation: every dart lands
    assert 0.03 <= paper.world.mu_peg <= 0.3  # friction on the pegs, not near-frictionless ones


def test_the_field_is_big_enough_for_six_nominal_cycles():
    # mid-body starts within 5 cm of the centre; the nominal gait advances 0.3-0.65 m per cycle
    for name in ("paper", "regular"):
        assert board(name).pegs.field_radius >= 6 * 0.5


def test_the_slick_board_is_the_near_saturated_near_frictionless_packing():
    slick = board("slick")
    assert (slick.pegs.min_distance, slick.pegs.spacing, slick.pegs.field_radius) == (0.15, 0.19, 1.5)
    assert slick.world.mu_peg == 0.02
    pegs = peg_field(slick.pegs, 3)
    assert _nearest(pegs).min() >= 0.15 and len(pegs) == round(np.pi * 1.5**2 / 0.19**2)
    saturation = 0.547 / (np.pi * 0.075**2)  # pegs per m^2 when dart throwing jams
    assert 1 / 0.19**2 > 0.85 * saturation


def test_the_regular_board_is_equally_spaced():
    regular = board("regular")
    pegs = peg_field(regular.pegs, 1)
    np.testing.assert_allclose(_nearest(pegs), regular.pegs.spacing, rtol=1e-9)


def test_boards_are_named_back_from_their_parameters_and_unknown_names_raise():
    for name in BOARD_NAMES:
        assert board_name(board(name).pegs, board(name).world) == name
    assert board_name(dataclasses.replace(PegParams(), spacing=0.3), WorldParams()) is None
    with pytest.raises(ValueError, match="unknown board 'cork'.*paper"):
        board("cork")


def test_the_grid_bucketed_dart_throwing_is_plain_dart_throwing():
    params = dataclasses.replace(PegParams(), field_radius=1.0, spacing=0.12, min_distance=0.1)
    rng_a, rng_b = np.random.default_rng(4), np.random.default_rng(4)
    fast = irregular_pegs(params, rng_a)
    target, kept = int(round(np.pi / 0.12**2)), []
    for _ in range(params.max_attempts_per_peg * target):  # the same rule, against every kept peg
        if len(kept) == target:
            break
        r, a = np.sqrt(rng_b.uniform()), rng_b.uniform(0.0, 2.0 * np.pi)
        p = np.array([r * np.cos(a), r * np.sin(a)])
        if not kept or np.min(np.sum((np.array(kept) - p) ** 2, axis=1)) >= 0.1**2:
            kept.append(p)
    np.testing.assert_array_equal(fast, np.array(kept))


def test_fields_are_deterministic_per_seed():
    a, b, c = peg_field(PegParams(), 11), peg_field(PegParams(), 11), peg_field(PegParams(), 12)
    np.testing.assert_array_equal(a, b)
    assert a.shape != c.shape or not np.array_equal(a, c)


@pytest.mark.parametrize("kind,neighbours", [("square", 4), ("hex", 6)])
def test_lattices_have_the_given_spacing(kind, neighbours):
    params = PegParams(kind=kind, spacing=0.2, field_radius=1.5)
    pegs = peg_field(params, 1)
    np.testing.assert_allclose(np.median(_nearest(pegs)), 0.2, rtol=1e-9)
    d = np.linalg.norm(pegs[:, None] - pegs[None], axis=2)
    inner = np.hypot(*pegs.T) < params.field_radius - 0.3
    assert np.all(np.sum(np.abs(d[inner] - 0.2) < 1e-9, axis=1) == neighbours)


def test_bad_fields_raise():
    with pytest.raises(ValueError, match="unknown peg kind"):
        peg_field(PegParams(kind="zigzag"), 0)
    with pytest.raises(ValueError, match="wider than the body"):
        peg_field(dataclasses.replace(PegParams(), min_distance=0.085), 0)
    assert peg_field(PegParams(kind="none"), 0).shape == (0, 2)
    assert outer_radius(np.zeros((0, 2))) == 0.0


def test_settling_pushes_an_overlapping_peg_out_to_touch_and_removes_one_with_no_room():
    core = np.array([[0.3, 0.0], [-0.5, 0.0], [-0.5, -0.09], [0.0, -0.09]])  # a tight U
    touch = BODY_R + 0.02
    pegs = np.array([[-0.2, 0.01],    # overlaps the top arm: pushed out to +y
                     [0.2, 0.0],      # centre on the axis: pushed to the segment's left, -y
                     [-0.2, -0.045],  # between the arms: no room, removed
                     [-0.2, 0.3]])    # clear: untouched
    settled = settle_pegs(pegs, core, BODY_R, 0.02)
    assert len(settled) == 3
    np.testing.assert_allclose(settled[0], [-0.2, touch + TOUCH_GAP], atol=1e-12)
    np.testing.assert_allclose(settled[1], [0.2, -touch - TOUCH_GAP], atol=1e-12)
    np.testing.assert_array_equal(settled[2], pegs[3])
    assert distance_to_polyline(settled, core).min() >= touch


def test_body_core_is_the_axis_with_its_tips_pulled_in_by_the_radius():
    axis = place_body(R, (0.0, 0.0), 0.0, np.zeros(R.n_modules))[1]
    core = body_core(axis, BODY_R)
    np.testing.assert_allclose(core[0], axis[0] - [BODY_R, 0.0], atol=1e-12)
    np.testing.assert_allclose(core[-1], axis[-1] + [BODY_R, 0.0], atol=1e-12)
    np.testing.assert_array_equal(core[1:-1], axis[1:-1])


@pytest.mark.parametrize("name", BOARD_NAMES)
def test_at_the_start_no_peg_overlaps_the_body_and_pegs_may_touch_it(name):
    from sim_world.trial import initial_conditions, start_pegs, trial_config

    touching = moved = 0
    for seed in range(8):
        config = trial_config(seed, board=name)
        init = initial_conditions(config)
        pose, pegs = start_pegs(config, init)
        axis = place_body(R, init.center, init.heading, pose.joints)[1]
        d = distance_to_polyline(pegs, body_core(axis, BODY_R)) - BODY_R - config.pegs.radius
        assert d.min() >= 0.0  # never interpenetrating
        touching += np.count_nonzero(d < 1e-5)
        drawn = peg_field(config.pegs, seed)
        moved += len({tuple(p) for p in drawn} - {tuple(p) for p in pegs})
        assert len(drawn) - len(pegs) <= 3  # few or none removed
    assert touching >= 8 and moved >= touching  # the start is in contact with the pegs
