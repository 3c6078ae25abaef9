"""Parameters of the robot and of the world, as small frozen dataclasses (SI units, radians).

Derived figures (segment lengths, masses, body length) are functions, not fields,
so they never go stale when a field is overridden with `dataclasses.replace`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from head_planner.body import DEFAULT_MODULES, MODULE_LENGTH_M


@dataclass(frozen=True)
class RobotParams:
    """The SEA snake: published module figures, plus our choice of spring stiffness."""

    n_modules: int = DEFAULT_MODULES
    module_length: float = MODULE_LENGTH_M  # joint to joint, m
    diameter: float = 0.051  # m
    module_mass: float = 0.205  # kg
    joint_limit: float = 1.57  # rad, symmetric
    peak_torque: float = 7.0  # N*m, motor stall torque = spring torque cap
    max_speed: float = 2.2  # rad/s, motor output speed at no load
    #: Not published for the real robot. 20 N*m/rad puts peak torque at 0.35 rad of
    #: deflection (a rubber element), resolves 8 mN*m per 14-bit encoder count, and is
    #: integrated explicitly at physics_dt = 1.25 ms with a 2x margin (docs/design.md).
    k_spring: float = 20.0  # N*m/rad
    #: Viscous loss of the rubber element, on the spring's rate: torque = k (motor - output)
    #: + c (motor_rate - output_rate), integrated explicitly. The chain's fastest mode (tail,
    #: effective inertia ~3.5e-5 kg*m^2) sets the limit: c dt / I = 0.54 and damping ratio
    #: ~0.3 there; free vibration stays bounded up to 1.45 physics_dt (c 0.03 fails at 1.3,
    #: c 0.05 at 1.0; tests/test_world_physics.py).
    spring_damping: float = 0.015  # N*m*s/rad
    #: Encoders: absolute, per module, motor side and output side.
    encoder_resolution: float = 2.0 * np.pi / 2**14  # rad per count; 0 = exact
    encoder_noise: float = 0.0  # rad, standard deviation of Gaussian noise


@dataclass(frozen=True)
class WorldParams:
    """Physics step, ground friction (the sleeve) and peg contact."""

    #: "model": our planar regularized Coulomb friction (fast); "pybullet": gravity, a
    #: ground plane and PyBullet's own contact friction (the reference, ~3x slower)
    ground: str = "model"
    physics_dt: float = 1.0 / 800.0  # s, 4 steps per 200 Hz control tick; stability: docs/design.md
    mu_ground: float = 0.25  # isotropic Coulomb, sleeve on the board
    gravity: float = 9.81  # m/s^2, only sets the normal load of the friction model
    #: Regularization of Coulomb friction: F = -mu N v / sqrt(|v|^2 + eps^2).
    friction_eps: float = 0.005  # m/s
    #: the sleeve sliding on smooth pegs (PyBullet combines 1.0 * mu_peg); calibrated with the
    #: paper board so the open-loop wave jams in a third or more of its trials (docs/results.md)
    mu_peg: float = 0.05
    solver_iterations: int = 10
    #: natural frequency of the vertical spring that holds each piece in the board's plane
    plane_hz: float = 20.0
    #: pegs closer than this to a piece's centre are in the physics (reach within a refresh:
    #: 0.03 m piece half-length + 0.046 m radii + 0.17 m of travel), checked every peg_refresh s
    peg_activation_distance: float = 0.25  # m
    peg_refresh: float = 0.05  # s

    def __post_init__(self) -> None:
        if self.ground not in ("model", "pybullet"):
            raise ValueError(f"world.ground must be 'model' or 'pybullet', not {self.ground!r}")
        positive = ("physics_dt", "gravity", "friction_eps", "plane_hz", "peg_activation_distance", "peg_refresh")
        for name in positive + ("mu_ground", "mu_peg"):
            value = getattr(self, name)
            if not (math.isfinite(value) and (value > 0 if name in positive else value >= 0)):
                raise ValueError(f"world.{name} must be a finite number {'> 0' if name in positive else '>= 0'}, "
                                 f"got {value}")
        if self.solver_iterations < 1:
            raise ValueError(f"world.solver_iterations must be >= 1, got {self.solver_iterations}")


def segment_lengths(robot: RobotParams) -> np.ndarray:
    """Rigid pieces between joints: a half module at each end, full modules between."""
    lengths = np.full(robot.n_modules + 1, robot.module_length)
    lengths[[0, -1]] = 0.5 * robot.module_length
    return lengths


def segment_masses(robot: RobotParams) -> np.ndarray:
    """Mass of each rigid piece: the module mass spread evenly along the body."""
    return robot.module_mass * segment_lengths(robot) / robot.module_length


def body_length(robot: RobotParams) -> float:
    """Head tip to tail tip, m."""
    return robot.n_modules * robot.module_length


def is_yaw_joint(robot: RobotParams) -> np.ndarray:
    """Module k's joint is yaw (lateral, active) for even k, pitch for odd k."""
    return np.arange(robot.n_modules) % 2 == 0
