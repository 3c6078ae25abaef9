"""Where the joints sit along the backbone, in the paper's normalized arc length s."""
from __future__ import annotations

import numpy as np

#: Published SEA snake figures (the world's defaults; see sim_world).
MODULE_LENGTH_M = 0.0639
DEFAULT_MODULES = 18


def joint_arc_lengths(n_modules: int = DEFAULT_MODULES) -> np.ndarray:
    """s of every module's joint: evenly spaced, half a module from each end, s in (0, 1)."""
    if n_modules < 2:
        raise ValueError(f"a snake needs at least 2 modules, got {n_modules}")
    return (np.arange(n_modules) + 0.5) / n_modules


def active_joint_indices(n_modules: int = DEFAULT_MODULES) -> np.ndarray:
    """Module indices of the lateral (yaw) joints that planar gaits drive: 0, 2, 4, ..."""
    return np.arange(0, n_modules, 2)


def active_joint_arc_lengths(n_modules: int = DEFAULT_MODULES) -> np.ndarray:
    """s of the active (yaw) joints, head first."""
    return joint_arc_lengths(n_modules)[active_joint_indices(n_modules)]
