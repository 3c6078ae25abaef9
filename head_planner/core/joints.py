"""Where the joints sit along the backbone, in plain floats (a module computer reads this).

The paper's normalized arc length s runs over [0, 1]; head_planner.body gives the same
values as arrays for the head and the world.
"""
from __future__ import annotations

#: Published SEA snake figures (the world's defaults; see sim_world).
MODULE_LENGTH_M = 0.0639
DEFAULT_MODULES = 18


def module_count(n_modules: int) -> int:
    """n_modules, if a snake can have that many; raises ValueError otherwise."""
    if n_modules < 2:
        raise ValueError(f"a snake needs at least 2 modules, got {n_modules}")
    return n_modules


def joint_arc_length(index: int, n_modules: int = DEFAULT_MODULES) -> float:
    """s of module `index`'s joint: evenly spaced, half a module from each end, s in (0, 1)."""
    return (index + 0.5) / module_count(n_modules)


def active_joint_list(n_modules: int = DEFAULT_MODULES) -> list[int]:
    """Module indices of the lateral (yaw) joints that planar gaits drive: 0, 2, 4, ..."""
    return list(range(0, n_modules, 2))


def active_arc_length_list(n_modules: int = DEFAULT_MODULES) -> list[float]:
    """s of the active (yaw) joints, head first."""
    return [joint_arc_length(i, n_modules) for i in active_joint_list(n_modules)]
