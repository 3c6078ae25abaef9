"""A module's control update, pure: (spec, state, inputs) -> (state, outputs).

No Zenoh, no clock: the process hands in the tick's encoder values, the
shape state to obey and the input ages, and publishes what comes out. The
setpoint is the controller core's module-side function (head_planner.core.module_side),
so a module process computes exactly what the in-process controller computes.
Nothing here imports numpy (tests/test_module_imports.py): a module computer's
memory is for its own loop.
"""
from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass, replace

import msgspec

from head_planner.core.cpg import (
    CentralFeedback, NeighborPhase, Oscillator, initial_oscillators, nominal_offset, uniform_spacing,
)
from head_planner.core.joints import active_arc_length_list, joint_arc_length
from head_planner.core.module_side import central_feedback, cpg_joint_update, joint_setpoint, plain_from_message, \
    quick_replace
from head_planner.core.params import CPGParams, ShapeParams
from head_planner.core.presets import controller_params
from modules.policy import HOLDING, OK, STOP_MODES, Deadlines, command_mode, hold_angle, module_status
from modules.sea import SeaParams, clamp_to_joint_range, sea_external_torque
from transport import messages

MAX_MODULES = messages.MAX_MODULES
JOINT_LIMIT = messages.JOINT_LIMIT  # rad: no command goes past it


@dataclass(frozen=True)
class ModuleSpec:
    """Who this module is: its joint, its controller, its neighbours, its deadlines."""

    index: int
    n_modules: int
    controller: str
    params: ShapeParams | CPGParams | None  # None: a pitch module, which holds 0
    s: float  # arc length of the joint
    active_position: int | None  # position among the active joints, None for pitch
    previous: int | None  # module index of the previous / next active joint (CPG neighbours)
    following: int | None
    dt: float
    sea: SeaParams = SeaParams()
    deadlines: Deadlines = Deadlines()
    stop_mode: str = "hold"  # safe stop: hold the latched angle, or limp

    @property
    def is_active(self) -> bool:
        return self.params is not None

    @property
    def is_cpg(self) -> bool:
        return isinstance(self.params, CPGParams)


def make_spec(index: int, n_modules: int, controller: str, overrides: dict | None = None,
              initial_phase: float = 0.0, rate: float = 200.0, sea: SeaParams = SeaParams(),
              deadlines: Deadlines = Deadlines(), stop_mode: str = "hold") -> ModuleSpec:
    """The spec of module ``index``; raises ValueError for an index, controller or override that cannot be."""
    if not 2 <= n_modules <= MAX_MODULES:
        raise ValueError(f"--modules must be 2..{MAX_MODULES}, got {n_modules}")
    if not 0 <= index < n_modules:
        raise ValueError(f"module index {index} does not exist on a robot of {n_modules} modules (0..{n_modules - 1})")
    if not (rate > 0 and math.isfinite(rate)):
        raise ValueError(f"--rate must be a positive number of Hz, got {rate}")
    if stop_mode not in STOP_MODES:
        raise ValueError(f"safe stop must be one of {STOP_MODES}, got {stop_mode!r}")
    if not (0 < deadlines.shape_late <= deadlines.shape_grace and deadlines.encoder_timeout > 0
            and deadlines.epoch_silence > 0 and all(map(math.isfinite, dataclasses.astuple(deadlines)))):
        raise ValueError(f"deadlines must be positive with shape_late <= shape_grace, got {deadlines}")
    params = controller_params(controller, overrides, initial_phase)  # validates even for pitch modules
    s = joint_arc_length(index, n_modules)
    if index % 2:
        return ModuleSpec(index, n_modules, controller, None, s, None, None, None, 1.0 / rate, sea, deadlines,
                          stop_mode)
    position = index // 2
    n_active = len(active_arc_length_list(n_modules))
    previous = index - 2 if position > 0 else None
    following = index + 2 if position + 1 < n_active else None
    return ModuleSpec(index, n_modules, controller, params, s, position, previous, following,
                      1.0 / rate, sea, deadlines, stop_mode)


class Inputs(msgspec.Struct, frozen=True):
    """One tick's inputs. Times in s on the module's control clock (sim time in lockstep).

    Inputs and Outputs are frozen Structs: made twice a period, they build 5x faster than frozen dataclasses."""

    t: float  # time of this tick (CPG start, feedback)
    shape_t: float  # controller time at which to evaluate the shape (the head's time base)
    motor: float  # motor-side encoder, rad
    output: float  # output-side encoder, rad
    shape: messages.ShapeState | messages.CpgFeedback | None  # the newest broadcast of the epoch followed
    shape_age: float  # s since that state (inf: none yet)
    encoder_age: float  # s since the encoders were read
    previous: NeighborPhase | None = None  # CPG neighbours' last messages (None: none / end of chain)
    following: NeighborPhase | None = None


@dataclass(frozen=True)
class State:
    status: str = "starting"
    hold: float | None = None
    last_command: float = 0.0
    oscillator: Oscillator | None = None
    core_shape: object = None  # the decoded core state of `shape_key`
    shape_key: tuple | None = None  # (sender, epoch, seq) of the state converted


