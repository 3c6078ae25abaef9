"""Shape function h(σ) (eqs. 1, 10-12) and its analytic Jacobian J = ∂h/∂σ (eq. 8)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from head_planner.shape_state import ShapeState
from head_planner.core.window_edges import edge_phases as window_edge_phases, head_window
from head_planner.windows import sigmoid, travelling_edge_derivatives


def _gaussian_weights(state: ShapeState, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Normalized Gaussian windows g_j / Σg (eq. 10), their centres μ_j and width ψ."""
    centres = 0.5 * (state.edges[1:] + state.edges[:-1])
    psi = state.gaussian_width * (state.edges[1] - state.edges[0])
    g = np.exp(-0.5 * ((s[:, None] - centres[None, :]) / psi) ** 2)
    return g / g.sum(axis=1, keepdims=True), centres, psi


def edge_phases(state: ShapeState) -> np.ndarray:
    """Phase at each window edge (window_edges.edge_phases, as an array)."""
    return np.array(window_edge_phases(state.travelling, state.first_index, state.temporal_phase,
                                       state.omega_s.tolist(), state.edges.tolist()))


@dataclass(frozen=True)
class ShapeTerms:
    """Intermediate values of h at joints s, shared by h and J."""

    s: np.ndarray
    phase: np.ndarray  # φ(s)
    amplitude: np.ndarray  # A(s)
    windows: np.ndarray  # a_j(s) (or normalized Gaussians), len(s) x W
    local_phases: np.ndarray | None  # each window's linear phase law at s, len(s) x W
    rising: np.ndarray | None  # σ(m(s - e_j)), len(s) x (W+1)


def shape_terms(state: ShapeState, s: np.ndarray) -> ShapeTerms:
    """φ(s), A(s) and the windows at joints s (eq. 12 with accumulated phase).

    Between edges, φ is the accumulated phase ∫ωs du - Ωt of the windows' own ωs,j:
    window j's linear law Φ_j + ωs,j (s - e_j). The eq. (11) windows blend these laws
    across each edge, where neighbouring laws agree, so every edge stays exactly on
    its zero crossing while h stays smooth.
    """
    s = np.asarray(s, dtype=float)
    if state.basis == "gaussian":
        weights, _, _ = _gaussian_weights(state, s)
        phase = state.omega_s[0] * s - state.temporal_phase
        return ShapeTerms(s, phase, weights @ state.amplitude, weights, None, None)
    rising = sigmoid(state.steepness * (s[:, None] - state.edges[None, :]))
    windows = rising[:, :-1] - rising[:, 1:]
    laws = edge_phases(state)[None, :-1] + state.omega_s[None, :] * (s[:, None] - state.edges[None, :-1])
    phase = np.einsum("ij,ij->i", windows, laws)
    return ShapeTerms(s, phase, windows @ state.amplitude, windows, laws, rising)


def shape_function(state: ShapeState, s: np.ndarray) -> np.ndarray:
    """Joint angles h(s) = κ + A(s) sin φ(s) (eqs. 1, 12)."""
    terms = shape_terms(state, s)
    return state.offset + terms.amplitude * np.sin(terms.phase)


@dataclass(frozen=True)
class ShapeJacobian:
    """Columns of J = ∂h/∂σ (eq. 8), one block per kind of shape parameter."""

    amplitude: np.ndarray  # N x W
    omega_s: np.ndarray  # N x W
    temporal_phase: np.ndarray  # N
    offset: np.ndarray  # N

    def matrix(self) -> np.ndarray:
        """J as one N x (2W + 2) matrix: [A_j..., ωs,j..., Ωt, κ]."""
        return np.column_stack((self.amplitude, self.omega_s, self.temporal_phase, self.offset))


def _neighbour_difference(values: np.ndarray) -> np.ndarray:
    """v_{j-1} - v_j at every edge j, with zeros beyond both ends."""
    padded = np.concatenate(([0.0], values, [0.0]))
    return padded[:-1] - padded[1:]


