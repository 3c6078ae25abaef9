"""Admittance (eq. 7), compliance, the temporal phase (Fig. 4) and the CPG baselines."""
import copy
import math

import numpy as np
import pytest

from head_planner.core.admittance import Admittance, admittance_step
from head_planner.controller import CONTROLLER_NAMES, controller_params, make_controller
from head_planner.core.cpg import initial_oscillators, nominal_offset, uniform_spacing
from head_planner.head import head_step
from head_planner.shape import nominal_serpenoid
from head_planner.shape_state import initial_shape_state

SHAPE_CONTROLLERS = [n for n in CONTROLLER_NAMES if not n.startswith("cpg") and n != "serpenoid"]
CPG_CONTROLLERS = ["cpg-central", "cpg-decentral"]
PHASE_COMPLIANT = [n for n in SHAPE_CONTROLLERS if "phase" in controller_params(n).compliant]
#: The CPGs with the offset (ε) feedback off: the amplitude's yield alone (ε has its own tests).
CPG_AMPLITUDE_ONLY = {"offset_feedback_gain": 0.0}
#: The CPGs with the amplitude feedback off: the offset's effect alone.
CPG_OFFSET_ONLY = {"amplitude_feedback_gain": 0.0}
STILL = {"omega_t": 1e-9}  # a standing wave


def reference_solution(gains, force, duration, steps=200_000):
    """Eq. (7) from rest by fine RK4, as an independent check of the exact step."""
    x = np.zeros(2)
    h = duration / steps
    f = lambda x: np.array([x[1], (force - gains.damping * x[1] - gains.stiffness * x[0]) / gains.mass])
    for _ in range(steps):
        k1 = f(x); k2 = f(x + h / 2 * k1); k3 = f(x + h / 2 * k2); k4 = f(x + h * k3)
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x


@pytest.mark.parametrize("gains", [Admittance(0.2, 2.0, 6.0), Admittance(0.1, 0.05, 40.0), Admittance(1.0, 30.0, 2.0)])
@pytest.mark.parametrize("rate", [50.0, 1000.0])
def test_admittance_exact_at_any_rate(gains, rate):
    dt, duration, force = 1.0 / rate, 0.6, 1.7
    x, v = 0.0, 0.0
    for _ in range(round(duration * rate)):
        x, v = admittance_step(x, v, force, gains, dt)
    np.testing.assert_allclose([x, v], reference_solution(gains, force, duration, 20_000), atol=1e-8)


def test_admittance_steady_offset_and_release():
    gains = Admittance(0.2, 2.0, 6.0)
    x, v = 0.0, 0.0
    for _ in range(2000):
        x, v = admittance_step(x, v, 3.0, gains, 0.005)
    assert x == pytest.approx(3.0 / 6.0, abs=1e-9) and abs(v) < 1e-9
    for _ in range(2000):
        x, v = admittance_step(x, v, 0.0, gains, 0.005)
    assert abs(x) < 1e-9


def test_admittance_rejects_unstable_gains():
    for bad in [(0.0, 1.0, 1.0), (1.0, -1.0, 1.0), (1.0, 1.0, 0.0), (1.0, math.nan, 1.0)]:
        with pytest.raises(ValueError):
            Admittance(*bad)


@pytest.mark.parametrize("name", CONTROLLER_NAMES)
def test_unforced_setpoints_are_eq1(name, joint_s):
    ctrl = make_controller(name, joint_s, initial_phase=0.9)
    dt = 0.005
    for k in range(600):
        t = k * dt
        setpoints = ctrl.step(np.zeros(len(joint_s)), np.zeros(len(joint_s)), t, dt)
        expected = nominal_serpenoid(joint_s, math.pi / 4, 3 * math.pi, 0.9 + ctrl.omega_t * t)
        np.testing.assert_allclose(setpoints, expected, atol=1e-9, err_msg=f"{name} at t={t}")


