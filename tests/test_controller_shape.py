"""Shape function, analytic Jacobian (eq. 8) and activation windows (eq. 11)."""
import math
from dataclasses import replace

import numpy as np
import pytest

from head_planner.controller import controller_params
from head_planner.core.params import ShapeParams
from head_planner.shape import nominal_serpenoid, shape_function, shape_jacobian, edge_phases
from head_planner.shape_state import initial_shape_state, with_phase
from head_planner.windows import activation_windows, windows_on_body

BASES = {"halfwave": "amp-wave-phase", "gaussian": "gaussian-amp", "global": "central", "joint": "decentral"}


def random_state(params: ShapeParams, joint_s, rng):
    """A forced-looking state: every window's ωs and A perturbed, random phase and offset."""
    st = initial_shape_state(params, joint_s, t=rng.uniform(0, 10))
    w = st.n_windows
    omega = st.omega_s if params.basis == "gaussian" else st.omega_s * rng.uniform(0.6, 1.5, w)
    amp = st.amplitude * rng.uniform(0.5, 1.5, w)
    return with_phase(replace(st, offset=rng.uniform(-0.2, 0.2)), params, st.temporal_phase + rng.uniform(-2, 2),
                      omega_s=omega, amplitude=amp)


def perturbed(state, params, name, j, eps):
    """h after moving one parameter by eps, windows re-anchored as the controller would."""
    if name == "temporal_phase":
        return with_phase(state, params, state.temporal_phase + eps)
    if name == "offset":
        return replace(state, offset=state.offset + eps)
    values = getattr(state, name).copy()
    values[j] += eps
    return with_phase(state, params, state.temporal_phase, **{name: values})


@pytest.mark.parametrize("basis", sorted(BASES))
def test_jacobian_matches_finite_differences(basis, joint_s):
    params = controller_params(BASES[basis])
    rng = np.random.default_rng(7)
    eps = 1e-6
    checked = 0
    for _ in range(6):
        state = random_state(params, joint_s, rng)
        jac = shape_jacobian(state, joint_s)
        blocks = [("temporal_phase", None, jac.temporal_phase), ("offset", None, jac.offset)]
        for j in range(state.n_windows):
            blocks.append(("amplitude", j, jac.amplitude[:, j]))
            if basis != "gaussian":
                blocks.append(("omega_s", j, jac.omega_s[:, j]))
        for name, j, analytic in blocks:
            plus, minus = perturbed(state, params, name, j, eps), perturbed(state, params, name, j, -eps)
            if plus.first_index != state.first_index or plus.n_windows != state.n_windows \
                    or minus.first_index != state.first_index or minus.n_windows != state.n_windows:
                continue  # a birth or retirement in between: not a smooth point
            numeric = (shape_function(plus, joint_s) - shape_function(minus, joint_s)) / (2 * eps)
            np.testing.assert_allclose(analytic, numeric, atol=1e-7, err_msg=f"{basis} ∂h/∂{name}[{j}]")
            checked += 1
    assert checked > 20


def test_eq11_literal_form_and_partition_of_unity(joint_s):
    edges = np.array([-0.9, -0.1, 0.3, 0.62, 1.9])
    s = np.linspace(0, 1, 41)
    m = 40.0
    literal = (1 / (1 + np.exp(-m * (s[:, None] - edges[None, :-1])))
               + 1 / (1 + np.exp(m * (s[:, None] - edges[None, 1:]))) - 1)
    windows = activation_windows(s, edges, m)
    np.testing.assert_allclose(windows, literal, atol=1e-12)
    np.testing.assert_allclose(windows.sum(axis=1), 1.0, atol=1e-12)
    inside = (s > 0.35) & (s < 0.57)
    assert np.all(windows[inside, 2] > 0.85)


@pytest.mark.parametrize("basis", ["halfwave", "gaussian"])
def test_window_edges_sit_on_zero_crossings(basis, joint_s):
    params = controller_params(BASES[basis])
    rng = np.random.default_rng(3)
    for _ in range(10):
        state = random_state(params, joint_s, rng)
        on_body = (state.edges > 0) & (state.edges < 1)
        assert on_body.sum() >= 2
        # exact but for the tails of the windows beyond the two neighbours: ~e^(-m * length)
        tol = 2 * math.pi * math.exp(-state.steepness * np.diff(state.edges).min())
        h = shape_function(state, state.edges[on_body]) - state.offset
        np.testing.assert_allclose(h, 0.0, atol=tol)
        # and the phase there is exactly the window's kπ
        from head_planner.shape import shape_terms
        phase = shape_terms(state, state.edges[on_body]).phase
        np.testing.assert_allclose(phase, edge_phases(state)[on_body], atol=tol)
    # with nominal windows (m * length = 13) the tails are far smaller
    state = initial_shape_state(params, joint_s, 0.77)
    on_body = (state.edges > 0) & (state.edges < 1)
    np.testing.assert_allclose(shape_function(state, state.edges[on_body]), 0.0, atol=1e-12)


