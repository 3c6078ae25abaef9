"""The SEA snake in PyBullet, behind a hardware-like interface: read encoders, write motor
commands, step. One `BulletClient(DIRECT)` per world, no globals.

Per physics step, in this order (so a module that computes k (motor - output) from
noise-free encoders at a control tick gets exactly the spring part of the torque the
physics then applies; the damping part it does not see, as on the robot):
  1. torque = k (motor - output) + c (motor_rate - output_rate) from the current state
     (`sea.sea_torque`: the motor's slew over the last step, the joint velocity),
     applied to every joint;
  2. ground friction (the sleeve) and the board's vertical support, applied to every
     piece at its centre of mass;
  3. stepSimulation;
  4. read the joints and pieces, then advance each motor towards its command (speed and
     torque limits, `sea.motor_step`) against the new output angle.
Pegs within reach of the body are in the physics; the rest are added when the body
comes near (checked every `peg_refresh` s): PyBullet updates every object's bounding box
every step, so far pegs would cost time and change nothing.
"""
from __future__ import annotations

import contextlib
import math
import os
import sys
import time
from dataclasses import dataclass
from typing import Any, Callable, Iterable, Iterator

import numpy as np


@contextlib.contextmanager
def _c_output_silenced(fd: int) -> Iterator[None]:
    """PyBullet's C code prints its build time at import (fd 2) and "argv[0]=" at each connect
    (fd 1): noise in every trial's output, and a stray line among `snake world`'s JSON progress
    lines. A closed or missing fd is left as it is."""
    import ctypes

    stream = sys.stdout if fd == 1 else sys.stderr
    try:
        if stream is not None:
            stream.flush()
        saved = os.dup(fd)
    except (OSError, ValueError):
        yield
        return
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), fd)
        yield
    finally:
        ctypes.CDLL(None).fflush(None)  # C stdio buffers what it printed: out to /dev/null before the fd is back
        os.dup2(saved, fd)
        os.close(saved)


with _c_output_silenced(2):
    import pybullet
    from pybullet_utils.bullet_client import BulletClient

from sim_world.geometry import Pose
from sim_world.params import RobotParams, WorldParams, segment_masses
from sim_world.sea import read_encoder
from sim_world.urdf import DEFAULT_URDF_PATH, robot_urdf, write_urdf

PEG_HEIGHT = 0.4  # m; the body moves in z = 0, pegs are vertical capsules centred there
SNAKE_GROUP = 1  # collision filter group of the robot's pieces (PyBullet's default for dynamic bodies)


@dataclass(frozen=True)
class EncoderReading:
    """One read of every module's two absolute encoders, at simulated time t (s)."""

    t: float
    motor: np.ndarray  # (n_modules,) rad
    output: np.ndarray  # (n_modules,) rad


#: the timers' group of PyBullet's physics step (`snake bench world` reports its share)
STEP_GROUP = "stepSimulation (contacts + solver)"


class Timers(dict):
    """Wall seconds per group of timed calls (`timed`). `only`, if given, names the groups to
    time; the other calls run bare, so a share is not inflated by the timers of the rest."""

    def __init__(self, only: Iterable[str] | None = None) -> None:
        super().__init__()
        self.only = None if only is None else frozenset(only)


def timed(function, timers: dict, key: str):
    """`function`, accumulating its wall time into timers[key] (seconds); `function` itself if
    `timers` is a Timers that leaves `key` out. A call that raises is not counted."""
    if isinstance(timers, Timers) and timers.only is not None and key not in timers.only:
        return function
    clock = time.perf_counter
    timers.setdefault(key, 0.0)

    def wrapper(*args, **kwargs):
        start = clock()
        result = function(*args, **kwargs)
        timers[key] += clock() - start
        return result

    return wrapper