class Outputs(msgspec.Struct, frozen=True):
    motor_angle: float  # command, rad, within the joint range
    mode: str  # position | hold | limp
    setpoint: float  # the controller's setpoint (the hold angle when holding)
    torque: float  # tau_ext, N*m
    status: str
    neighbor: NeighborPhase | None  # CPG: for the neighbours


def initial_neighbor_messages(spec: ModuleSpec, t0: float) -> dict[int, NeighborPhase]:
    """The neighbour messages of "tick -1" by module index, as the in-process controller starts them."""
    oscillators = _initial_oscillators(spec, t0)
    active = [2 * j for j in range(len(oscillators))]
    return {m: NeighborPhase(o.phase, 0.0, o.offset) for m, o in zip(active, oscillators)}


def _initial_oscillators(spec: ModuleSpec, t0: float) -> list[Oscillator]:
    assert isinstance(spec.params, CPGParams), "a CPG module's"
    return initial_oscillators(spec.params, active_arc_length_list(spec.n_modules), t0 - spec.dt)


def eps0(spec: ModuleSpec) -> float:
    assert isinstance(spec.params, CPGParams), "a CPG module's"
    return _nominal_offset(spec.params, spec.n_modules)


@functools.lru_cache(maxsize=8)
def _nominal_offset(params: CPGParams, n_modules: int) -> float:
    """ε0 of a robot, computed once: the module asks every tick."""
    return nominal_offset(params, uniform_spacing(active_arc_length_list(n_modules)))


def update(spec: ModuleSpec, state: State, inputs: Inputs) -> tuple[State, Outputs]:
    """One tick: torque, status, setpoint (module-side function), clamp, command."""
    torque = sea_external_torque(inputs.motor, inputs.output, spec.sea.k_spring)
    status = module_status(inputs.shape_age, inputs.encoder_age, spec.deadlines, needs_shape=spec.is_active)
    hold = hold_angle(status, state.status, state.hold, inputs.output, state.last_command)
    neighbor = None
    setpoint: float
    if status in HOLDING:
        assert hold is not None, "hold_angle latches an angle for every holding status"
        mode = command_mode(status, spec.stop_mode)
        # limp: no torque, the motor follows the joint (its angle is the command, clamped below)
        setpoint = inputs.output if mode == "limp" and status != "stale_encoders" else hold
    elif spec.params is None:
        setpoint, mode = 0.0, "position"  # pitch joints stay straight in planar gaits
    elif isinstance(spec.params, CPGParams):
        state, setpoint, neighbor = _cpg(spec, state, inputs, torque)
        mode = "position"
    else:
        assert isinstance(inputs.shape, messages.ShapeState), "an active module without a shape state is starting (HOLDING)"
        state = _with_core_shape(state, inputs.shape)
        setpoint, mode = joint_setpoint(state.core_shape, spec.params, spec.s, inputs.shape_t), "position"
    command = joint_command(setpoint, state.last_command, spec.sea.joint_limit)
    state = quick_replace(state, {"status": status, "hold": hold, "last_command": command})
    return state, Outputs(command, mode, float(setpoint), float(torque), status, neighbor)


def joint_command(setpoint: float, last_command: float, joint_limit: float = JOINT_LIMIT) -> float:
    """The motor command for a setpoint: within the joint limit (the tighter of the actuator's and
    transport.messages.JOINT_LIMIT, ±1.57 rad); a setpoint that is not finite (a numeric fault
    upstream, not an intent) keeps the last command."""
    limit = min(joint_limit, JOINT_LIMIT)
    if not math.isfinite(setpoint):
        setpoint = last_command if math.isfinite(last_command) else 0.0
    return clamp_to_joint_range(setpoint, limit)


def _with_core_shape(state: State, msg: messages.ShapeState) -> State:
    key = (msg.sender, msg.epoch, msg.seq, msg.tick)
    if key == state.shape_key:
        return state
    return quick_replace(state, {"core_shape": plain_from_message(msg), "shape_key": key})


def _cpg(spec: ModuleSpec, state: State, inputs: Inputs, torque: float) -> tuple[State, float, NeighborPhase]:
    params, position = spec.params, spec.active_position
    assert isinstance(params, CPGParams) and position is not None, "an active CPG module's"
    osc = state.oscillator
    if osc is None:
        osc = _initial_oscillators(spec, inputs.t)[position]
    e0 = eps0(spec)
    msg = inputs.shape
    central = central_feedback(msg) if isinstance(msg, messages.CpgFeedback) else CentralFeedback(e0, 0.0, 0.0)
    osc, setpoint, neighbor = cpg_joint_update(osc, params, e0, central, torque, inputs.output,
                                               inputs.previous, inputs.following, spec.dt)
    return replace(state, oscillator=osc), setpoint, neighbor


def is_ok(status: str) -> bool:
    return status == OK
