"""Series-elastic module physics as pure numpy functions (no PyBullet: modules may import this).

Sign convention (one place for it):
  * tau_spring = k * (motor - output) is the torque the spring (driven by the motor)
    applies to the output side, the PyBullet joint. Positive turns the joint towards +.
    The element also has a viscous loss on its rate, c * (motor_rate - output_rate)
    (`sea_torque`), which the encoders do not see.
  * tau_ext = k * (output - motor) = -tau_spring is the torque the ENVIRONMENT applies
    to the joint, the quantity the compliant controller wants: at rest the environment
    balances the spring. A peg pushing the joint towards + makes output > motor, so
    tau_ext > 0.
"""
from __future__ import annotations

import numpy as np

# What a module measures lives with the module (modules/ imports no sim_world); re-exported here.
from modules.sea import sea_external_torque  # noqa: F401


def spring_torque(motor: np.ndarray, output: np.ndarray, k_spring: float) -> np.ndarray:
    """Torque the motor applies to the output through the spring, N*m."""
    return k_spring * (np.asarray(motor, dtype=float) - np.asarray(output, dtype=float))


def sea_torque(motor, output, motor_rate, output_rate, k_spring: float, damping: float) -> np.ndarray:
    """Torque the series-elastic element applies to the output, N*m:
    k (motor - output) + c (motor_rate - output_rate). The world's hot loop inlines this
    very expression (tested bit-equal in tests/test_world_physics.py)."""
    f = np.asarray
    return k_spring * (f(motor, dtype=float) - f(output, dtype=float)) + damping * (
        f(motor_rate, dtype=float) - f(output_rate, dtype=float))


def motor_step(
    motor: float,
    command: float,
    output: float,
    dt: float,
    k_spring: float,
    max_speed: float,
    peak_torque: float,
) -> float:
    """Advance one motor angle by dt: a position servo with a speed limit and a torque limit.

    The motor slews towards its command at most `max_speed`; if that would load the
    spring beyond `peak_torque` it stalls, and if the output side drags the spring
    beyond it the motor is back-driven, so |k (motor - output)| <= peak_torque always.
    Scalar on purpose: plain floats beat numpy's per-call overhead on 18 values (use
    `np.vectorize` for arrays). The world's hot loop inlines this very expression, operation
    for operation (tested bit-equal in tests/test_world_physics.py).
    """
    reach = max_speed * dt
    move = command - motor
    wanted = motor + (reach if move > reach else -reach if move < -reach else move)
    slack = peak_torque / k_spring
    high, low = output + slack, output - slack
    return high if wanted > high else low if wanted < low else wanted


def read_encoder(
    angle: np.ndarray, resolution: float, noise: float, rng: np.random.Generator | None
) -> np.ndarray:
    """An absolute encoder: Gaussian noise (std `noise`) then quantization to `resolution`."""
    value = np.asarray(angle, dtype=float)
    if noise > 0.0:
        if rng is None:
            raise ValueError("encoder noise needs a random generator")
        value = value + rng.normal(0.0, noise, size=value.shape)
    if resolution > 0.0:
        value = np.round(value / resolution) * resolution
    return value