def shape_jacobian(state: ShapeState, s: np.ndarray, with_omega_s: bool = True) -> ShapeJacobian:
    """Analytic ∂h/∂σ at joints s, edges moving with ωs and Ωt for travelling windows.

    with_omega_s=False leaves the ωs block zero, for controllers whose ωs is rigid.
    """
    terms = shape_terms(state, s)
    sin_phi, cos_phi = np.sin(terms.phase), np.cos(terms.phase)
    n = len(terms.s)
    a_cos = terms.amplitude * cos_phi
    d_amplitude = terms.windows * sin_phi[:, None]
    if state.basis == "gaussian":
        # Only the centres move (with Ωt, at 1/ωs); the uniform ωs is not compliant.
        _, centres, psi = _gaussian_weights(state, terms.s)
        d_centre = (state.amplitude[None, :] - terms.amplitude[:, None]) * terms.windows
        d_centre *= (terms.s[:, None] - centres[None, :]) / psi**2
        d_phase = -a_cos + sin_phi * d_centre.sum(axis=1) / state.omega_s[0]
        return ShapeJacobian(d_amplitude, np.zeros_like(d_amplitude), d_phase, np.ones(n))
    rising, local_phases = terms.rising, terms.local_phases
    assert rising is not None and local_phases is not None, "the sigmoid windows' terms"
    own_slope = terms.windows * (terms.s[:, None] - state.edges[None, :-1])  # a_l (s - e_l)
    if not state.travelling:
        # Edges fixed; Φ_j accumulates ωs,l over the windows ahead of j.
        behind = rising - rising[:, -1:]  # Σ_{j >= k} a_j, for k = 0..W
        lengths = np.diff(state.edges)
        d_law = own_slope + lengths[None, :] * behind[:, 1:]
        d_law[:, 0] += state.edges[0] * behind[:, 0]
        return ShapeJacobian(d_amplitude, a_cos[:, None] * d_law, -a_cos * behind[:, 0], np.ones(n))
    m = state.steepness
    slope = m * rising * (1.0 - rising)  # ∂σ/∂s at each edge
    laws = np.concatenate((np.zeros((n, 1)), local_phases, np.zeros((n, 1))), axis=1)
    starts = np.concatenate((terms.windows * state.omega_s[None, :], np.zeros((n, 1))), axis=1)
    edge_phase = slope * (laws[:, :-1] - laws[:, 1:]) - starts  # ∂φ/∂e_j
    edge_amplitude = slope * _neighbour_difference(state.amplitude)  # ∂A/∂e_j
    along_edges = a_cos[:, None] * edge_phase + sin_phi[:, None] * edge_amplitude
    d_phase = along_edges.sum(axis=1) / state.omega_s[head_window(state.temporal_phase, state.first_index)]
    if not with_omega_s:
        return ShapeJacobian(d_amplitude, np.zeros_like(d_amplitude), d_phase, np.ones(n))
    d_edges, _ = travelling_edge_derivatives(state.temporal_phase, state.first_index, state.omega_s, state.edges)
    d_omega = a_cos[:, None] * own_slope + along_edges @ d_edges
    return ShapeJacobian(d_amplitude, d_omega, d_phase, np.ones(n))


def shape_force(jacobian: ShapeJacobian, joint_torque: np.ndarray) -> ShapeJacobian:
    """τ' = Jᵀ τext (eq. 8), in the same blocks as J."""
    tau = np.asarray(joint_torque, dtype=float)
    return ShapeJacobian(
        amplitude=tau @ jacobian.amplitude,
        omega_s=tau @ jacobian.omega_s,
        temporal_phase=np.asarray(tau @ jacobian.temporal_phase),
        offset=np.asarray(tau @ jacobian.offset),
    )


def nominal_serpenoid(s: np.ndarray, amplitude: float, omega_s: float, temporal_phase: float, offset: float = 0.0) -> np.ndarray:
    """Eq. (1): θ = κ + A sin(ωs s - Ωt)."""
    return offset + amplitude * np.sin(omega_s * np.asarray(s, dtype=float) - temporal_phase)