def _load_robot(client: BulletClient, robot: RobotParams, **kwargs) -> int:
    """Load the shipped URDF for the default body, else one generated into a temporary
    folder that is removed once PyBullet has read it (a world per trial would leak one)."""
    if robot_urdf(robot) == robot_urdf(RobotParams()):  # spring and encoders are not in the URDF
        return client.loadURDF(str(DEFAULT_URDF_PATH), **kwargs)
    import tempfile

    with tempfile.TemporaryDirectory(prefix="sea_snake_") as folder:
        return client.loadURDF(str(write_urdf(f"{folder}/sea_snake.urdf", robot)), **kwargs)


class SnakeWorld:
    """The simulated robot and pegs. One instance per trial; use as a context manager."""

    # the hot loop's PyBullet calls, bound (and timed, if asked) by _bind
    _step: Callable[..., Any]
    _push: Callable[..., Any]
    _set_joints: Callable[..., Any]
    _get_joints: Callable[..., Any]
    _get_links: Callable[..., Any]
    _get_base_vel: Callable[..., Any]
    _get_base_pos: Callable[..., Any]

    def __init__(self, robot: RobotParams, world: WorldParams, pose: Pose, pegs_xy: np.ndarray,
                 peg_radius: float, seed: int = 0, timers: dict | None = None) -> None:
        self.robot, self.params = robot, world
        self._rng = np.random.default_rng([seed, 0xE7C])
        with _c_output_silenced(1):
            self._client = c = BulletClient(pybullet.DIRECT)
        c.setPhysicsEngineParameter(fixedTimeStep=world.physics_dt, numSubSteps=0,
                                    numSolverIterations=world.solver_iterations,
                                    deterministicOverlappingPairs=1)
        self._model_ground = world.ground == "model"
        if world.ground not in ("model", "pybullet"):
            raise ValueError(f"ground must be 'model' or 'pybullet', not {world.ground!r}")
        # planar world: the sleeve's normal load is in the friction model; "pybullet" is the
        # reference it was checked against (gravity, a plane, PyBullet's contact friction)
        c.setGravity(0, 0, 0 if self._model_ground else -world.gravity)
        if not self._model_ground:
            plane = c.createMultiBody(0.0, c.createCollisionShape(pybullet.GEOM_PLANE),
                                      basePosition=[0, 0, -0.5 * robot.diameter])
            c.changeDynamics(plane, -1, lateralFriction=world.mu_ground, restitution=0.0)
        self.body = _load_robot(c, robot, basePosition=[pose.x, pose.y, 0.0],
                                baseOrientation=c.getQuaternionFromEuler([0, 0, pose.heading]),
                                flags=pybullet.URDF_USE_INERTIA_FROM_FILE)
        n = robot.n_modules
        self._joints, self._pieces = list(range(n)), list(range(-1, n))
        for link in self._pieces:
            c.changeDynamics(self.body, link, linearDamping=0.0, angularDamping=0.0, lateralFriction=1.0,
                             spinningFriction=0.0, rollingFriction=0.0, restitution=0.0)
            # The pieces never collide with each other (no self-collision; PyBullet rejects
            # those pairs only after the broadphase has found them): keep them out of the pair
            # cache. Pegs and the plane are static (group 2) and still collide with every piece.
            c.setCollisionFilterGroupMask(self.body, link, SNAKE_GROUP, ~SNAKE_GROUP)
        c.setJointMotorControlArray(self.body, self._joints, pybullet.VELOCITY_CONTROL, forces=[0.0] * n)
        for k, angle in enumerate(np.asarray(pose.joints, dtype=float)):
            c.resetJointState(self.body, k, float(angle), 0.0)
        mass = segment_masses(robot)
        self._mu_mg = (world.mu_ground * world.gravity * mass).tolist()
        # The board: a critically damped vertical spring per piece keeps the body at z = 0
        # (no ground body, no gravity: nothing else would stop a slow drift out of plane).
        wz = 2.0 * math.pi * world.plane_hz
        self._kz, self._cz = (mass * wz * wz).tolist(), (2.0 * mass * wz).tolist()
        # per piece: link, -mu m g, -k_z, c_z (negated once here: the same IEEE results as negating per step)
        self._piece_consts = [(link, -mu_mg, -kz, cz)
                              for link, mu_mg, kz, cz in zip(self._pieces, self._mu_mg, self._kz, self._cz)]
        self.pegs_xy = np.asarray(pegs_xy, dtype=float).reshape(-1, 2)
        self._peg_order = np.argsort(self.pegs_xy[:, 0], kind="stable")  # pegs by x, for _refresh_pegs
        self._peg_x = self.pegs_xy[self._peg_order, 0]
        self._peg_shape = (c.createCollisionShape(pybullet.GEOM_CAPSULE, radius=peg_radius, height=PEG_HEIGHT)
                           if len(self.pegs_xy) else -1)
        self._peg_radius = peg_radius
        self.active_pegs: dict[int, int] = {}  # peg index -> PyBullet body id
        self._cmd = [0.0] * n
        # hot-loop constants, computed exactly as sea.motor_step and friction.coulomb_friction do
        self._k, self._c = robot.k_spring, robot.spring_damping
        self._dt = world.physics_dt
        self._reach = robot.max_speed * world.physics_dt  # motor travel per step
        self._slack = robot.peak_torque / robot.k_spring  # motor-output deflection at peak torque
        self._eps2 = world.friction_eps * world.friction_eps
        self._limit = robot.joint_limit
        self._steps = 0
        self._next_refresh = 0.0
        self._disturbance: dict[int, tuple[float, ...]] = {}  # piece -> world force (N)
        self._bind(c._client, timers)
        self._read_state()
        self._motor = list(self._output)
        self._motor_rate = [0.0] * n  # rad/s, the motors' slew over the last physics step
        self.last_applied_torque = [0.0] * n
        self._refresh_pegs()

    def _bind(self, cid: int, timers: dict | None) -> None:
        """Bind the hot loop's PyBullet calls once (BulletClient makes a partial per access);
        with `timers`, each is wrapped to time it (`snake bench world`)."""
        self._cid = cid
        calls = {
            "_step": (pybullet.stepSimulation, STEP_GROUP),
            "_push": (pybullet.applyExternalForce, "applyExternalForce"),
            "_set_joints": (pybullet.setJointMotorControlArray, "setJointMotorControlArray"),
            "_get_joints": (pybullet.getJointStates, "state reads"),
            "_get_links": (pybullet.getLinkStates, "state reads"),
            "_get_base_vel": (pybullet.getBaseVelocity, "state reads"),
            "_get_base_pos": (pybullet.getBasePositionAndOrientation, "state reads"),
        }
        for name, (function, group) in calls.items():
            setattr(self, name, function if timers is None else timed(function, timers, group))

    # ---- pegs -----------------------------------------------------------------------
    def _refresh_pegs(self) -> None:
        """Put pegs within `peg_activation_distance` of a piece into the physics, drop the rest."""
        self._next_refresh = self.t + self.params.peg_refresh
        if len(self.pegs_xy) == 0:
            return
        xs, ys = np.array(self._com)[:, :2].T
        reach = self.params.peg_activation_distance
        # Only pegs in the body's bounding box grown by the reach can be near: the distances of
        # those alone, each the same float as among all pegs. The 1 % margin is far beyond
        # rounding, so a peg outside the box is beyond reach in floats too.
        margin = 1.01 * reach
        start, stop = self._peg_x.searchsorted(xs.min() - margin), self._peg_x.searchsorted(xs.max() + margin, "right")
        strip = self._peg_order[start:stop]
        strip_y = self.pegs_xy[strip, 1]
        box = strip[(strip_y >= ys.min() - margin) & (strip_y <= ys.max() + margin)]
        dx, dy = self.pegs_xy[box, 0, None] - xs, self.pegs_xy[box, 1, None] - ys
        d2 = np.minimum.reduce(dx * dx + dy * dy, axis=1)  # to the nearest piece, squared
        near = set(box[d2 < reach ** 2].tolist())
        c = self._client
        for index in sorted(set(self.active_pegs) - near):
            c.removeBody(self.active_pegs.pop(index))
        for index in sorted(near - set(self.active_pegs)):
            x, y = self.pegs_xy[index]
            peg = c.createMultiBody(baseMass=0.0, baseCollisionShapeIndex=self._peg_shape,
                                    basePosition=[float(x), float(y), 0.0], useMaximalCoordinates=True)
            c.changeDynamics(peg, -1, lateralFriction=self.params.mu_peg, restitution=0.0,
                             spinningFriction=0.0, rollingFriction=0.0)
            self.active_pegs[index] = peg

    # ---- state ----------------------------------------------------------------------
    def _read_state(self) -> None:
        """Cache joint angles, piece positions and velocities after a physics step (lists: hot loop)."""
        body, cid = self.body, self._cid
        states = self._get_joints(body, self._joints, cid)
        self._output, self._output_rate = [j[0] for j in states], [j[1] for j in states]
        self._links = links = self._get_links(body, self._joints, 1, 0, cid)
        com = [link[0] for link in links]
        com.insert(0, self._get_base_pos(body, cid)[0])
        vel = [link[6] for link in links]
        vel.insert(0, self._get_base_vel(body, cid)[0])
        self._com, self._vel = com, vel

    @property
    def t(self) -> float:
        """Simulated time, s."""
        return self._steps * self.params.physics_dt

    @property
    def motor(self) -> np.ndarray:
        """True motor angles (rad), ground truth."""
        return np.array(self._motor)

    @property
    def output(self) -> np.ndarray:
        """True output (joint) angles (rad), ground truth."""
        return np.array(self._output)

    # ---- the hardware-like interface -----------------------------------------------
    def read_encoders(self) -> EncoderReading:
        """Both encoders of every module (noise and quantization from RobotParams)."""
        r = self.robot
        # one call for both: noise is drawn motor row first, as two calls would
        both = read_encoder(np.array((self._motor, self._output)), r.encoder_resolution, r.encoder_noise, self._rng)
        return EncoderReading(t=self.t, motor=both[0], output=both[1])

    def write_motor_commands(self, command: np.ndarray) -> None:
        """Per-module motor position commands (rad), clamped to the joint range; held until rewritten."""
        command = np.asarray(command, dtype=float)
        values = command.tolist()
        if command.shape != (self.robot.n_modules,) or not all(map(math.isfinite, values)):
            raise ValueError(f"need {self.robot.n_modules} finite motor commands, got {command!r}")
        high = self._limit
        low = -high
        self._cmd = [high if c > high else low if c < low else c for c in values]

    def step(self, duration: float) -> None:
        """Advance simulated time by `duration`, a whole number of physics steps."""
        n_steps = int(round(duration / self.params.physics_dt))
        if n_steps < 1 or abs(n_steps * self.params.physics_dt - duration) > 1e-9:
            raise ValueError(f"duration {duration} is not a multiple of the physics step {self.params.physics_dt}")
        if self.t >= self._next_refresh - 1e-12:
            self._refresh_pegs()
        self._advance(n_steps)

    def substep(self) -> None:
        """One physics step (see the module docstring for the order)."""
        self._advance(1)

    def _advance(self, n_steps: int) -> None:
        """`n_steps` physics steps. The hot loop: plain floats and lists, constants hoisted
        (numpy's per-call overhead on 18 or 19 values costs more than the arithmetic)."""
        body, cid, joints, frame = self.body, self._cid, self._joints, pybullet.WORLD_FRAME
        set_joints, push, step = self._set_joints, self._push, self._step
        get_joints, get_links, get_base_pos, get_base_vel = (
            self._get_joints, self._get_links, self._get_base_pos, self._get_base_vel)
        torque_mode, sqrt = pybullet.TORQUE_CONTROL, math.sqrt
        k, c, dt, reach, slack, eps2 = self._k, self._c, self._dt, self._reach, self._slack, self._eps2
        back = -reach
        consts = self._piece_consts if self._model_ground else ()
        disturbance = list(self._disturbance.items())
        cmd, motor, output, com, vel = self._cmd, self._motor, self._output, self._com, self._vel
        motor_rate, output_rate = self._motor_rate, self._output_rate
        for _ in range(n_steps):
            # 1. the SEA (sea.sea_torque, inlined and tested equal): k (motor - output), the
            # value a module computes from noise-free encoders (bit-exact), plus the damping
            torque = [k * (m - o) + c * (mr - orate)
                      for m, o, mr, orate in zip(motor, output, motor_rate, output_rate)]
            set_joints(body, joints, torque_mode, forces=torque, physicsClientId=cid)
            # 2. the sleeve and the board (sim_world.friction.coulomb_friction, inlined and
            # tested equal), at each piece's centre of mass
            for (link, minus_mu_mg, minus_kz, cz), (vx, vy, vz), pos in zip(consts, vel, com):
                scale = minus_mu_mg / sqrt(vx * vx + vy * vy + eps2)
                push(body, link, (scale * vx, scale * vy, minus_kz * pos[2] - cz * vz), pos, frame, cid)
            for link, force in disturbance:
                push(body, link, force, com[link + 1], frame, cid)
            # 3. physics
            step(cid)
            # 4. read back, then the motors (sea.motor_step, inlined and tested equal): slew
            # towards the command at most `reach`, then clamp to output +- peak torque / k
            states = get_joints(body, joints, cid)
            output, output_rate = [j[0] for j in states], [j[1] for j in states]
            links = get_links(body, joints, 1, 0, cid)
            com = [link[0] for link in links]
            com.insert(0, get_base_pos(body, cid)[0])
            vel = [link[6] for link in links]
            vel.insert(0, get_base_vel(body, cid)[0])
            moved = [high if wanted > high else low if wanted < low else wanted
                     for m, target, o in zip(motor, cmd, output)
                     for move in (target - m,)
                     for wanted in (m + (reach if move > reach else back if move < back else move),)
                     for high, low in ((o + slack, o - slack),)]
            motor_rate = [(new - m) / dt for new, m in zip(moved, motor)]
            motor = moved
        self._steps += n_steps
        self.last_applied_torque = torque
        self._motor, self._output, self._links, self._com, self._vel = motor, output, links, com, vel
        self._motor_rate, self._output_rate = motor_rate, output_rate

    # ---- ground truth for the trial runner (motion capture) and tests --------------
    def marker_positions(self) -> np.ndarray:
        """World (x, y) of the marker over each joint axis, shape (n_modules, 2)."""
        return np.array([x for link in self._links for x in link[4][:2]]).reshape(-1, 2)

    def marker_lists(self) -> tuple[list[float], list[float]]:
        """marker_positions as two lists, the markers' x and y (plain floats: the trial's per-tick checks)."""
        frames = [link[4] for link in self._links]
        return [frame[0] for frame in frames], [frame[1] for frame in frames]

    def piece_positions(self) -> np.ndarray:
        """World (x, y, z) of every rigid piece's centre of mass, head first, shape (n+1, 3)."""
        return np.array(self._com)

    def piece_velocities(self) -> np.ndarray:
        """World linear velocity of every piece's centre of mass, shape (n+1, 3)."""
        return np.array(self._vel)

    def set_disturbance(self, link: int, force_xyz=None) -> None:
        """Push piece `link` (-1 = head piece) at its centre of mass with a constant world
        force from now on (None removes it): tests and disturbance studies."""
        if force_xyz is None:
            self._disturbance.pop(link, None)
        else:
            self._disturbance[link] = tuple(float(f) for f in force_xyz)

    def peg_contacts(self) -> tuple[int, float]:
        """Contact points between the body and the pegs right now, and their total normal force (N)."""
        points = self._client.getContactPoints(self.body)
        return len(points), float(sum(point[9] for point in points))  # 9: the normal force

    def close(self) -> None:
        if self._client is not None:
            self._client.disconnect()
            self._client = None

    def __enter__(self) -> "SnakeWorld":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