def test_windows_travel_at_wave_speed(joint_s):
    params = controller_params("amp-wave")
    state = initial_shape_state(params, joint_s, 0.0)
    k = state.first_index + int(np.argmax(state.edges > 0.2))  # an edge on the body
    position = lambda st: st.edges[k - st.first_index]
    dt = 0.01
    later = with_phase(replace(state, t=dt), params, state.temporal_phase + params.wave.omega_t * dt)
    speed = (position(later) - position(state)) / dt
    assert speed == pytest.approx(params.wave.omega_t / params.wave.omega_s, rel=1e-12)


def test_changed_spatial_frequency_changes_lengths_and_count(joint_s):
    params = controller_params("amp-wave")
    state = initial_shape_state(params, joint_s, 0.0)
    lengths = np.diff(state.edges)
    np.testing.assert_allclose(lengths, math.pi / params.wave.omega_s)
    before = windows_on_body(state.edges)
    # every window halves its ωs: each doubles its length; fewer windows cover the body
    slow = with_phase(state, params, state.temporal_phase, omega_s=state.omega_s / 2)
    np.testing.assert_allclose(np.diff(slow.edges), 2 * math.pi / params.wave.omega_s)
    assert windows_on_body(slow.edges) < before
    # one window near the head shrinks: the windows behind it move toward the head
    j = int(np.argmax(state.edges[1:] > 0.0))
    omega = state.omega_s.copy()
    omega[j] *= 2
    one = with_phase(state, params, state.temporal_phase, omega_s=omega)
    assert one.edges[j + 1 - (one.first_index - state.first_index)] < state.edges[j + 1]


def test_windows_born_at_head_and_retired_past_tail(joint_s):
    params = controller_params("amp-wave")
    state = initial_shape_state(params, joint_s, 0.0)
    firsts, counts = [], []
    for k in range(400):
        state = with_phase(replace(state, t=k * 0.01), params, params.wave.omega_t * k * 0.01)
        firsts.append(state.first_index)
        counts.append(state.n_windows)
        assert state.edges[0] <= -0.5 and state.edges[-1] >= 1.5  # padded coverage
    assert firsts[-1] < firsts[0]  # new phase indices appeared at the head
    assert max(counts) - min(counts) <= 1  # and old ones left at the tail


@pytest.mark.parametrize("basis", sorted(BASES))
def test_unforced_state_is_the_serpenoid(basis, joint_s):
    params = controller_params(BASES[basis], initial_phase=1.1)
    for t in (0.0, 0.37, 5.0):
        state = initial_shape_state(params, joint_s, t)
        expected = nominal_serpenoid(joint_s, params.wave.amplitude, params.wave.omega_s, 1.1 + params.wave.omega_t * t)
        np.testing.assert_allclose(shape_function(state, joint_s), expected, atol=1e-12)


@pytest.mark.parametrize("basis", sorted(BASES))
def test_fused_shape_force_equals_jacobian_transpose(basis, joint_s):
    from head_planner.shape import shape_force
    from head_planner.shape_force import shape_forces
    params = controller_params(BASES[basis])
    rng = np.random.default_rng(9)
    for _ in range(20):
        state = random_state(params, joint_s, rng)
        tau = rng.normal(0, 2, len(joint_s))
        ref = shape_force(shape_jacobian(state, joint_s), tau)
        fast = shape_forces(state, joint_s, tau)
        for block in ("amplitude", "omega_s", "temporal_phase", "offset"):
            np.testing.assert_allclose(getattr(fast, block), getattr(ref, block), rtol=1e-10, atol=1e-12,
                                       err_msg=f"{basis} {block}")


@pytest.mark.parametrize("jump", [-40.0, -7.0, 7.0, 40.0])
def test_windows_follow_any_phase_jump(jump, joint_s):
    """However far the wave moves, forward or backward, windows cover the body again."""
    params = controller_params("amp-wave")
    state = initial_shape_state(params, joint_s, 0.0)
    moved = with_phase(state, params, state.temporal_phase + jump)
    assert moved.edges[0] <= -0.5 and moved.edges[-1] >= 1.5
    np.testing.assert_allclose(shape_function(moved, joint_s), nominal_serpenoid(
        joint_s, params.wave.amplitude, params.wave.omega_s, state.temporal_phase + jump), atol=1e-12)
