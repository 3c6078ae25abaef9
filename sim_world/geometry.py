"""Planar kinematics of the chain (pure numpy): where the body lies for given joint angles.

Used to place the robot at a trial's start and to settle the pegs around that pose.
Only yaw joints bend the planar body; pitch joints are taken straight.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sim_world.params import RobotParams, is_yaw_joint, segment_lengths


@dataclass(frozen=True)
class Pose:
    """Initial pose for the world: head-piece centre (x, y), head-piece heading (rad), and
    joint angles (rad; motor and output start equal, the springs relaxed)."""

    x: float
    y: float
    heading: float
    joints: np.ndarray


def piece_headings(robot: RobotParams, head_heading: float, joints: np.ndarray) -> np.ndarray:
    """Forward direction of every piece: each yaw joint turns the pieces behind it."""
    yaw = np.where(is_yaw_joint(robot), np.asarray(joints, dtype=float), 0.0)
    return head_heading + np.concatenate([[0.0], np.cumsum(yaw)])


def body_axis(robot: RobotParams, head_tip: np.ndarray, head_heading: float, joints: np.ndarray) -> np.ndarray:
    """Head tip, every joint, tail tip in the plane, shape (n_modules + 2, 2)."""
    psi = piece_headings(robot, head_heading, joints)
    steps = -segment_lengths(robot)[:, None] * np.column_stack([np.cos(psi), np.sin(psi)])
    return np.asarray(head_tip, dtype=float) + np.vstack([[0.0, 0.0], np.cumsum(steps, axis=0)])


def place_body(robot: RobotParams, center, heading: float, joints: np.ndarray) -> tuple[Pose, np.ndarray]:
    """Pose and body axis with the mean joint marker at `center` and the body's mean
    direction (length-weighted mean of piece headings) along `heading`."""
    joints = np.asarray(joints, dtype=float)
    lengths = segment_lengths(robot)
    psi = piece_headings(robot, 0.0, joints)
    mean_dir = np.arctan2(lengths @ np.sin(psi), lengths @ np.cos(psi))
    head_heading = heading - mean_dir
    axis = body_axis(robot, np.zeros(2), head_heading, joints)
    axis = axis + (np.asarray(center, dtype=float) - axis[1:-1].mean(axis=0))
    head_com = 0.5 * (axis[0] + axis[1])
    return Pose(float(head_com[0]), float(head_com[1]), float(head_heading), joints), axis


def body_core(axis: np.ndarray, radius: float) -> np.ndarray:
    """The body axis with each end pulled in by `radius`: its `radius` neighbourhood is the
    body's collision shape (capsules whose end caps stop at the head and tail tips, urdf.py)."""
    core = np.array(axis, dtype=float)
    for end, inner in ((0, 1), (-1, -2)):
        step = core[inner] - core[end]
        core[end] = core[end] + radius * step / np.hypot(*step)
    return core
