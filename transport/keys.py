"""The key-expression space of one robot, in one place.

Every key is ``snake/<robot>/...``: two robots on one network share nothing
but the ``snake`` prefix, so no wildcard built here for one robot can match a
key of another (tests check it with ``zenoh.KeyExpr.intersects``). Code
elsewhere builds keys with these functions and never types a key string.

Layout (see PROTOCOL.md for publishers, subscribers, rates and QoS)::

    snake/<robot>/head/shape                 head -> modules   ShapeState
    snake/<robot>/head/cpg                   head -> modules   CpgFeedback (CPG controllers)
    snake/<robot>/head/status                head -> tools     HeadStatus
    snake/<robot>/module/<i>/feedback        module -> head    ModuleFeedback
    snake/<robot>/module/<i>/neighbor        module -> i-1,i+1 NeighborPhase
    snake/<robot>/module/<i>/command         module -> world   MotorCommand
    snake/<robot>/world/encoders             world -> modules  EncoderReading
    snake/<robot>/world/clock                world -> all      ClockTick
    snake/<robot>/alive/<role>/<id>          liveliness tokens (no payload)
"""
from __future__ import annotations

import re
from dataclasses import dataclass

PREFIX = "snake"
MAX_INDEX = 255
ROBOT_PATTERN = re.compile(r"[a-z0-9_-]{1,32}")
IDENT_PATTERN = ROBOT_PATTERN

ROLES = ("head", "standby", "module", "world", "tool")

# Stream names: the last chunk of a data key (also the names PROTOCOL.md uses).
SHAPE = "shape"
CPG = "cpg"
STATUS = "status"
FEEDBACK = "feedback"
NEIGHBOR = "neighbor"
COMMAND = "command"
ENCODERS = "encoders"
CLOCK = "clock"
ALIVE = "alive"

HEAD_STREAMS = (SHAPE, CPG, STATUS)
MODULE_STREAMS = (FEEDBACK, NEIGHBOR, COMMAND)
WORLD_STREAMS = (ENCODERS, CLOCK)
STREAMS = HEAD_STREAMS + MODULE_STREAMS + WORLD_STREAMS


class BadKey(ValueError):
    """A robot name, index, role or key that is not part of our key space."""


def robot_name(name: str) -> str:
    """Return ``name`` if it is a valid robot name ([a-z0-9_-], 1..32 chars), else raise."""
    if not isinstance(name, str) or not ROBOT_PATTERN.fullmatch(name):
        raise BadKey(f"invalid robot name {name!r}: use 1-32 of [a-z0-9_-]")
    return name


def module_index(index: object) -> int:
    """Return ``index`` if it is a module index 0..255 (not a bool), else raise."""
    if type(index) is not int or not 0 <= index <= MAX_INDEX:
        raise BadKey(f"invalid module index {index!r}: an int 0..{MAX_INDEX}")
    return index


def _base(robot: str) -> str:
    return f"{PREFIX}/{robot_name(robot)}"


def head_shape(robot: str) -> str:
    return f"{_base(robot)}/head/{SHAPE}"


def head_cpg(robot: str) -> str:
    return f"{_base(robot)}/head/{CPG}"


def head_status(robot: str) -> str:
    return f"{_base(robot)}/head/{STATUS}"


def module_feedback(robot: str, index: int) -> str:
    return f"{_base(robot)}/module/{module_index(index)}/{FEEDBACK}"


def module_neighbor(robot: str, index: int) -> str:
    return f"{_base(robot)}/module/{module_index(index)}/{NEIGHBOR}"


def module_command(robot: str, index: int) -> str:
    return f"{_base(robot)}/module/{module_index(index)}/{COMMAND}"


def world_encoders(robot: str) -> str:
    return f"{_base(robot)}/world/{ENCODERS}"


def world_clock(robot: str) -> str:
    return f"{_base(robot)}/world/{CLOCK}"


def alive(robot: str, role: str, ident: str | int) -> str:
    """Liveliness token key of one process; modules use their index as id."""
    if role not in ROLES:
        raise BadKey(f"invalid role {role!r}: one of {', '.join(ROLES)}")
    return f"{_base(robot)}/{ALIVE}/{role}/{_ident(role, ident)}"