def test_constant_push_gives_steady_offset_then_returns_fig1(joint_s):
    """A held push on every joint bends ωs (shipped gains); released, it returns to nominal."""
    params = controller_params("central", {"compliant": ["omega_s"]})
    state = initial_shape_state(params, joint_s, 0.0)
    dt = 0.005
    from head_planner.shape import shape_force, shape_jacobian
    # a frozen wave would make τ' constant; with a travelling wave, check against the running τ'
    deviations = []
    for k in range(1, 1601):
        push = 0.8 * np.ones(len(joint_s)) if k <= 800 else np.zeros(len(joint_s))
        state = head_step(state, params, joint_s, push, k * dt, dt)
        deviations.append(state.omega_s[0] - params.wave.omega_s)
    peak = max(np.abs(deviations[:800]))
    assert peak > 0.05  # the wavelength moved
    assert abs(deviations[-1]) < 0.1 * peak  # and came back (4 s after the release)


def test_offset_equals_force_over_stiffness_when_the_force_is_constant(joint_s):
    """κ's Jacobian is 1 everywhere, so a uniform push is a constant shape force."""
    params = controller_params("central", {"compliant": ["offset"]})
    state = initial_shape_state(params, joint_s, 0.0)
    tau = 0.3 * np.ones(len(joint_s))
    for k in range(1, 4001):
        state = head_step(state, params, joint_s, tau, k * 0.005, 0.005)
    assert state.offset == pytest.approx(0.3 * len(joint_s) / params.offset_gains.stiffness, rel=1e-9)


def test_every_phase_compliant_controller_is_listed():
    assert PHASE_COMPLIANT == ["amp-wave-phase", "central", "decentral"]


@pytest.mark.parametrize("name", PHASE_COMPLIANT)
def test_phase_winds_up_under_held_push_and_unwinds_fig4(name, joint_s):
    """Shipped gains: 6 N·m held on the middle joint for 3 s delays the wave, which returns within 3 s."""
    params = controller_params(name, initial_phase=0.2)
    state = initial_shape_state(params, joint_s, 0.0)
    dt = 0.005
    deviation = []
    for k in range(1, 1401):
        t = k * dt
        push = np.zeros(len(joint_s))
        if 200 <= k < 800:
            push[4] = 6.0  # a strong hand on the middle joint, t in [1, 4) s
        state = head_step(state, params, joint_s, push, t, dt)
        deviation.append(state.phase_deviation)
        assert state.temporal_phase == pytest.approx(0.2 + params.wave.omega_t * t + state.phase_deviation, abs=1e-12)
    peak = -min(deviation[:800])
    assert peak >= 0.3  # wound up: the wave was held back
    assert abs(deviation[-1]) <= 0.2 * peak  # unwound back to ωT t, 3 s after the release


@pytest.mark.parametrize("name", SHAPE_CONTROLLERS)
def test_push_moves_setpoint_toward_the_push_one_step(name, joint_s):
    """From any state, one step under a push moves the pushed joint's setpoint its way."""
    rng = np.random.default_rng(11)
    params = controller_params(name)
    from head_planner.core.module_side import joint_setpoint
    for trial in range(20):
        state = initial_shape_state(params, joint_s, rng.uniform(0, 5))
        warm = rng.normal(0, 1.0, len(joint_s))
        for k in range(1, 50):  # a forced history
            state = head_step(state, params, joint_s, warm, state.t + 0.005, 0.005)
        j = rng.integers(len(joint_s))
        push = np.zeros(len(joint_s))
        push[j] = rng.choice([-3.0, 3.0])
        t = state.t + 0.005
        pushed = head_step(state, params, joint_s, push, t, 0.005)
        free = head_step(state, params, joint_s, np.zeros(len(joint_s)), t, 0.005)
        moved = joint_setpoint(pushed, params, joint_s[j], t) - joint_setpoint(free, params, joint_s[j], t)
        assert moved * push[j] >= 0, (trial, j, moved)


