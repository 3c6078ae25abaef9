"""One trial of the paper's experiment, in one process: world + named controller.

The controller is driven only through `ctrl.step(angles, torques, t, dt)` on the active
(yaw) joints, the head/module composition the distributed system also runs. Per
control tick: read encoders -> tau_ext per module -> ctrl.step -> motor commands
(pitch modules hold 0) -> physics for one control period.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field, asdict
from typing import Any

import numpy as np

from head_planner.body import active_joint_arc_lengths, active_joint_indices
from sim_world.metrics import MetricParams
from sim_world.geometry import place_body
from sim_world.params import RobotParams, WorldParams
from sim_world.pegs import PegParams, body_fits, make_field, peg_field


@dataclass(frozen=True)
class TrialConfig:
    """Everything that defines a trial; the same config gives the same numbers."""

    controller: str = "amp-wave-phase"
    seed: int = 0
    pegs: PegParams = PegParams()
    duration: float = 120.0  # s of simulated time
    control_dt: float = 1.0 / 200.0  # s
    robot: RobotParams = RobotParams()
    world: WorldParams = WorldParams()
    metrics: MetricParams = MetricParams()
    overrides: dict | None = None  # controller parameter overrides
    stop_on_escape: bool = True
    position_jitter: float = 0.05  # m, radius of the random start offset from the field centre
    trajectory_rate: float = 20.0  # Hz of the stored mean-marker trajectory
    snapshot_period: float = 5.0  # s between stored body snapshots (for the plot)
    record_controller: bool = False  # ask the controller to keep its trace
    #: the body starts relaxed in the nominal wave (paper's ωs,0 = 3π, A0 = π/4) at the
    #: initial phase, so pegs lie in its bends from the start; or "straight"
    initial_shape: str = "serpenoid"
    initial_amplitude: float = np.pi / 4
    initial_omega_s: float = 3 * np.pi


@dataclass(frozen=True)
class InitialConditions:
    center: tuple[float, float]  # m, mid-body start point (the field is centred at the origin)
    heading: float  # rad, direction the head points
    phase: float  # rad, initial phase handed to the controller


@dataclass
class TrialResult:
    controller: str
    seed: int
    cycles_per_meter: float
    distance_m: float
    cycles: float
    sim_time_s: float
    wall_time_s: float
    escaped: bool
    jams: int
    jammed_cycles: int
    initial: InitialConditions
    pegs_kind: str
    pegs_xy: np.ndarray
    peg_radius: float
    field_radius: float
    trajectory_t: np.ndarray  # s
    trajectory_xy: np.ndarray  # (n, 2) m, the mean marker, sub-sampled
    snapshots: list = field(default_factory=list)  # [(t, markers (n_modules, 2))]
    controller_trace: dict | None = None
    unstable: bool = False  # stopped by the blow-up check (metrics.MetricParams.blowup_speed)

    def to_json(self) -> dict[str, Any]:
        """Plain JSON-able dict (lists, floats)."""
        return {
            "controller": self.controller, "seed": self.seed,
            "cycles_per_meter": self.cycles_per_meter, "distance_m": self.distance_m,
            "cycles": self.cycles, "sim_time_s": self.sim_time_s, "wall_time_s": self.wall_time_s,
            "escaped": self.escaped, "jams": self.jams, "jammed_cycles": self.jammed_cycles,
            "unstable": self.unstable,
            "initial": asdict(self.initial),
            "pegs": {"kind": self.pegs_kind, "radius": self.peg_radius,
                     "field_radius": self.field_radius, "count": int(len(self.pegs_xy))},
            "trajectory": {"t": self.trajectory_t.tolist(), "x": self.trajectory_xy[:, 0].tolist(),
                           "y": self.trajectory_xy[:, 1].tolist()},
        }


#: draws of a start pose before a seed's field counts as having no room for the body
MAX_PLACEMENT_DRAWS = 100_000


def initial_conditions(config: TrialConfig, max_draws: int = MAX_PLACEMENT_DRAWS) -> InitialConditions:
    """Random start from the seed: position within `position_jitter` of the centre, any heading, any phase.

    "fit" placement: draws again (the same sequence for the same seed) until the relaxed
    body lies `pegs.clearance` clear of every peg of the unchanged field, as the robot is
    put down between the fixed pegs of a board; 100-1,400 draws on seeds 0-39. "clear":
    the first draw, and build_world removes the pegs the body would touch.
    """
    rng = np.random.default_rng([config.seed, 0x51A])
    pegs, radius = None, 0.5 * config.robot.diameter
    for _ in range(max_draws):
        r, a = config.position_jitter * np.sqrt(rng.uniform()), rng.uniform(0.0, 2.0 * np.pi)
        init = InitialConditions(center=(float(r * np.cos(a)), float(r * np.sin(a))),
                                 heading=float(rng.uniform(0.0, 2.0 * np.pi)),
                                 phase=float(rng.uniform(0.0, 2.0 * np.pi)))
        if config.pegs.placement == "clear" or config.pegs.kind == "none":
            return init
        if pegs is None:
            pegs = peg_field(config.pegs, config.seed, (0.0, 0.0), radius)
        _, axis = place_body(config.robot, init.center, init.heading, initial_joint_angles(config, init))
        if body_fits(pegs, axis, config.pegs, radius):
            return init
    raise ValueError(f"seed {config.seed}: no start pose among the {config.pegs.kind} pegs in "
                     f"{max_draws} draws (spacing {config.pegs.spacing} m, clearance "
                     f"{config.pegs.clearance} m); use a sparser field or placement 'clear'")


def trial_config(seed: int, pegs: str = "irregular", spacing: float | None = None, modules: int | None = None,
                 **fields) -> TrialConfig:
    """The TrialConfig of a run's flags (peg kind and spacing, module count), as every process builds it."""
    peg_params = PegParams(kind=pegs) if spacing is None else PegParams(kind=pegs, spacing=spacing)
    robot = RobotParams() if modules in (None, RobotParams().n_modules) else RobotParams(n_modules=modules)
    return TrialConfig(seed=seed, pegs=peg_params, robot=robot, **fields)