def _ident(role: str, ident: str | int) -> str:
    if role == "module":
        return str(module_index(ident))
    if not isinstance(ident, str) or not IDENT_PATTERN.fullmatch(ident):
        raise BadKey(f"invalid process id {ident!r}: use 1-32 of [a-z0-9_-]")
    return ident


# -- wildcards for subscribers ------------------------------------------------

def all_module_stream(robot: str, stream: str) -> str:
    """Every module's key of one stream, e.g. all feedback: ``.../module/*/feedback``."""
    if stream not in MODULE_STREAMS:
        raise BadKey(f"not a module stream: {stream!r}")
    return f"{_base(robot)}/module/*/{stream}"


def all_feedback(robot: str) -> str:
    return all_module_stream(robot, FEEDBACK)


def all_neighbor(robot: str) -> str:
    return all_module_stream(robot, NEIGHBOR)


def all_commands(robot: str) -> str:
    return all_module_stream(robot, COMMAND)


def all_alive(robot: str, role: str | None = None) -> str:
    """Liveliness tokens of every process, or of one role."""
    if role is None:
        return f"{_base(robot)}/{ALIVE}/*/*"
    if role not in ROLES:
        raise BadKey(f"invalid role {role!r}")
    return f"{_base(robot)}/{ALIVE}/{role}/*"


def everything(robot: str) -> str:
    """The whole key space of one robot (recording, status tools)."""
    return f"{_base(robot)}/**"


# -- parsing ------------------------------------------------------------------

@dataclass(frozen=True)
class KeyInfo:
    """What a concrete key says: whose robot, which stream, which sender.

    ``role`` is the publishing role (head, module, world, or the token's role
    for ``alive``); ``index`` is the module index where the key carries one;
    ``ident`` is a liveliness token's id as text.
    """

    robot: str
    stream: str
    role: str
    index: int | None = None
    ident: str | None = None


_INDEX_TEXT = re.compile(r"0|[1-9][0-9]{0,2}")


def _parse_index(text: str) -> int:
    if not _INDEX_TEXT.fullmatch(text) or int(text) > MAX_INDEX:
        raise BadKey(f"bad module index chunk {text!r}")
    return int(text)


def parse(key: str, robot: str | None = None) -> KeyInfo:
    """Parse a concrete key of our space; raise BadKey on anything else.

    With ``robot`` given, a key of another robot is rejected too, so a
    subscriber never acts on a foreign robot's data even if a wildcard were
    too wide.
    """
    if not isinstance(key, str):
        raise BadKey(f"key must be str, got {type(key).__name__}")
    parts = key.split("/")
    if len(parts) < 4 or parts[0] != PREFIX:
        raise BadKey(f"not a snake key: {key!r}")
    name = parts[1]
    if not ROBOT_PATTERN.fullmatch(name):
        raise BadKey(f"bad robot name in key {key!r}")
    if robot is not None and name != robot:
        raise BadKey(f"key {key!r} belongs to robot {name!r}, not {robot!r}")
    kind, rest = parts[2], parts[3:]
    if kind == "head" and len(rest) == 1 and rest[0] in HEAD_STREAMS:
        return KeyInfo(name, rest[0], "head")
    if kind == "world" and len(rest) == 1 and rest[0] in WORLD_STREAMS:
        return KeyInfo(name, rest[0], "world")
    if kind == "module" and len(rest) == 2 and rest[1] in MODULE_STREAMS:
        return KeyInfo(name, rest[1], "module", index=_parse_index(rest[0]))
    if kind == ALIVE and len(rest) == 2 and rest[0] in ROLES:
        role, ident = rest
        if role == "module":
            return KeyInfo(name, ALIVE, role, index=_parse_index(ident), ident=ident)
        if IDENT_PATTERN.fullmatch(ident):
            return KeyInfo(name, ALIVE, role, ident=ident)
    raise BadKey(f"malformed snake key: {key!r}")
