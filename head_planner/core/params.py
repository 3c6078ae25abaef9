"""Parameters of the shape-based controllers and the CPG baselines (frozen, validated)."""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from head_planner.core.admittance import Admittance

#: Shape bases: travelling half-wave sigmoid windows (eq. 11), travelling Gaussian
#: amplitude windows (eq. 10), one window over the whole body, one fixed window per joint.
SHAPE_BASES = ("halfwave", "gaussian", "global", "joint")
TRAVELLING_BASES = ("halfwave", "gaussian")
#: Shape parameters that may be made compliant.
COMPLIANT_PARAMETERS = ("amplitude", "omega_s", "phase", "offset")
#: Windows are kept this many transition widths (1/m) beyond both ends of the body,
#: so a window born or retired there moves no joint by more than e^-36.
PAD_TRANSITIONS = 36.0


@dataclass(frozen=True)
class WaveParams:
    """Nominal serpenoid (eq. 1); s is normalized to [0, 1] over the body."""

    omega_s: float = 3 * math.pi  # rad per body length: 1.5 waves on the body
    amplitude: float = math.pi / 4  # rad
    omega_t: float = 2 * math.pi * 0.4  # rad/s: 0.4 Hz keeps A*ωT inside 2.2 rad/s
    offset: float = 0.0  # rad

    def __post_init__(self) -> None:
        if not (self.omega_s > 0 and self.amplitude >= 0 and self.omega_t > 0):
            raise ValueError(f"wave needs omega_s > 0, amplitude >= 0, omega_t > 0; got {self}")
        if not all(map(math.isfinite, (self.omega_s, self.amplitude, self.omega_t, self.offset))):
            raise ValueError(f"wave parameters must be finite; got {self}")


@dataclass(frozen=True)
class ShapeParams:
    """A shape-based compliant controller: basis, compliant parameters and eq. (7) gains."""

    wave: WaveParams = field(default_factory=WaveParams)
    basis: str = "halfwave"
    compliant: frozenset = frozenset({"amplitude", "omega_s", "phase"})
    # The gains of amp and amp-wave, whose `snake bench tune` studies found none better on the paper
    # board (docs/results.md, "Tuning"); amp-wave-phase has its own (core/presets.py). The amplitude's:
    # K = 3 with the loop through the SEA spring at ωn = 6 rad/s, ζ = 1 (a light set such as
    # M 0.0075, B 0.16, K 0.97 closes a 10 Hz loop with ζ 0.17 and shakes the body).
    amplitude_gains: Admittance = Admittance(mass=0.917, damping=11.0, stiffness=3.0)
    omega_s_gains: Admittance = Admittance(mass=0.206, damping=0.934, stiffness=0.589)
    # The phase's free admittance at ωn = √(K/M) = 2.5 rad/s, ζ = B/(2√(KM)) = 1: a held 6 N·m push
    # on the middle joint delays the wave by about 1 rad (K sets it) and the delay is gone within
    # 3 s of the release (Fig. 4; tests/test_controller_dynamics.py).
    phase_gains: Admittance = Admittance(mass=0.64, damping=3.2, stiffness=4.0)
    offset_gains: Admittance = Admittance(mass=0.1, damping=1.0, stiffness=5.0)
    steepness: float = 25.5  # m of eq. (11), per body length
    gaussian_width: float = 0.5  # ψ of eq. (10), as a fraction of a half-wave
    omega_s_bounds: tuple = (math.pi, 6 * math.pi)
    amplitude_bounds: tuple = (0.0, math.pi / 2)
    initial_phase: float = 0.0  # Ωt at t = 0 (rad): the trial's random initial phase

    def __post_init__(self) -> None:
        if self.basis not in SHAPE_BASES:
            raise ValueError(f"unknown shape basis {self.basis!r}; choose from {SHAPE_BASES}")
        unknown = set(self.compliant) - set(COMPLIANT_PARAMETERS)
        if unknown:
            raise ValueError(f"unknown compliant parameters {sorted(unknown)}; choose from {COMPLIANT_PARAMETERS}")
        if self.basis == "gaussian" and "omega_s" in self.compliant:
            raise ValueError("the Gaussian basis windows amplitude only (eq. 10); omega_s cannot comply")
        if not (self.steepness > 0 and self.gaussian_width > 0
                and math.isfinite(self.steepness) and math.isfinite(self.gaussian_width)):
            raise ValueError("steepness and gaussian_width must be positive and finite")
        lo, hi = self.omega_s_bounds
        if not 0 < lo <= self.wave.omega_s <= hi:
            raise ValueError(f"omega_s bounds {self.omega_s_bounds} must bracket {self.wave.omega_s} and be > 0")
        lo, hi = self.amplitude_bounds
        if not 0 <= lo <= self.wave.amplitude <= hi:
            raise ValueError(f"amplitude bounds {self.amplitude_bounds} must bracket {self.wave.amplitude}")
        if not math.isfinite(self.initial_phase):
            raise ValueError("initial_phase must be finite")

    @property
    def travelling(self) -> bool:
        return self.basis in TRAVELLING_BASES


def window_padding(params: ShapeParams) -> float:
    """How far beyond s=0 and s=1 windows are kept (body lengths)."""
    pad = PAD_TRANSITIONS / params.steepness
    if params.basis == "gaussian":
        pad = max(pad, 9.0 * params.gaussian_width * math.pi / params.wave.omega_s)
    return pad


def window_births(params: ShapeParams) -> dict[str, float]:
    """What a newly born window starts with: the nominal wave, at rest."""
    return {"omega_s": params.wave.omega_s, "amplitude": params.wave.amplitude,
            "omega_s_rate": 0.0, "amplitude_rate": 0.0}


@dataclass(frozen=True)
class CPGParams:
    """CPG baseline, eqs. (2)-(4) with centralized (13-14) or decentralized (15-16) feedback."""

    wave: WaveParams = field(default_factory=WaveParams)
    feedback: str = "central"  # "central" (13-14), "decentral" (15-16) or "none"
    # A base that the cpg-central and cpg-decentral presets override with their tuned gains
    # (head_planner/core/presets.py; docs/results.md, "Tuning").
    coupling: float = 9.57  # w of eq. (2), 1/s
    amplitude_rate: float = 10.0  # a of eq. (3), 1/s
    offset_gains: Admittance = Admittance(mass=0.05, damping=0.6, stiffness=1.0)  # Mε, Bε, Kε
    # g of the feedback terms, with τext the environment's torque on the joint (signs: head_planner.core.cpg):
    offset_feedback_gain: float = 0.0495  # ε forced by -g τ sign(θ), eqs. (13)/(15)
    amplitude_feedback_gain: float = 0.159  # A forced by +g τ sign(θ), eqs. (14)/(16)
    offset_bounds: tuple = (0.02, 1.5)  # rad between neighbours
    amplitude_bounds: tuple = (0.0, math.pi / 2)
    initial_phase: float = 0.0

    def __post_init__(self) -> None:
        if self.feedback not in ("central", "decentral", "none"):
            raise ValueError(f"CPG feedback must be central, decentral or none; got {self.feedback!r}")
        if not (self.coupling > 0 and self.amplitude_rate > 0
                and math.isfinite(self.coupling) and math.isfinite(self.amplitude_rate)):
            raise ValueError("CPG coupling and amplitude_rate must be positive and finite")
        for name in ("offset_feedback_gain", "amplitude_feedback_gain", "initial_phase"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"{name} must be finite")