def start_phase(seed: int, pegs: str = "irregular", spacing: float | None = None, modules: int | None = None) -> float:
    """The initial phase of a trial's start pose: what a launcher hands the head and the modules."""
    return initial_conditions(trial_config(seed, pegs, spacing, modules)).phase


def initial_joint_angles(config: TrialConfig, init: InitialConditions) -> np.ndarray:
    """Start pose: the nominal serpenoid at the initial phase, A0 sin(ωs0 s - φ0) on the yaw
    joints (eq. 1 with Ωt(0) = φ0, the controllers' convention), or straight."""
    robot = config.robot
    joints = np.zeros(robot.n_modules)
    if config.initial_shape == "serpenoid":
        s = active_joint_arc_lengths(robot.n_modules)
        joints[active_joint_indices(robot.n_modules)] = config.initial_amplitude * np.sin(
            config.initial_omega_s * s - init.phase)
    elif config.initial_shape != "straight":
        raise ValueError(f"initial_shape must be 'serpenoid' or 'straight', not {config.initial_shape!r}")
    return joints


def build_world(config: TrialConfig, init: InitialConditions, timers: dict | None = None):
    """The world of a trial: relaxed body at the initial conditions among the pegs (cleared around it: "clear")."""
    from sim_world.world import SnakeWorld  # PyBullet only here

    robot = config.robot
    pose, axis = place_body(robot, init.center, init.heading, initial_joint_angles(config, init))
    pegs = make_field(config.pegs, config.seed, (0.0, 0.0), axis, 0.5 * robot.diameter)
    return SnakeWorld(robot, config.world, pose, pegs, config.pegs.radius, seed=config.seed, timers=timers)


def make_named_controller(config: TrialConfig, init: InitialConditions):
    """The controller API of head_planner.controller (raises ValueError on an unknown name)."""
    from head_planner.controller import make_controller

    kwargs = {"record": True} if config.record_controller else {}
    return make_controller(config.controller, joint_s=active_joint_arc_lengths(config.robot.n_modules),
                           initial_phase=init.phase, overrides=config.overrides, **kwargs)


def run_trial(config: TrialConfig, controller=None, timers: dict | None = None) -> TrialResult:
    """Run one trial to its time limit or until the front half has left the pegs.

    `controller` defaults to `make_controller(config.controller, ...)`; any object with
    `omega_t` and `step(angles, torques, t, dt)` will do. `timers`, if given, collects
    wall time per part (PyBullet calls, controller) for `snake bench world`.
    """
    wall0 = time.perf_counter()
    init = initial_conditions(config)
    ctrl = controller if controller is not None else make_named_controller(config, init)
    step_controller = ctrl.step
    if timers is not None:
        from sim_world.world import timed

        step_controller = timed(ctrl.step, timers, "controller step")
    from sim_world.loop import in_process_source, run_loop  # the loop `snake world` runs too

    source = in_process_source(step_controller, config.robot, config.control_dt)
    result = run_loop(config, init, source, ctrl.omega_t, timers=timers, wall0=wall0)
    if config.record_controller and hasattr(ctrl, "trace"):
        result.controller_trace = ctrl.trace()
    return result
