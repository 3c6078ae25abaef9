"""The robot URDF: loads in a fresh client, 18 revolute joints alternating yaw / pitch."""
import tempfile

import numpy as np
import pybullet
import pytest
from pybullet_utils.bullet_client import BulletClient

from sim_world.geometry import Pose
from sim_world.params import RobotParams, WorldParams
from sim_world.urdf import DEFAULT_URDF_PATH, robot_urdf, write_urdf
from sim_world.world import SnakeWorld


def test_shipped_urdf_is_the_generated_default():
    assert DEFAULT_URDF_PATH.read_text() == robot_urdf(RobotParams())


@pytest.mark.parametrize("source", ["shipped", "generated"])
def test_urdf_loads_with_alternating_revolute_joints(source, tmp_path):
    robot = RobotParams()
    path = DEFAULT_URDF_PATH if source == "shipped" else write_urdf(tmp_path / "s.urdf", robot)
    client = BulletClient(pybullet.DIRECT)
    try:
        body = client.loadURDF(str(path), flags=pybullet.URDF_USE_INERTIA_FROM_FILE)
        assert client.getNumJoints(body) == 18
        masses = [client.getDynamicsInfo(body, link)[0] for link in range(-1, 18)]
        assert sum(masses) == pytest.approx(18 * 0.205)
        for k in range(18):
            info = client.getJointInfo(body, k)
            assert info[2] == pybullet.JOINT_REVOLUTE
            assert info[13] == ((0.0, 0.0, 1.0) if k % 2 == 0 else (0.0, 1.0, 0.0))
            assert (info[8], info[9]) == (-1.57, 1.57)
            assert info[10] == 7.0 and info[11] == 2.2
        # joint k sits (k + 0.5) module lengths behind the head tip of a straight body
        states = client.getLinkStates(body, list(range(18)))
        x = np.array([s[4][0] for s in states])
        np.testing.assert_allclose(np.diff(x), -0.0639, atol=1e-6)
    finally:
        client.disconnect()


def test_urdf_follows_the_params():
    text = robot_urdf(RobotParams(n_modules=6, joint_limit=1.0))
    assert text.count('type="revolute"') == 6 and 'lower="-1"' in text


def test_a_world_of_another_body_leaves_no_urdf_behind(tmp_path, monkeypatch):
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    robot = RobotParams(n_modules=6)
    pose = Pose(0.0, 0.0, 0.0, np.zeros(robot.n_modules))
    with SnakeWorld(robot, WorldParams(), pose, np.zeros((0, 2)), 0.02) as world:
        world.step(0.01)
        assert world.read_encoders().output.shape == (6,)
    assert list(tmp_path.iterdir()) == []
