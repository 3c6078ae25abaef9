"""One trial of the paper's experiment: its config, its start, the per-tick loop and the metrics.

In one process (`run_trial`) the named controller is driven only through
`ctrl.step(angles, torques, t, dt)` on the active (yaw) joints, the head/module
composition the distributed system also runs. Per control tick: read encoders ->
tau_ext per module -> ctrl.step -> motor commands (pitch modules hold 0) -> physics
for one control period.

`run_trial` and `snake world` (distributed) run the same loop (`run_loop`), so a
distributed lockstep run steps the very same physics: the only difference is the
`CommandSource`, which turns tick k's encoder reading into the motor commands to
apply (in-process: the controller's step and the SEA torque; in `snake world`:
publish the encoders, wait for the modules' commands).

Imports PyBullet only inside the functions that build a world.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field, asdict, replace
from typing import TYPE_CHECKING, Any, Callable

import numpy as np

from head_planner.body import active_joint_arc_lengths, active_joint_indices
from modules.sea import sea_external_torque
from sim_world.boards import DEFAULT_BOARD, board as named_board, board_name
from sim_world.metrics import (MetricParams, arc_length, cycles_per_meter, jam_runs, load_summary, nominal_cycles,
                               smooth_path)
from sim_world.geometry import Pose, body_core, place_body
from sim_world.params import RobotParams, WorldParams
from sim_world.pegs import PegParams, outer_radius, outside, peg_field, settle_pegs

if TYPE_CHECKING:
    from sim_world.world import EncoderReading, SnakeWorld

#: (tick, encoder reading) -> motor commands of every module (rad), or None to stop the run here
CommandSource = Callable[[int, "EncoderReading"], "np.ndarray | None"]


@dataclass(frozen=True)
class TrialConfig:
    """Everything that defines a trial; the same config gives the same numbers.

    The default pegs and world are the "paper" board (sim_world.boards); `trial_config`
    builds the config of a named board.
    """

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
    #: the body starts relaxed in a serpenoid A sin(ωs s - φ0) whose amplitude and spatial
    #: frequency are drawn uniformly within ± shape_spread (relative) of the nominal
    #: A0 = π/4, ωs0 = 3π; the controllers start from the nominal wave at φ0
    initial_amplitude: float = np.pi / 4
    initial_omega_s: float = 3 * np.pi
    shape_spread: float = 0.25


@dataclass(frozen=True)
class InitialConditions:
    center: tuple[float, float]  # m, mid-body start point (the field is centred at the origin)
    heading: float  # rad, direction the body's mean axis points (head forward)
    phase: float  # rad, initial phase handed to the controller
    amplitude: float  # rad, of the initial body shape
    omega_s: float  # rad per body length, of the initial body shape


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
    board: str | None = None  # the named board of the pegs and friction, None if custom
    mu_peg: float = 0.0
    outer_radius: float = 0.0  # m, the boundary the front half escapes through (outermost peg)
    #: |tau_ext| of the active joints over every control tick, N*m (metrics.load_summary)
    loads: dict = field(default_factory=dict)
    excursions: dict | None = None  # ctrl.excursions() of a controller that has it

    def to_json(self) -> dict[str, Any]:
        """Plain JSON-able dict (lists, floats)."""
        return {
            "controller": self.controller, "seed": self.seed,
            "cycles_per_meter": self.cycles_per_meter, "distance_m": self.distance_m,
            "cycles": self.cycles, "sim_time_s": self.sim_time_s, "wall_time_s": self.wall_time_s,
            "escaped": self.escaped, "jams": self.jams, "jammed_cycles": self.jammed_cycles,
            "unstable": self.unstable,
            "initial": asdict(self.initial),
            "pegs": {"board": self.board, "kind": self.pegs_kind, "radius": self.peg_radius,
                     "field_radius": self.field_radius, "outer_radius": self.outer_radius,
                     "mu_peg": self.mu_peg, "count": int(len(self.pegs_xy))},
            "loads": dict(self.loads),
            "excursions": None if self.excursions is None else {k: float(v) for k, v in self.excursions.items()},
            "trajectory": {"t": self.trajectory_t.tolist(), "x": self.trajectory_xy[:, 0].tolist(),
                           "y": self.trajectory_xy[:, 1].tolist()},
        }


def initial_conditions(config: TrialConfig) -> InitialConditions:
    """Random start from the seed alone: position within `position_jitter` of the centre,
    any heading, any phase, and the body's amplitude and spatial frequency within
    ± `shape_spread` of the nominal. The pegs make room for it (`build_world`)."""
    rng = np.random.default_rng([config.seed, 0x51A])
    r, a = config.position_jitter * np.sqrt(rng.uniform()), rng.uniform(0.0, 2.0 * np.pi)
    heading, phase = rng.uniform(0.0, 2.0 * np.pi), rng.uniform(0.0, 2.0 * np.pi)
    amplitude, omega_s = config.shape_spread * rng.uniform(-1.0, 1.0, size=2)
    return InitialConditions(center=(float(r * np.cos(a)), float(r * np.sin(a))), heading=float(heading),
                             phase=float(phase), amplitude=float(config.initial_amplitude * (1.0 + amplitude)),
                             omega_s=float(config.initial_omega_s * (1.0 + omega_s)))


def trial_config(seed: int, pegs: str | None = None, spacing: float | None = None, modules: int | None = None,
                 board: str = DEFAULT_BOARD, **fields) -> TrialConfig:
    """The TrialConfig of a run's flags, as every process builds it: the named board, its
    peg kind and spacing overridden if given, the module count."""
    chosen = named_board(board)
    peg_params = chosen.pegs if pegs is None else replace(chosen.pegs, kind=pegs)
    if spacing is not None:
        peg_params = replace(peg_params, spacing=spacing)
    robot = RobotParams() if modules in (None, RobotParams().n_modules) else RobotParams(n_modules=modules)
    return TrialConfig(seed=seed, pegs=peg_params, world=fields.pop("world", chosen.world), robot=robot, **fields)


def start_phase(seed: int, pegs: str | None = None, spacing: float | None = None, modules: int | None = None,
                board: str = DEFAULT_BOARD) -> float:
    """The initial phase of a trial's start pose: what a launcher hands the head and the modules."""
    return initial_conditions(trial_config(seed, pegs, spacing, modules, board)).phase


