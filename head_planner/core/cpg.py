"""CPG baseline: one oscillator per joint (eqs. 2-4) with torque feedback (13-16).

Convention: the offset ε_i between oscillator i and the next one is a lag,
φ_i - φ_{i+1} = ε_i at lock, so ε0 = ωs,0 δs reproduces eq. (1):
θ_i = A cos φ_i with φ_i = Ωt - ωs s_i + π/2 equals A sin(ωs s_i - Ωt).
(EQUATIONS.md writes the same coupling with ε_{i,i+1} = -ε_i.)

Signs: τ is τext, the torque the environment applies to the joint, and the
feedback signal is u_i = τ_i sign(θ_i) (> 0: the environment bends the joint
further). Amplitude: ∂θ_i/∂A_i = cos φ_i has the sign of θ_i, so the forcing
+g u_i on A_i (eqs. 14, 16 with +τ sign θ) moves θ_i toward the push at every
phase. Offset: the coupling is antisymmetric, so the mean phase runs at ωT
whatever ε is, and at lock a change dε of every lag (eq. 13), or of the two
lags beside an interior joint j (eq. 15), turns the phases about the body's middle:
dφ_j = -c_j (j - m) dε with m = (N-1)/2, c_j = 1 (13) or 2/N (15), hence
dθ_j = c_j (j - m) A sin φ_j dε. With dε = -g u_j that is
dθ_j = -g c_j τ_j (j - m) A sin φ_j sign(cos φ_j): the signal is in quadrature
with ∂θ_j/∂ε, so no sign of u yields at every phase. The forcing -g u (eqs. 13,
15 as printed) yields while (j - m) sin 2φ_j < 0, i.e. for head-half joints
while |θ_j| shrinks and tail-half joints while |θ_j| grows; averaged over the
phase at which a push starts, the response a lag δ in (0, π) later is
∝ -(j - m) sin δ: head-half joints yield, tail-half joints give way the other
way, the middle joint does not feel ε. The head half meets the pegs first, so
the offset forcing is -g u: a push that bends the joints further shrinks ε (a
longer wave).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Collection

from head_planner.core.admittance import Admittance, admittance_step
from head_planner.core.params import CPGParams


@dataclass(frozen=True)
class Oscillator:
    """One joint's CPG state, owned by its module."""

    phase: float  # φ_i (rad)
    amplitude: float  # A_i (rad)
    amplitude_rate: float
    offset: float  # ε_i, lag to the next oscillator (rad), owned by this joint (eq. 15)
    offset_rate: float


@dataclass(frozen=True)
class NeighborPhase:
    """What an oscillator tells its neighbours each tick."""

    phase: float
    signed_torque: float  # τ_i sign(θ_i) (N·m)
    offset: float  # ε_i to the next oscillator


@dataclass(frozen=True)
class CentralFeedback:
    """The centralized CPG's global state (eq. 13), broadcast by the head."""

    offset: float  # ε (rad)
    offset_rate: float
    mean_signed_torque: float  # mean_i τ_i sign(θ_i) (N·m)


def nominal_offset(params: CPGParams, joint_spacing: float) -> float:
    """ε0 = ωs,0 δs: the lag that gives the nominal serpenoid."""
    return params.wave.omega_s * joint_spacing


def uniform_spacing(joint_s: Collection[float]) -> float:
    """δs of evenly spaced joints; the CPG's one ε needs even spacing."""
    s = [float(x) for x in joint_s]
    gaps = [b - a for a, b in zip(s, s[1:])]
    if not gaps or any(abs(g - gaps[0]) > 1e-12 + 1e-9 * abs(gaps[0]) for g in gaps):
        raise ValueError("the CPG needs at least two evenly spaced joints")
    return gaps[0]


def initial_oscillators(params: CPGParams, joint_s: Collection[float], t: float = 0.0) -> list[Oscillator]:
    """Oscillators on the steady serpenoid at time t (the trial's initial phase)."""
    eps0 = nominal_offset(params, uniform_spacing(joint_s))
    base = params.initial_phase + params.wave.omega_t * t + math.pi / 2
    return [
        Oscillator(float(base - params.wave.omega_s * s), params.wave.amplitude, 0.0, eps0, 0.0)
        for s in joint_s
    ]


def signed_torque(torque: float, angle: float) -> float:
    """τ sign(θ), the feedback signal of eqs. (13)-(16); a missing torque gives none."""
    if not math.isfinite(torque) or not math.isfinite(angle):
        return 0.0
    return float(torque * (1.0 if angle > 0 else -1.0 if angle < 0 else 0.0))


def oscillator_step(
    osc: Oscillator,
    params: CPGParams,
    eps0: float,
    torque: float,
    angle: float,
    previous: NeighborPhase | None,
    following: NeighborPhase | None,
    central: CentralFeedback,
    dt: float,
) -> tuple[Oscillator, float, NeighborPhase]:
    """One joint's CPG step from its own torque and its neighbours' last messages.

    Returns the new oscillator, the joint setpoint θ_i = A_i cos φ_i (eq. 4) and the
    message for the neighbours.
    """
    own = signed_torque(torque, angle)
    w = params.coupling
    if params.feedback == "central":
        lag_to_previous = lag_to_next = central.offset
        amplitude_force = central.mean_signed_torque
    else:
        lag_to_previous = previous.offset if previous is not None else eps0
        lag_to_next = osc.offset
        amplitude_force = own if params.feedback == "decentral" else 0.0
    # Eq. (2), ε_{i,i-1} = +ε_{i-1} and ε_{i,i+1} = -ε_i.
    phase_rate = params.wave.omega_t
    if previous is not None:
        phase_rate += w * math.sin(previous.phase - osc.phase - lag_to_previous)
    if following is not None:
        phase_rate += w * math.sin(following.phase - osc.phase + lag_to_next)
    phase = osc.phase + phase_rate * dt
    # Eqs. (3), (14), (16): Ä = a((a/4)(A0 - A) - Ȧ + g u), an eq. (7) system with M=1, B=a, K=a²/4;
    # +g u grows |θ_i| when the environment bends the joint further (module docstring).
    a = params.amplitude_rate
    amp_dev, amp_rate = admittance_step(
        osc.amplitude - params.wave.amplitude, osc.amplitude_rate,
        a * params.amplitude_feedback_gain * amplitude_force, Admittance(1.0, a, a * a / 4), dt)
    amplitude = params.wave.amplitude + float(amp_dev)
    lo, hi = params.amplitude_bounds
    if not lo <= amplitude <= hi:
        amplitude, amp_rate = min(max(amplitude, lo), hi), 0.0
    offset, offset_rate = osc.offset, osc.offset_rate
    if params.feedback == "decentral" and following is not None:
        # Eq. (15): the lag to the next joint, forced by both joints' signed torques (sign: module docstring).
        force = -params.offset_feedback_gain * 0.5 * (own + following.signed_torque)
        dev, rate = admittance_step(osc.offset - eps0, osc.offset_rate, force, params.offset_gains, dt)
        offset, offset_rate = _clip(eps0 + dev, params.offset_bounds), float(rate)
    new = Oscillator(phase, amplitude, float(amp_rate), offset, offset_rate)
    return new, amplitude * math.cos(phase), NeighborPhase(phase, own, offset)


def _clip(value: float, bounds: tuple) -> float:
    """The value np.clip gives, as a float."""
    return float(min(max(value, bounds[0]), bounds[1]))
