"""The per-tick loop of a trial, with the controller behind one hook, and the metrics after it.

`run_trial` (in-process) and `snake world` (distributed) run this same code, so a
distributed lockstep run steps the very same physics: the only difference is
the `CommandSource`, which turns tick k's encoder reading into the motor
commands to apply (in-process: the controller's step and the SEA torque; in
`snake world`: publish the encoders, wait for the modules' commands).
"""
from __future__ import annotations

import time
from typing import Callable

import numpy as np

from head_planner.body import active_joint_indices
from modules.sea import sea_external_torque
from sim_world.boards import board_name
from sim_world.metrics import arc_length, cycles_per_meter, jam_runs, load_summary, nominal_cycles, smooth_path
from sim_world.pegs import outer_radius, outside

#: (tick, encoder reading) -> motor commands of every module (rad), or None to stop the run here
CommandSource = Callable[[int, object], "np.ndarray | None"]


def in_process_source(step_controller, robot, dt: float) -> CommandSource:
    """The in-process controller as a command source: pitch modules hold 0 (straight)."""
    active = active_joint_indices(robot.n_modules)
    command = np.zeros(robot.n_modules)

    def source(tick: int, enc) -> np.ndarray:
        tau_ext = sea_external_torque(enc.motor, enc.output, robot.k_spring)
        command[active] = np.asarray(step_controller(enc.output[active], tau_ext[active], enc.t, dt), dtype=float)
        return command

    return source


def run_loop(config, init, source: CommandSource, omega_t: float, timers: dict | None = None,
             wall0: float | None = None, trace: dict | None = None,
             on_tick: Callable[[object, int, np.ndarray], None] | None = None):
    """Step the trial's world to its time limit, an escape, or a None command; return its TrialResult.

    An escape: every marker of the front half beyond the outermost peg. The loads are
    |tau_ext| of the active joints from each tick's encoder reading. `on_tick(world,
    tick, markers)` runs after each physics step (progress lines).
    """
    from sim_world.trial import TrialResult, build_world  # PyBullet only here

    wall0 = time.perf_counter() if wall0 is None else wall0
    robot, dt = config.robot, config.control_dt
    front = np.arange(robot.n_modules // 2)
    active = active_joint_indices(robot.n_modules)
    n_ticks = int(round(config.duration / dt))
    sample_every = max(1, int(round(1.0 / (config.trajectory_rate * dt))))
    snapshot_every = max(1, int(round(config.snapshot_period / dt)))
    means, snapshots, escaped, unstable = [], [], False, False
    blowup_ticks = max(1, int(round(config.metrics.blowup_window / dt)))
    blowup_step = config.metrics.blowup_speed * blowup_ticks * dt
    deflection = np.zeros((n_ticks, len(active)))  # output - motor per tick, rad
    ticks = 0
    with build_world(config, init, timers) as world:
        pegs_xy = world.pegs_xy
        boundary = outer_radius(pegs_xy)
        markers = world.marker_positions()
        means.append(markers.mean(axis=0))
        snapshots.append((0.0, markers))
        for tick in range(n_ticks):
            enc = world.read_encoders()
            command = source(tick, enc)
            if command is None:
                break
            np.subtract(enc.output[active], enc.motor[active], out=deflection[tick])
            ticks = tick + 1
            world.write_motor_commands(command)
            world.step(dt)
            markers = world.marker_positions()
            means.append(markers.mean(axis=0))
            if on_tick is not None:
                on_tick(world, tick, markers)
            if (tick + 1) % snapshot_every == 0:
                snapshots.append((world.t, markers))
            if len(means) > blowup_ticks and np.hypot(*(means[-1] - means[-1 - blowup_ticks])) > blowup_step:
                unstable = True
                break
            if config.stop_on_escape and len(pegs_xy) and np.all(outside(markers[front], (0.0, 0.0), boundary)):
                escaped = True
                break
        sim_time = world.t
        snapshots.append((sim_time, markers))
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
        loads=load_summary(robot.k_spring * np.abs(deflection[:ticks])),
    )
