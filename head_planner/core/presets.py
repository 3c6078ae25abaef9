"""The named controllers of the paper's comparison and their parameters (no numpy: modules read it)."""
from __future__ import annotations

import dataclasses
from typing import Any

from head_planner.core.admittance import Admittance
from head_planner.core.params import CPGParams, ShapeParams, WaveParams

_SPATIAL = frozenset({"amplitude", "omega_s"})
_PRESETS: dict[str, tuple[type, dict[str, Any]]] = {
    "serpenoid": (ShapeParams, {"basis": "global", "compliant": frozenset()}),
    "amp": (ShapeParams, {"basis": "halfwave", "compliant": frozenset({"amplitude"}), "steepness": 23.5}),
    "amp-wave": (ShapeParams, {"basis": "halfwave", "compliant": _SPATIAL, "steepness": 40.9}),
    "amp-wave-phase": (ShapeParams, {"basis": "halfwave", "compliant": _SPATIAL | {"phase"}}),
    "central": (ShapeParams, {"basis": "global", "compliant": _SPATIAL | {"phase"}}),
    "decentral": (ShapeParams, {"basis": "joint", "compliant": _SPATIAL | {"phase"}, "steepness": 200.0}),
    "gaussian-amp": (ShapeParams, {"basis": "gaussian", "compliant": frozenset({"amplitude"})}),
    "cpg-central": (CPGParams, {"feedback": "central"}),
    "cpg-decentral": (CPGParams, {"feedback": "decentral"}),
}
CONTROLLER_NAMES = tuple(_PRESETS)


def _coerce(field: dataclasses.Field, value: Any) -> Any:
    """Turn a JSON-ish override into the field's type (gains, frozensets, tuples, nested wave)."""
    if field.name.endswith("_gains"):
        return value if isinstance(value, Admittance) else Admittance(**value)
    if field.name == "wave":
        return value if isinstance(value, WaveParams) else WaveParams(**value)
    if field.name == "compliant":
        return frozenset(value)
    if field.name.endswith("_bounds"):
        return tuple(float(v) for v in value)
    return value


def controller_params(name: str, overrides: dict | None = None, initial_phase: float = 0.0) -> ShapeParams | CPGParams:
    """The parameters of a named controller, with validated overrides."""
    if name not in _PRESETS:
        raise ValueError(f"unknown controller {name!r}; choose from: {', '.join(CONTROLLER_NAMES)}")
    cls, preset = _PRESETS[name]
    fields = {f.name: f for f in dataclasses.fields(cls)}
    values = dict(preset, initial_phase=float(initial_phase))
    for key, value in (overrides or {}).items():
        if key not in fields:
            raise ValueError(f"controller {name!r} has no parameter {key!r}; it has: {', '.join(sorted(fields))}")
        try:
            values[key] = _coerce(fields[key], value)
        except TypeError as err:
            raise ValueError(f"bad value for {name}.{key}: {err}") from None
    return cls(**values)
