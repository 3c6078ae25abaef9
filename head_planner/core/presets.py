"""The named controllers of the paper's comparison and their parameters (no numpy: modules read it).

Overrides are checked here, before any process starts: every value must have its
field's type (a finite number, a string, a list of names, a pair of numbers, a
nested object of numbers), and the values that reach the head's broadcast must lie
in the ranges the ShapeState schema accepts (transport/messages.py; the caller hands
them in, ``check_broadcast_ranges``). A bad one is a ``ValueError`` with a one-line reason.
"""
from __future__ import annotations

import dataclasses
import math
from typing import Any, Mapping, Optional

from head_planner.core.admittance import Admittance
from head_planner.core.params import CPGParams, ShapeParams, WaveParams

_SPATIAL = frozenset({"amplitude", "omega_s"})
#: Each compliant controller of Fig. 6 ships the best gains of its `snake bench tune` study on the paper board
#: (30 trials of 40 tuning seeds, docs/results.md, "Tuning"), rounded to 4 digits. amp-wave-phase's:
#: stiff spatial parameters (K 24 and 1.8), a soft phase (K 1.2 at ωn 3.1 rad/s, ζ 0.6) that winds up
#: far behind a jam and returns within 2 s of a release.
_AMP_WAVE_PHASE_GAINS = {"amplitude_gains": Admittance(mass=6.351, damping=36.62, stiffness=24.13),
                         "omega_s_gains": Admittance(mass=0.3602, damping=1.526, stiffness=1.760),
                         "phase_gains": Admittance(mass=0.1268, damping=0.4708, stiffness=1.194)}
#: amp's and amp-wave's studies found the same shape: a stiff amplitude (K 22 and 14), ωs as stiff as
#: amp-wave-phase's. gaussian-amp, not in the comparison, has amp's gains (it differs only in the basis).
_AMP_GAINS = {"amplitude_gains": Admittance(mass=1.003, damping=20.90, stiffness=22.34)}
_AMP_WAVE_GAINS = {"amplitude_gains": Admittance(mass=2.440, damping=26.74, stiffness=13.54),
                   "omega_s_gains": Admittance(mass=0.3641, damping=1.369, stiffness=1.882)}
_PRESETS: dict[str, tuple[type, dict[str, Any]]] = {
    "serpenoid": (ShapeParams, {"basis": "global", "compliant": frozenset()}),
    "amp": (ShapeParams, {"basis": "halfwave", "compliant": frozenset({"amplitude"}), "steepness": 23.41,
                          **_AMP_GAINS}),
    "amp-wave": (ShapeParams, {"basis": "halfwave", "compliant": _SPATIAL, "steepness": 15.29, **_AMP_WAVE_GAINS}),
    "amp-wave-phase": (ShapeParams, {"basis": "halfwave", "compliant": _SPATIAL | {"phase"}, "steepness": 28.49,
                                     **_AMP_WAVE_PHASE_GAINS}),
    "central": (ShapeParams, {"basis": "global", "compliant": _SPATIAL | {"phase"},
                              "amplitude_gains": Admittance(mass=2.714, damping=18.53, stiffness=13.04),
                              "omega_s_gains": Admittance(mass=0.2121, damping=1.278, stiffness=1.502),
                              "phase_gains": Admittance(mass=0.05367, damping=0.1895, stiffness=0.4222)}),
    "decentral": (ShapeParams, {"basis": "joint", "compliant": _SPATIAL | {"phase"}, "steepness": 200.0,
                                "amplitude_gains": Admittance(mass=4.854, damping=33.71, stiffness=15.44),
                                "omega_s_gains": Admittance(mass=0.09729, damping=0.6698, stiffness=0.5316),
                                "phase_gains": Admittance(mass=0.1532, damping=0.5634, stiffness=1.191)}),
    "gaussian-amp": (ShapeParams, {"basis": "gaussian", "compliant": frozenset({"amplitude"}), **_AMP_GAINS}),
    # The CPGs' gains are the best of their `snake bench tune` studies on the paper board, 30 trials
    # of 40 tuning seeds as amp-wave-phase's (docs/results.md, "Tuning").
    "cpg-central": (CPGParams, {"feedback": "central", "coupling": 3.552, "offset_feedback_gain": 0.6816,
                                "amplitude_feedback_gain": 0.03629,
                                "offset_gains": Admittance(mass=0.1287, damping=0.2104, stiffness=0.2739)}),
    "cpg-decentral": (CPGParams, {"feedback": "decentral", "coupling": 5.231, "offset_feedback_gain": 0.1967,
                                  "amplitude_feedback_gain": 0.01295,
                                  "offset_gains": Admittance(mass=0.07380, damping=0.1117, stiffness=0.1645)}),
}
CONTROLLER_NAMES = tuple(_PRESETS)

#: a wire field's range as its schema declares it: (lo, hi, lo_open), None for unbounded
WireRange = tuple[Optional[float], Optional[float], bool]


def _in_range(value: float, r: WireRange) -> bool:
    lo, hi, lo_open = r
    above = lo is None or (value > lo if lo_open else value >= lo)
    return above and (hi is None or value <= hi)


def _range_text(r: WireRange) -> str:
    lo, hi, lo_open = r
    return f"{'(' if lo_open or lo is None else '['}{'-inf' if lo is None else f'{lo:g}'}, " \
           f"{'inf' if hi is None else f'{hi:g}'}]"


