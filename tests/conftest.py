"""Shared fixtures: the 9 active joints of the default 18-module snake."""
import numpy as np
import pytest

from head_planner.body import active_joint_arc_lengths


@pytest.fixture
def joint_s() -> np.ndarray:
    return active_joint_arc_lengths(18)
