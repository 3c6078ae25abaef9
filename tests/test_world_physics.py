"""The SEA joints in PyBullet: spring and damper law, torque sign, limits, stability, planarity."""
import dataclasses

import numpy as np
import pytest

from sim_world.geometry import Pose
from sim_world.params import RobotParams, WorldParams
from sim_world.sea import sea_external_torque, sea_torque, spring_torque
from sim_world.world import SnakeWorld

EXACT = RobotParams(encoder_resolution=0.0, encoder_noise=0.0)
NO_PEGS = np.zeros((0, 2))


def _world(robot=EXACT, world=WorldParams(), joints=None, pegs=NO_PEGS):
    pose = Pose(0.0, 0.0, 0.0, np.zeros(robot.n_modules) if joints is None else joints)
    return SnakeWorld(robot, world, pose, pegs, 0.02)


def _serpenoid(t):
    cmd = np.zeros(18)
    cmd[::2] = np.pi / 4 * np.sin(3 * np.pi * (np.arange(0, 18, 2) + 0.5) / 18 - 2 * np.pi * 0.4 * t)
    return cmd


def test_the_world_applies_sea_torque_to_the_bit_and_the_encoders_see_its_spring_part():
    assert EXACT.spring_damping > 0
    with _world() as w:
        checked = damped = 0
        for tick in range(400):
            enc = w.read_encoders()
            measured = sea_external_torque(enc.motor, enc.output, EXACT.k_spring)
            w.write_motor_commands(_serpenoid(enc.t))
            state = [list(x) for x in (w._motor, w._output, w._motor_rate, w._output_rate)]
            w.substep()  # the first physics step after the read applies exactly -tau_ext + damping
            applied = np.array(w.last_applied_torque)
            np.testing.assert_array_equal(applied, sea_torque(*state, EXACT.k_spring, EXACT.spring_damping))
            np.testing.assert_array_equal(spring_torque(state[0], state[1], EXACT.k_spring), -measured)
            checked += np.count_nonzero(np.abs(applied) > 0.05)
            damped += np.count_nonzero(np.abs(applied + measured) > 1e-3)
            for _ in range(3):
                w.substep()
        assert checked > 100 and damped > 100  # the gait loads the springs and moves the joints


def test_without_damping_the_world_applies_exactly_minus_tau_ext():
    robot = dataclasses.replace(EXACT, spring_damping=0.0)
    with _world(robot=robot) as w:
        for tick in range(50):
            enc = w.read_encoders()
            w.write_motor_commands(_serpenoid(enc.t))
            w.substep()
            np.testing.assert_array_equal(w.last_applied_torque, -sea_external_torque(enc.motor, enc.output, 20.0))
            w.step(0.00375)


def test_the_physics_accelerates_the_joints_by_exactly_the_spring_torque():
    """From rest, one step: joint velocities = dt * M^-1 [0_base; k (motor - output)]."""
    rng = np.random.default_rng(5)
    joints = np.where(np.arange(18) % 2 == 0, rng.uniform(-0.4, 0.4, 18), 0.0)  # planar pose
    world = dataclasses.replace(WorldParams(), mu_ground=0.0)
    with _world(world=world, joints=joints) as w:
        w._motor = (joints + rng.uniform(-0.2, 0.2, 18)).tolist()  # pitch springs loaded too
        torque = EXACT.k_spring * (np.array(w._motor) - joints)
        c = w._client
        mass = np.array(c.calculateMassMatrix(w.body, joints.tolist()))
        assert mass.shape == (24, 24)  # floating base: 6 + 18
        expected = np.linalg.solve(mass, np.concatenate([np.zeros(6), torque]))[6:] * world.physics_dt
        w.substep()
        np.testing.assert_array_equal(w.last_applied_torque, torque)
        velocity = np.array([s[1] for s in c.getJointStates(w.body, list(range(18)))])
        np.testing.assert_allclose(velocity, expected, rtol=1e-3, atol=1e-6)