def initial_joint_angles(config: TrialConfig, init: InitialConditions) -> np.ndarray:
    """Start pose: the drawn serpenoid at the initial phase, A sin(ωs s - φ0) on the yaw
    joints (eq. 1 with Ωt(0) = φ0, the controllers' convention), pitch joints straight."""
    robot = config.robot
    joints = np.zeros(robot.n_modules)
    s = active_joint_arc_lengths(robot.n_modules)
    joints[active_joint_indices(robot.n_modules)] = init.amplitude * np.sin(init.omega_s * s - init.phase)
    return joints


def start_pegs(config: TrialConfig, init: InitialConditions) -> tuple[Pose, np.ndarray]:
    """The start pose and the pegs once the body is put down there (pegs.settle_pegs)."""
    robot = config.robot
    pose, axis = place_body(robot, init.center, init.heading, initial_joint_angles(config, init))
    radius = 0.5 * robot.diameter
    pegs = peg_field(config.pegs, config.seed, (0.0, 0.0), radius)
    return pose, settle_pegs(pegs, body_core(axis, radius), radius, config.pegs.radius)


def build_world(config: TrialConfig, init: InitialConditions, timers: dict | None = None) -> SnakeWorld:
    """The world of a trial: the relaxed body at the initial conditions among the settled pegs."""
    from sim_world.world import SnakeWorld  # PyBullet only here

    pose, pegs = start_pegs(config, init)
    return SnakeWorld(config.robot, config.world, pose, pegs, config.pegs.radius, seed=config.seed, timers=timers)


def in_process_source(step_controller: Callable[..., Any], robot: RobotParams, dt: float) -> CommandSource:
    """The in-process controller as a command source: pitch modules hold 0 (straight)."""
    active = active_joint_indices(robot.n_modules)
    command = np.zeros(robot.n_modules)

    def source(tick: int, enc: EncoderReading) -> np.ndarray:
        tau_ext = sea_external_torque(enc.motor, enc.output, robot.k_spring)
        command[active] = np.asarray(step_controller(enc.output[active], tau_ext[active], enc.t, dt), dtype=float)
        return command

    return source


def column_mean(values: list[float]) -> float:
    """The mean numpy's `mean(axis=0)` gives for one column of a C-ordered array, in plain floats: a
    left-to-right sum (numpy sums pairwise only along the fast axis), over the count."""
    total = values[0]
    for value in values[1:]:
        total += value
    return total / len(values)


#: a distance below this fraction of a threshold is below it whatever the rounding of np.hypot
_CLEARLY_BELOW = 0.999


