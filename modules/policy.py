"""What a module does when its inputs are late: pure functions of ages, ``now`` given.

Shape state late: dead-reckon the travelling wave (the module-side function
advances it from the state's own time) for ``shape_grace`` seconds, then
safe-stop. Encoders late: safe-stop at once (no measurement, no control).
A safe stop holds the angle latched when it began, or goes limp (no torque:
the joint follows the environment), as the deployment chooses (``STOP_MODES``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

OK, DEAD_RECKONING, SAFE_STOP, STALE_ENCODERS, STARTING = (
    "ok", "dead_reckoning", "safe_stop", "stale_encoders", "starting")
HOLDING = frozenset({SAFE_STOP, STALE_ENCODERS, STARTING})
#: what a safe stop does: hold the latched angle, or go limp (starting always holds)
STOP_MODES = ("hold", "limp")
STOPPED = frozenset({SAFE_STOP, STALE_ENCODERS})


@dataclass(frozen=True)
class Deadlines:
    """Input ages (s) past which a module changes what it does."""

    shape_late: float = 0.0075  # older than this: dead reckoning (1.5 periods at 200 Hz)
    shape_grace: float = 0.25  # dead reckoning this long, then safe stop
    encoder_timeout: float = 0.05  # encoders older than this: safe stop


def module_status(shape_age: float, encoder_age: float, deadlines: Deadlines, needs_shape: bool = True) -> str:
    """The module's status from the ages of its inputs (inf = never received)."""
    if not encoder_age <= deadlines.encoder_timeout:
        return STALE_ENCODERS
    if not needs_shape:
        return OK
    if math.isinf(shape_age):
        return STARTING
    if shape_age > deadlines.shape_grace:
        return SAFE_STOP
    if shape_age > deadlines.shape_late:
        return DEAD_RECKONING
    return OK


def hold_angle(status: str, previous_status: str, latched: float | None, output_angle: float | None,
               last_command: float) -> float | None:
    """The angle a holding module keeps: latched on entering the hold, None when not holding.

    Latched from the joint's own angle when it is known (encoders fresh), else
    from the last command, so a hold never chases a pushed or unknown angle.
    """
    if status not in HOLDING:
        return None
    if latched is not None and previous_status in HOLDING:
        return latched
    if status != STALE_ENCODERS and output_angle is not None:
        return output_angle
    return last_command


def command_mode(status: str, stop_mode: str) -> str:
    """The motor mode for a status: position while controlling, else hold, or limp in a safe stop."""
    if status not in HOLDING:
        return "position"
    return "limp" if stop_mode == "limp" and status in STOPPED else "hold"