@pytest.mark.parametrize("name", CPG_CONTROLLERS)
def test_cpg_push_moves_setpoint_toward_the_push_one_step(name, joint_s):
    """From any state, a push moves the pushed joint's setpoint its way (amplitude, eqs. 14, 16).

    The joints follow their setpoints. The centralized CPG's τ̄ reaches the modules a tick
    after the head computes it, so both ticks of a two-tick push are checked.
    """
    rng = np.random.default_rng(11)
    n, dt = len(joint_s), 0.005
    for trial in range(20):
        ctrl = make_controller(name, joint_s, rng.uniform(0, 5), CPG_AMPLITUDE_ONLY)
        angles = np.zeros(n)
        for k in range(60):  # a forced history
            angles = ctrl.step(angles, rng.normal(0, 1.0, n) if k else np.zeros(n), k * dt, dt)
        j = rng.integers(n)
        push = np.zeros(n)
        push[j] = rng.choice([-3.0, 3.0])
        pushed, free = ctrl, copy.deepcopy(ctrl)
        a = b = angles
        for k in (60, 61):
            a, b = pushed.step(a, push, k * dt, dt), free.step(b, np.zeros(n), k * dt, dt)
            assert (a[j] - b[j]) * push[j] >= -1e-12, (trial, j, k)
        assert (a[j] - b[j]) * push[j] > 0, (trial, j)


@pytest.mark.parametrize("name", SHAPE_CONTROLLERS + CPG_CONTROLLERS)
def test_held_push_on_standing_wave_yields_its_way(name, joint_s):
    """Where the wave stands still, a held push bends the joint its way for the whole push.

    The joints follow their setpoints (the CPGs' feedback needs sign θ); for the CPGs this
    is the amplitude's yield (ε: test_cpg_offset_yields_where_the_derivation_says).
    """
    overrides = {"wave": STILL, **(CPG_AMPLITUDE_ONLY if name in CPG_CONTROLLERS else {})}
    # 2 N·m, or for a CPG the push whose shape force g τ is 0.32, whatever its shipped gain g
    torque = 0.32 / controller_params(name).amplitude_feedback_gain if name in CPG_CONTROLLERS else 2.0
    for j in (0, 3, 4, 8):
        for sign in (1.0, -1.0):
            ctrl, free = (make_controller(name, joint_s, 0.4, overrides) for _ in range(2))
            push = np.zeros(len(joint_s))
            push[j] = torque * sign
            a = b = np.zeros(len(joint_s))
            for k in range(400):
                a = ctrl.step(a, push, k * 0.005, 0.005)
                b = free.step(b, np.zeros(len(joint_s)), k * 0.005, 0.005)
                assert (a[j] - b[j]) * sign >= -1e-12, (name, j, k)
            assert (a[j] - b[j]) * sign > 2e-4  # and it did yield (amp: 7.8e-4 rad at its shipped stiffness K 22)


@pytest.mark.parametrize("name", CPG_CONTROLLERS)
def test_short_push_on_the_middle_joint_yields_at_every_phase(name, joint_s):
    """Shipped CPG gains: 2 N·m for 0.15 s on joint 4 moves it toward the push, whatever the phase."""
    n, dt = len(joint_s), 0.005
    for phase in np.linspace(0, 2 * math.pi, 8, endpoint=False):
        ctrl, free = make_controller(name, joint_s, phase), make_controller(name, joint_s, phase)
        a = b = np.zeros(n)
        moved = []
        for k in range(50):
            push = np.zeros(n)
            if 10 <= k < 40:
                push[4] = 2.0
            a, b = ctrl.step(a, push, k * dt, dt), free.step(b, np.zeros(n), k * dt, dt)
            if 10 <= k < 40:
                moved.append(a[4] - b[4])
        assert np.mean(moved) > 0 and min(moved) >= -1e-12, (phase, moved)


def _standing_cpg(name, joint_s, phase, overrides):
    return make_controller(name, joint_s, phase, {"wave": STILL, **overrides})


@pytest.mark.parametrize("name", CPG_CONTROLLERS)
def test_cpg_offset_yields_where_the_derivation_says(name, joint_s):
    """ε alone, standing wave, held push on joint j: dθ_j ∝ -τ (j - m) sin 2φ_j (head_planner.core.cpg).

    The paper's τ sign θ is in quadrature with ∂θ_j/∂ε, so ε yields at a phase only where
    (j - m) sin 2φ_j < 0 (m the middle joint), and gives way the other way elsewhere.
    """
    n, middle = len(joint_s), (len(joint_s) - 1) / 2
    # a small-signal push: the shape force g τ of 0.1, whatever the shipped feedback gain g
    torque = 0.1 / controller_params(name).offset_feedback_gain
    yielded = set()
    for phase in (0.4, 1.2):
        for j in (0, 1, 2, 6, 7, 8):
            for sign in (1.0, -1.0):
                ctrl, free = (_standing_cpg(name, joint_s, phase, CPG_OFFSET_ONLY) for _ in range(2))
                push = np.zeros(n)
                push[j] = torque * sign
                a = b = np.zeros(n)
                for k in range(1200):  # 6 s: the chain relaxes to its new lock
                    a = ctrl.step(a, push, k * 0.005, 0.005)
                    b = free.step(b, np.zeros(n), k * 0.005, 0.005)
                phi = free.oscillators[j].phase
                predicted = -sign * (j - middle) * math.sin(2 * phi)
                moved = a[j] - b[j]
                assert abs(moved) > 1e-5 and np.sign(moved) == np.sign(predicted), (name, phase, j, sign, moved)
                yielded.add(moved * sign > 0)
    assert yielded == {True, False}  # both cases occur