def run_loop(config: TrialConfig, init: InitialConditions, source: CommandSource, omega_t: float,
             timers: dict | None = None, wall0: float | None = None, trace: dict | None = None,
             on_tick: Callable[[SnakeWorld, int, np.ndarray], None] | None = None) -> TrialResult:
    """Step the trial's world to its time limit, an escape, or a None command; return its TrialResult.

    An escape: every marker of the front half beyond the outermost peg. The loads are
    |tau_ext| of the active joints from each tick's encoder reading. `on_tick(world,
    tick, markers)` runs after each physics step (progress lines).
    """
    wall0 = time.perf_counter() if wall0 is None else wall0
    robot, dt = config.robot, config.control_dt
    n_front = robot.n_modules // 2
    active = active_joint_indices(robot.n_modules)
    n_ticks = int(round(config.duration / dt))
    sample_every = max(1, int(round(1.0 / (config.trajectory_rate * dt))))
    snapshot_every = max(1, int(round(config.snapshot_period / dt)))
    means, snapshots, escaped, unstable = [], [], False, False
    blowup_ticks = max(1, int(round(config.metrics.blowup_window / dt)))
    blowup_step = config.metrics.blowup_speed * blowup_ticks * dt
    # the per-tick checks in plain floats; np.hypot decides only what these cannot rule out
    blowup_quick2 = (_CLEARLY_BELOW * blowup_step) ** 2
    deflection = np.zeros((n_ticks, robot.n_modules))  # output - motor per tick, rad (the active ones count)
    ticks = 0
    with build_world(config, init, timers) as world:
        pegs_xy = world.pegs_xy
        boundary = outer_radius(pegs_xy)
        escape_quick2 = (_CLEARLY_BELOW * boundary) ** 2
        check_escape = config.stop_on_escape and len(pegs_xy) > 0
        markers = world.marker_positions()
        xs, ys = world.marker_lists()
        means.append((column_mean(xs), column_mean(ys)))
        snapshots.append((0.0, markers))
        for tick in range(n_ticks):
            enc = world.read_encoders()
            command = source(tick, enc)
            if command is None:
                break
            np.subtract(enc.output, enc.motor, out=deflection[tick])
            ticks = tick + 1
            world.write_motor_commands(command)
            world.step(dt)
            xs, ys = world.marker_lists()
            means.append((column_mean(xs), column_mean(ys)))
            if on_tick is not None:
                on_tick(world, tick, world.marker_positions())
            if (tick + 1) % snapshot_every == 0:
                snapshots.append((world.t, world.marker_positions()))
            if len(means) > blowup_ticks:
                (x1, y1), (x0, y0) = means[-1], means[-1 - blowup_ticks]
                dx, dy = x1 - x0, y1 - y0
                if not dx * dx + dy * dy < blowup_quick2 and np.hypot(dx, dy) > blowup_step:  # NaN: to np.hypot
                    unstable = True
                    break
            if check_escape and not any(x * x + y * y < escape_quick2 for x, y in zip(xs[:n_front], ys[:n_front])):
                if np.all(outside(world.marker_positions()[:n_front], (0.0, 0.0), boundary)):
                    escaped = True
                    break
        sim_time = world.t
        snapshots.append((sim_time, world.marker_positions()))
    path = np.array(means)
    samples_per_cycle = int(round(2.0 * np.pi / omega_t / dt))
    smoothed = smooth_path(path, samples_per_cycle)
    distance = arc_length(smoothed)
    # an unstable run counts as stuck from the blow-up to its time limit
    cycles = nominal_cycles(omega_t, config.duration if unstable else sim_time)
    jams, jammed = jam_runs(smoothed, samples_per_cycle, config.metrics)
    t = np.arange(len(path)) * dt
    return TrialResult(
        controller=config.controller, seed=config.seed,
        cycles_per_meter=cycles_per_meter(cycles, distance), distance_m=distance, cycles=cycles,
        sim_time_s=sim_time, wall_time_s=time.perf_counter() - wall0, escaped=escaped,
        jams=jams, jammed_cycles=jammed, initial=init, pegs_kind=config.pegs.kind,
        pegs_xy=pegs_xy, peg_radius=config.pegs.radius, field_radius=config.pegs.field_radius,
        trajectory_t=t[::sample_every], trajectory_xy=path[::sample_every],
        snapshots=snapshots, controller_trace=trace, unstable=unstable,
        board=board_name(config.pegs, config.world), mu_peg=config.world.mu_peg, outer_radius=boundary,
        loads=load_summary(robot.k_spring * np.abs(deflection[:ticks][:, active])),
    )


def make_named_controller(config: TrialConfig, init: InitialConditions):
    """The controller API of head_planner.controller (raises ValueError on an unknown name)."""
    from head_planner.controller import make_controller

    kwargs = {"record": True} if config.record_controller else {}
    return make_controller(config.controller, joint_s=active_joint_arc_lengths(config.robot.n_modules),
                           initial_phase=init.phase, overrides=config.overrides, **kwargs)


def run_trial(config: TrialConfig, controller=None, timers: dict | None = None) -> TrialResult:
    """Run one trial to its time limit or until the front half has left the pegs'
    outer boundary (run_loop).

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
    source = in_process_source(step_controller, config.robot, config.control_dt)
    result = run_loop(config, init, source, ctrl.omega_t, timers=timers, wall0=wall0)
    if config.record_controller and hasattr(ctrl, "trace"):
        result.controller_trace = ctrl.trace()
    excursions = getattr(ctrl, "excursions", None)
    result.excursions = excursions() if callable(excursions) else None
    return result
