"""SEA module physics and sleeve friction as pure functions (no PyBullet)."""
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from sim_world.friction import coulomb_friction
from sim_world.params import RobotParams
from sim_world.sea import motor_step, read_encoder, sea_external_torque, sea_torque, spring_torque

R = RobotParams()
angles = st.floats(-1.6, 1.6, allow_nan=False)


def test_external_torque_is_minus_the_spring_torque():
    motor, output = np.array([0.1, -0.2, 0.0]), np.array([0.3, -0.1, 0.0])
    np.testing.assert_array_equal(sea_external_torque(motor, output, 20.0), -spring_torque(motor, output, 20.0))
    # the environment pushed the joint towards +: output ahead of the motor, tau_ext > 0
    assert sea_external_torque(0.0, 0.1, 20.0) > 0


def test_the_sea_torque_is_the_spring_plus_a_damper_on_its_rate():
    motor, output = np.array([0.1, -0.2, 0.0]), np.array([0.3, -0.1, 0.0])
    np.testing.assert_array_equal(sea_torque(motor, output, [1.0, 2.0, 3.0], [0.5, 2.0, -1.0], 20.0, 0.0),
                                  spring_torque(motor, output, 20.0))
    damped = sea_torque(motor, output, [1.0, 2.0, 3.0], [0.5, 2.0, -1.0], 20.0, 0.02)
    np.testing.assert_allclose(damped - spring_torque(motor, output, 20.0), [0.01, 0.0, 0.08], atol=1e-15)
    # the output running ahead of the motor is held back: the damper opposes the spring's rate
    assert sea_torque(0.0, 0.0, 0.0, 1.0, 20.0, 0.02) < 0
    # the encoders see only the deflection
    assert sea_external_torque(0.1, 0.3, 20.0) == -spring_torque(0.1, 0.3, 20.0)


@settings(max_examples=300, deadline=None)
@given(motor=angles, command=angles, output=angles)
def test_motor_respects_speed_and_torque_limits(motor, command, output):
    dt = 1.0 / 800.0
    start = float(np.clip(motor, output - R.peak_torque / R.k_spring, output + R.peak_torque / R.k_spring))
    new = motor_step(start, command, output, dt, R.k_spring, R.max_speed, R.peak_torque)
    assert abs(R.k_spring * (new - output)) <= R.peak_torque + 1e-9
    stalled_or_backdriven = abs(abs(R.k_spring * (new - output)) - R.peak_torque) < 1e-9
    assert abs(new - start) <= R.max_speed * dt + 1e-12 or stalled_or_backdriven


def test_motor_reaches_a_near_command_and_slews_to_a_far_one():
    dt = 1.0 / 800.0
    assert motor_step(0.0, 0.001, 0.0, dt, 20.0, 2.2, 7.0) == 0.001
    assert motor_step(0.0, 1.0, 0.0, dt, 20.0, 2.2, 7.0) == 2.2 * dt


def test_motor_stalls_and_is_back_driven_at_peak_torque():
    # output held at 0, command far: the motor stops at peak_torque / k
    m = 0.0
    for _ in range(2000):
        m = motor_step(m, 1.5, 0.0, 1e-3, 20.0, 2.2, 7.0)
    assert m == 7.0 / 20.0
    # the environment drags the output away: the motor follows (back-driven)
    assert motor_step(0.0, 0.0, 1.0, 1e-3, 20.0, 2.2, 7.0) == 1.0 - 7.0 / 20.0


def test_encoder_quantizes_and_noise_is_seeded():
    res = 2 * np.pi / 2**14
    assert read_encoder(np.array([0.3 * res, 0.7 * res]), res, 0.0, None).tolist() == [0.0, res]
    a = read_encoder(np.zeros(5), 0.0, 0.01, np.random.default_rng(3))
    b = read_encoder(np.zeros(5), 0.0, 0.01, np.random.default_rng(3))
    np.testing.assert_array_equal(a, b)
    assert np.std(read_encoder(np.zeros(10000), 0.0, 0.01, np.random.default_rng(1))) == __import__("pytest").approx(0.01, rel=0.05)


def test_friction_opposes_velocity_and_saturates_at_mu_m_g():
    v = np.array([[1.0, 0.0], [0.0, -0.5], [1e-6, 0.0], [0.0, 0.0]])
    f = coulomb_friction(v, np.full(4, 0.2), 0.25, 9.81, 0.005)
    assert np.all(np.einsum("ij,ij->i", f, v) <= 0)
    assert np.hypot(*f[0]) == __import__("pytest").approx(0.25 * 0.2 * 9.81, rel=1e-4)
    assert np.all(np.hypot(*f.T) <= 0.25 * 0.2 * 9.81)
    assert np.all(f[3] == 0)
