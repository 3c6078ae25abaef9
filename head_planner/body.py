"""Where the joints sit along the backbone, as arrays (head_planner.core.joints in plain floats)."""
from __future__ import annotations

import numpy as np

from head_planner.core.joints import (  # noqa: F401 (re-exported)
    DEFAULT_MODULES, MODULE_LENGTH_M, active_arc_length_list, active_joint_list, module_count,
)


def joint_arc_lengths(n_modules: int = DEFAULT_MODULES) -> np.ndarray:
    """s of every module's joint: evenly spaced, half a module from each end, s in (0, 1)."""
    n = module_count(n_modules)
    return (np.arange(n) + 0.5) / n  # the same floats as joints.joint_arc_length


def active_joint_indices(n_modules: int = DEFAULT_MODULES) -> np.ndarray:
    """Module indices of the lateral (yaw) joints that planar gaits drive: 0, 2, 4, ..."""
    return np.array(active_joint_list(n_modules), dtype=int)


def active_joint_arc_lengths(n_modules: int = DEFAULT_MODULES) -> np.ndarray:
    """s of the active (yaw) joints, head first."""
    return np.array(active_arc_length_list(n_modules))