def _caged_tail(peg_side: float, command: float):
    """Straight body caged by pegs on both sides; joint 16 commanded to bend; one peg
    beside the piece behind it, on side peg_side (0: none). Returns tau_ext of joint 16 over time."""
    cage = [[x, s * 0.048] for x in (-0.1, -0.3, -0.5, -0.7, -0.9, -1.01) for s in (1, -1)]
    block = [[-1.10, peg_side * (0.0255 + 0.02 + 0.004)]] if peg_side else []
    cmd = np.zeros(18)
    cmd[16] = command
    history = []
    with _world(pegs=np.array(cage + block)) as w:
        w.write_motor_commands(cmd)
        for _ in range(800):  # 1 s
            w.substep()
            history.append(sea_external_torque(w.motor, w.output, EXACT.k_spring)[16])  # the next read's
    return np.array(history)


def test_a_peg_pushing_a_joint_shows_torque_of_the_right_sign_and_the_motor_stalls_at_peak():
    # a + bend swings the pieces behind joint 16 to -y; a peg there pushes the joint towards -
    pushed = _caged_tail(peg_side=-1.0, command=1.2)
    assert pushed.min() == pytest.approx(-EXACT.peak_torque, abs=1e-9)  # stalled at peak, never above
    assert pushed.max() < 0.2 * EXACT.peak_torque  # the piece slips past the peg at the end
    mirrored = _caged_tail(peg_side=1.0, command=-1.2)
    assert mirrored.max() == pytest.approx(EXACT.peak_torque, abs=1e-9)
    assert mirrored.min() > -0.2 * EXACT.peak_torque
    free = _caged_tail(peg_side=0.0, command=1.2)
    assert np.abs(free).max() < 1.0


def test_an_external_push_shows_torque_of_its_sign():
    for sign in (1.0, -1.0):
        with _world() as w:
            # push the tail piece sideways: -y turns it + about joint 16 (+z axis)
            w.set_disturbance(17, (0.0, -sign * 2.0, 0.0))
            w.step(0.25)
            enc = w.read_encoders()
            tau = sea_external_torque(enc.motor, enc.output, EXACT.k_spring)[16]
            assert np.sign(tau) == sign and abs(tau) > 0.05
            assert np.sign(enc.output[16]) == sign


def test_joint_limits_hold_under_command_and_push():
    with _world() as w:
        cmd = np.zeros(18)
        cmd[[4, 5]] = 3.0, -3.0  # beyond the range: clamped to +-1.57
        w.write_motor_commands(cmd)
        w.set_disturbance(4, (0.0, -60.0, 0.0))  # and shove joint 4 further
        worst = 0.0
        for _ in range(1200):
            w.substep()
            worst = max(worst, np.max(np.abs(w.output)))
        assert np.max(np.abs(w.motor)) <= EXACT.joint_limit
        assert worst <= EXACT.joint_limit + 0.02
        assert w.output[4] > 1.4


def test_motor_speed_limit_holds_in_the_world():
    with _world() as w:
        cmd = np.zeros(18)
        cmd[::2] = 1.0
        w.write_motor_commands(cmd)
        before = w.motor.copy()
        w.step(0.1)
        assert np.max(np.abs(w.motor - before)) <= EXACT.max_speed * 0.1 + 1e-9


def test_the_world_moves_each_motor_exactly_as_sea_motor_step():
    """The world's inlined per-step motor update is sea.motor_step to the bit, in all three
    regimes: slewing at the speed limit, reaching the command, held at peak torque."""
    from sim_world.sea import motor_step

    regimes = set()
    with _world() as w:
        w.set_disturbance(4, (0.0, -100.0, 0.0))  # drives joints near the head beyond peak torque
        for i in range(600):
            if i % 150 == 0:
                w.write_motor_commands(_serpenoid(w.t) * (2.0 if i % 300 else 0.01))
            before, command = list(w._motor), list(w._cmd)
            w.substep()
            expected = [motor_step(m, c, o, WorldParams().physics_dt, EXACT.k_spring, EXACT.max_speed,
                                   EXACT.peak_torque) for m, c, o in zip(before, command, w._output)]
            assert w._motor == expected  # floats compared exactly
            for m, c, o, new in zip(before, command, w._output, expected):
                regimes.add("torque" if abs(EXACT.k_spring * (new - o)) >= EXACT.peak_torque * (1 - 1e-12)
                            else "speed" if abs(new - m) >= EXACT.max_speed * WorldParams().physics_dt * (1 - 1e-12)
                            else "reached")
    assert regimes == {"torque", "speed", "reached"}