def _number(value: Any, what: str) -> float:
    """A finite number (not a bool, a string or null), or ValueError."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"{what} must be a number, got {value!r}")
    if not math.isfinite(value):
        raise ValueError(f"{what} must be finite, got {value!r}")
    return float(value)


def _numbers_object(cls: type, value: Any, what: str) -> dict[str, float]:
    """A JSON object of numbers naming only ``cls``'s fields."""
    if not isinstance(value, dict):
        raise ValueError(f"{what} must be an object of numbers, got {value!r}")
    names = [f.name for f in dataclasses.fields(cls)]
    unknown = sorted(set(value) - set(names))
    if unknown:
        raise ValueError(f"{what} has no field {unknown[0]!r}; it has: {', '.join(names)}")
    return {k: _number(v, f"{what}.{k}") for k, v in value.items()}


def _coerce(field: dataclasses.Field, value: Any, what: str = "") -> Any:
    """Turn a JSON-ish override into the field's type (gains, frozensets, tuples, nested wave),
    or raise ValueError saying why it cannot be one."""
    what = what or field.name
    if field.name.endswith("_gains"):
        if isinstance(value, Admittance):
            return value
        return Admittance(**_numbers_object(Admittance, value, what))
    if field.name == "wave":
        if isinstance(value, WaveParams):
            return value
        return WaveParams(**_numbers_object(WaveParams, value, what))
    if field.name == "compliant":
        if isinstance(value, (str, dict)) or not isinstance(value, (list, tuple, set, frozenset)) \
                or not all(isinstance(v, str) for v in value):
            raise ValueError(f"{what} must be a list of parameter names, got {value!r}")
        return frozenset(value)
    if field.name.endswith("_bounds"):
        if not isinstance(value, (list, tuple)) or len(value) != 2:
            raise ValueError(f"{what} must be a pair [lo, hi] of numbers, got {value!r}")
        lo, hi = (_number(v, what) for v in value)
        if not lo <= hi:
            raise ValueError(f"{what} must have lo <= hi, got {value!r}")
        return lo, hi
    if field.name in ("basis", "feedback"):
        if not isinstance(value, str):
            raise ValueError(f"{what} must be a string, got {value!r}")
        return value
    return _number(value, what)


def check_broadcast_ranges(name: str, params: ShapeParams | CPGParams, ranges: Mapping[str, WireRange]) -> None:
    """The values a head broadcasts must pass the ShapeState schema: ValueError here if one cannot.

    ``ranges``: ShapeState field -> its wire range (head_planner.process.broadcast_ranges reads
    them from transport/messages.py; the core imports nothing outside itself).
    """
    wave = params.wave
    checks: list[tuple[str, float, str]] = [("wave.amplitude", wave.amplitude, "amplitude"),
                                           ("wave.omega_s", wave.omega_s, "omega_s"),
                                           ("wave.offset", wave.offset, "offset")]
    if isinstance(params, ShapeParams):
        checks += [("steepness", params.steepness, "steepness"),
                   ("gaussian_width", params.gaussian_width, "gaussian_width"),
                   ("amplitude_bounds", params.amplitude_bounds[1], "amplitude"),
                   ("omega_s_bounds", params.omega_s_bounds[1], "omega_s")]
    for label, value, wire in checks:
        if wire in ranges and not _in_range(value, ranges[wire]):
            raise ValueError(f"{name}.{label} = {value:g} is outside {_range_text(ranges[wire])}, "
                             f"the range of ShapeState.{wire}")


def controller_params(name: Any, overrides: Any = None, initial_phase: Any = 0.0,
                      ranges: Mapping[str, WireRange] | None = None) -> ShapeParams | CPGParams:
    """The parameters of a named controller, with validated overrides (ValueError with a one-line reason);
    with ``ranges``, also the wire ranges of what a head broadcasts (check_broadcast_ranges)."""
    if not isinstance(name, str) or name not in _PRESETS:
        raise ValueError(f"unknown controller {name!r}; choose from: {', '.join(CONTROLLER_NAMES)}")
    if overrides is not None and not isinstance(overrides, dict):
        raise ValueError(f"overrides must be a JSON object, got {overrides!r}")
    cls, preset = _PRESETS[name]
    fields = {f.name: f for f in dataclasses.fields(cls)}
    values = dict(preset, initial_phase=_number(initial_phase, "initial_phase"))
    for key, value in (overrides or {}).items():
        if key not in fields:
            raise ValueError(f"controller {name!r} has no parameter {key!r}; it has: {', '.join(sorted(fields))}")
        try:
            values[key] = _coerce(fields[key], value, f"{name}.{key}")
        except TypeError as err:
            raise ValueError(f"bad value for {name}.{key}: {err}") from None
        except ValueError as err:
            reason = str(err).splitlines()[0]
            raise ValueError(reason if reason.startswith(f"{name}.") else f"{name}.{key}: {reason}") from None
    try:
        params = cls(**values)
    except (TypeError, ValueError) as err:
        raise ValueError(f"controller {name!r}: {str(err).splitlines()[0]}") from None
    if ranges is not None:
        check_broadcast_ranges(name, params, ranges)
    return params