@pytest.mark.parametrize("name", CPG_CONTROLLERS)
def test_cpg_offset_yields_in_the_head_half_on_average_over_the_phase(name, joint_s):
    """ε alone, a short push at 8 phases: on average a head-half joint yields, its tail mirror does not."""
    n, dt = len(joint_s), 0.005
    mean = {1: [], 7: []}
    for phase in np.linspace(0, 2 * math.pi, 8, endpoint=False):
        free = make_controller(name, joint_s, phase, CPG_OFFSET_ONLY)
        ctrls = {j: make_controller(name, joint_s, phase, CPG_OFFSET_ONLY) for j in mean}
        b = np.zeros(n)
        a = {j: np.zeros(n) for j in mean}
        moved = {j: [] for j in mean}
        for k in range(300):
            for j, ctrl in ctrls.items():
                push = np.zeros(n)
                if k < 30:
                    push[j] = 2.0
                a[j] = ctrl.step(a[j], push, k * dt, dt)
            b = free.step(b, np.zeros(n), k * dt, dt)
            for j in mean:
                moved[j].append(a[j][j] - b[j])
        for j in mean:
            mean[j].append(np.mean(moved[j]))
    assert np.mean(mean[1]) > 0 > np.mean(mean[7])
    assert np.mean(mean[1]) == pytest.approx(-np.mean(mean[7]), rel=0.2)  # the mirror image


@pytest.mark.parametrize("name", CPG_CONTROLLERS)
def test_cpg_outward_push_lengthens_the_wave_and_grows_the_amplitude(name, joint_s):
    """τ sign θ > 0 everywhere (the environment bends every joint further): A grows, ε (ωs) shrinks."""
    ctrl = make_controller(name, joint_s)
    a = np.zeros(len(joint_s))
    for k in range(400):
        a = ctrl.step(a, 0.5 * np.sign(a), k * 0.005, 0.005)
    ex = ctrl.excursions()
    nominal = ctrl.params.wave
    assert ex["amplitude_max"] > nominal.amplitude + 1e-3
    assert ex["omega_s_min"] < nominal.omega_s - 1e-3
    assert ex["omega_s_max"] == pytest.approx(nominal.omega_s, abs=1e-9)


@pytest.mark.parametrize("feedback", ["central", "decentral"])
def test_cpg_converges_from_random_phases(feedback, joint_s):
    fast = {"coupling": 4.0}  # the tuned w converges too, just slower than this test wants to wait
    params = controller_params(f"cpg-{feedback}", fast)
    ctrl = make_controller(f"cpg-{feedback}", joint_s, overrides=fast)
    rng = np.random.default_rng(5)
    dt = 0.005
    ctrl.step(np.zeros(9), np.zeros(9), 0.0, dt)
    from dataclasses import replace
    ctrl.oscillators = [replace(o, phase=rng.uniform(-math.pi, math.pi), amplitude=rng.uniform(0.2, 1.2))
                        for o in ctrl.oscillators]
    for k in range(1, 6001):
        setpoints = ctrl.step(np.zeros(9), np.zeros(9), k * dt, dt)
    phases = np.array([o.phase for o in ctrl.oscillators])
    eps0 = nominal_offset(params, uniform_spacing(joint_s))
    lags = np.angle(np.exp(1j * (phases[:-1] - phases[1:])))
    np.testing.assert_allclose(lags, eps0, atol=1e-6)
    np.testing.assert_allclose([o.amplitude for o in ctrl.oscillators], params.wave.amplitude, atol=1e-6)
    # the steady output is a serpenoid, up to a global phase
    psi = phases[0] - math.pi / 2 + 3 * math.pi * joint_s[0]  # A cos φ_i = A sin(ωs s_i - Ψ)
    np.testing.assert_allclose(setpoints, nominal_serpenoid(joint_s, math.pi / 4, 3 * math.pi, psi), atol=1e-6)