def _oscillation(dt: float, damping: float = 0.0, last: bool = False) -> float:
    """Free vibration (no friction, no torque cap) from small random spring deflections:
    the largest deflection in 1 s (or in its last 0.1 s) over the largest at the start."""
    rng = np.random.default_rng(0)
    joints = np.where(np.arange(18) % 2 == 0, rng.uniform(-0.01, 0.01, 18), 0.0)
    robot = dataclasses.replace(EXACT, peak_torque=1e3, spring_damping=damping)  # the cap would hide a blow-up
    world = dataclasses.replace(WorldParams(), physics_dt=dt, mu_ground=0.0)
    with _world(robot=robot, world=world, joints=joints) as w:
        w._motor = [0.0] * 18  # motors at 0: every yaw spring starts deflected
        w.write_motor_commands(np.zeros(18))
        start = np.max(np.abs(joints))
        worst = 0.0 if last else start
        n = int(round(1.0 / dt))
        for i in range(n):
            w.substep()
            if not last or i >= n - int(round(0.1 / dt)):
                worst = max(worst, float(np.max(np.abs(w.motor - w.output))))
        return worst / start


def test_the_undamped_spring_is_stable_at_the_physics_step_with_margin_and_unstable_past_it():
    # measured: 1.5 at dt, 1.45 at 1.3 dt, 1.5 at 1.6 dt, 1.8 at 2 dt, 41 at 2.6 dt
    dt = WorldParams().physics_dt
    assert _oscillation(dt) < 2.0
    assert _oscillation(1.6 * dt) < 2.0  # margin
    assert _oscillation(2.6 * dt) > 5.0  # the explicit spring does blow up: the test can fail


def test_the_damped_spring_rings_down_at_the_physics_step_with_margin():
    # measured (c = 0.015): 1.09 at dt and 1.45 dt, 12 at 1.6 dt; c = 0.03 blows up at 1.3 dt
    dt, c = WorldParams().physics_dt, RobotParams().spring_damping
    assert _oscillation(dt, c) < 1.2 and _oscillation(dt, c, last=True) < 0.6  # decays
    assert _oscillation(1.4 * dt, c) < 1.2  # margin
    assert _oscillation(dt, 0.05) > 5.0  # explicit damping has a limit too: the test can fail


def test_body_stays_in_the_plane_among_pegs():
    pegs = np.array([[-0.3, 0.07], [-0.5, -0.08], [-0.75, 0.09], [-0.2, -0.1]])
    with _world(pegs=pegs) as w:
        for tick in range(800):
            w.write_motor_commands(_serpenoid(w.t))
            w.step(0.005)
        assert np.max(np.abs(w.piece_positions()[:, 2])) < 1e-3


def test_the_sleeve_is_coulomb_friction_and_stops_a_slide_at_v2_over_2_mu_g():
    from sim_world.friction import coulomb_friction
    from sim_world.params import segment_masses

    world = WorldParams()
    with _world() as w:
        v0 = np.array([0.3, 0.4])  # 0.5 m/s, the whole straight body translating
        w._client.resetBaseVelocity(w.body, [v0[0], v0[1], 0.0], [0, 0, 0])
        w._read_state()
        w.substep()
        mass = segment_masses(EXACT)
        force = coulomb_friction(np.tile(v0, (19, 1)), mass, world.mu_ground, world.gravity, world.friction_eps)
        expected = v0 + force.sum(axis=0) / mass.sum() * world.physics_dt
        np.testing.assert_allclose(w.piece_velocities()[:, :2], np.tile(expected, (19, 1)), rtol=0, atol=1e-9)
        start = w.piece_positions()[0, :2].copy()
        w.step(1.0)
        slid = np.linalg.norm(w.piece_positions()[0, :2] - start)
        assert slid == pytest.approx(0.25 / (2 * world.mu_ground * world.gravity), rel=0.02)
        assert np.max(np.abs(w.piece_velocities())) < 0.01
