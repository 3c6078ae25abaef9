"""The stream table: which message type each key carries, who sends it, and its QoS.

One row per stream, so the recorder (one MCAP channel per key, a schema per
type), the fault injectors (a malformed payload on every key) and the
decoders all read the same table as PROTOCOL.md.
"""
from __future__ import annotations

from dataclasses import dataclass

from transport import keys
from transport.messages import (
    ClockTick, CpgFeedback, EncoderReading, HeadStatus, ModuleFeedback, MotorCommand, NeighborPhase, ShapeState,
)

CONTROL = "control"  # express, REAL_TIME priority, congestion DROP, latest value only
STATUS_QOS = "status"  # default priority, DROP, not express (batched), for humans and tools


@dataclass(frozen=True)
class Stream:
    """One stream of the protocol: its key's last chunk, type, direction, rate and QoS."""

    name: str
    message: type
    publisher: str
    subscribers: str
    rate: str
    qos: str
    per_module: bool


STREAMS = (
    Stream(keys.SHAPE, ShapeState, "head (active)", "every module, standby heads, recorder",
           "control rate (200 Hz realtime; once per tick in lockstep)", CONTROL, False),
    Stream(keys.CPG, CpgFeedback, "head (active, CPG controllers)", "every active module, standby heads, recorder",
           "control rate (200 Hz realtime; once per tick in lockstep)", CONTROL, False),
    Stream(keys.FEEDBACK, ModuleFeedback, "module i", "head(s), status, recorder",
           "control rate", CONTROL, True),
    Stream(keys.NEIGHBOR, NeighborPhase, "module i (CPG modes only)", "modules i-1 and i+1",
           "control rate", CONTROL, True),
    Stream(keys.COMMAND, MotorCommand, "module i", "world (or motor driver), recorder",
           "control rate", CONTROL, True),
    Stream(keys.ENCODERS, EncoderReading, "world", "every module, recorder",
           "world tick (200 Hz)", CONTROL, False),
    Stream(keys.CLOCK, ClockTick, "world (lockstep only)", "head, modules, recorder",
           "world tick", CONTROL, False),
    Stream(keys.STATUS, HeadStatus, "head (active and standby)", "status tool, launcher, standby heads",
           "10 Hz", STATUS_QOS, False),
)

_BY_NAME = {s.name: s for s in STREAMS}


def stream(name: str) -> Stream:
    """The row of one stream name (keys.SHAPE, keys.FEEDBACK, ...)."""
    return _BY_NAME[name]


def message_for_key(key: str, robot: str | None = None) -> type:
    """The message type a concrete key carries; raises keys.BadKey for liveliness or foreign keys."""
    info = keys.parse(key, robot)
    if info.stream not in _BY_NAME:
        raise keys.BadKey(f"{key!r} carries no message (liveliness token)")
    return _BY_NAME[info.stream].message


def concrete_keys(robot: str, n_modules: int) -> list[str]:
    """Every data key of a robot with ``n_modules`` modules (recorder, injectors)."""
    out: list[str] = []
    for s in STREAMS:
        if s.per_module:
            out += [_module_key(s.name, robot, i) for i in range(n_modules)]
        else:
            out.append(_single_key(s.name, robot))
    return out


def _module_key(name: str, robot: str, index: int) -> str:
    return {keys.FEEDBACK: keys.module_feedback, keys.NEIGHBOR: keys.module_neighbor,
            keys.COMMAND: keys.module_command}[name](robot, index)


def _single_key(name: str, robot: str) -> str:
    return {keys.SHAPE: keys.head_shape, keys.CPG: keys.head_cpg, keys.STATUS: keys.head_status,
            keys.ENCODERS: keys.world_encoders, keys.CLOCK: keys.world_clock}[name](robot)
