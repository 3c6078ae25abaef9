"""The series-elastic actuator as a module sees it: spring torque from two encoders (plain arithmetic).

Sign convention (one place for it):
  * tau_spring = k (motor - output) is the torque the spring (driven by the motor)
    applies to the output side. Positive turns the joint towards +.
  * tau_ext = k (output - motor) = -tau_spring is the torque the ENVIRONMENT applies
    to the joint, the quantity the compliant controller wants: at rest the environment
    balances the spring. A peg pushing the joint towards + makes output > motor, so
    tau_ext > 0.
Scalars and arrays give the same float64 result bit for bit (one subtraction, one
product), so a module process computing its own torque equals the in-process trial.
"""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class SeaParams:
    """What a module must know of its actuator (the SEA snake's figures, sim_world.params)."""

    k_spring: float = 20.0  # N*m/rad
    joint_limit: float = 1.57  # rad, symmetric


def sea_external_torque(motor, output, k_spring: float):
    """What a module measures: the environment's torque on its joint, k (output - motor), N*m."""
    return k_spring * (output - motor)  # floats, or the world's numpy arrays, alike


def clamp_to_joint_range(angle: float, limit: float) -> float:
    """The command a joint can take: the same value np.clip gives, as a float."""
    return float(min(max(angle, -limit), limit))