def test_cpg_decentral_feedback_is_local(joint_s):
    """A torque on one joint changes only that joint's amplitude drive at first (eq. 16)."""
    ctrl = make_controller("cpg-decentral", joint_s)
    free = make_controller("cpg-decentral", joint_s)
    angles = np.full(9, 0.3)
    tau = np.zeros(9)
    tau[6] = 2.0
    ctrl.step(angles, tau, 0.005, 0.005)
    free.step(angles, np.zeros(9), 0.005, 0.005)
    changed = [i for i in range(9) if ctrl.oscillators[i] != free.oscillators[i]]
    assert changed == [6]


def test_unknown_controller_and_bad_overrides(joint_s):
    with pytest.raises(ValueError, match="choose from"):
        make_controller("snail", joint_s)
    with pytest.raises(ValueError, match="no parameter"):
        make_controller("amp", joint_s, overrides={"stifness": 3})
    with pytest.raises(ValueError):
        make_controller("amp", joint_s, overrides={"amplitude_gains": {"mass": -1, "damping": 1, "stiffness": 1}})
    with pytest.raises(ValueError):
        make_controller("gaussian-amp", joint_s, overrides={"compliant": ["omega_s"]})


@pytest.mark.parametrize("name", CONTROLLER_NAMES)
def test_excursions_of_a_free_run_are_the_nominal_wave(name, joint_s):
    ctrl = make_controller(name, joint_s, 0.7)
    a = np.zeros(len(joint_s))
    for k in range(200):
        a = ctrl.step(a, np.zeros(len(joint_s)), k * 0.005, 0.005)
    ex = ctrl.excursions()
    wave = ctrl.params.wave
    assert set(ex) == {"amplitude_min", "amplitude_max", "omega_s_min", "omega_s_max", "phase_deviation_max"}
    assert ex["amplitude_min"] == pytest.approx(wave.amplitude, abs=1e-9) == ex["amplitude_max"]
    assert ex["omega_s_min"] == pytest.approx(wave.omega_s, abs=1e-9) == ex["omega_s_max"]
    assert ex["phase_deviation_max"] == pytest.approx(0.0, abs=1e-9)


@pytest.mark.parametrize("name", ["serpenoid", "amp-wave-phase", "central", "cpg-decentral"])
def test_excursions_record_a_push(name, joint_s):
    ctrl = make_controller(name, joint_s, 0.7, record=True)
    a = np.zeros(len(joint_s))
    for k in range(600):
        push = np.zeros(len(joint_s))
        if 100 <= k < 400:
            push[4] = 4.0
        a = ctrl.step(a, push, k * 0.005, 0.005)
    ex = ctrl.excursions()
    wave = ctrl.params.wave
    if name == "serpenoid":  # open loop: nothing moves
        assert (ex["amplitude_min"], ex["amplitude_max"]) == (wave.amplitude, wave.amplitude)
        assert (ex["omega_s_min"], ex["omega_s_max"], ex["phase_deviation_max"]) == (wave.omega_s, wave.omega_s, 0.0)
        return
    assert ex["amplitude_min"] <= wave.amplitude <= ex["amplitude_max"]
    assert ex["amplitude_max"] - ex["amplitude_min"] > 1e-3
    assert ex["omega_s_min"] <= wave.omega_s <= ex["omega_s_max"]
    assert ex["omega_s_max"] - ex["omega_s_min"] > 1e-3
    trace = ctrl.trace()
    deviation = np.array(trace["phase"]) - (0.7 + ctrl.omega_t * np.array(trace["t"]))
    assert ex["phase_deviation_max"] == pytest.approx(np.abs(deviation).max(), abs=1e-9)
    if name.startswith("cpg"):
        assert ex["phase_deviation_max"] < 1e-9  # the coupling keeps the mean phase on ωT t
    else:
        assert ex["phase_deviation_max"] > 0.01
