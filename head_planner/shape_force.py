"""τ' = Jᵀ τext (eq. 8) for travelling half-wave windows, without forming J.

The head needs only the shape force, not the Jacobian: contracting with τ first
turns every N x W product into a vector one, which halves the head's step. It
is the same algebra as `shape.shape_jacobian` (the reference, checked against
finite differences); a test holds the two equal.
"""
from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from head_planner.shape import ShapeJacobian, shape_force, shape_jacobian
from head_planner.shape_state import ShapeState
from head_planner.core.window_edges import head_window


@lru_cache(maxsize=64)
def _edge_phases(first_index: int, w: int) -> np.ndarray:
    """kπ of windows first_index .. first_index + w - 1 (read-only: shared by every step)."""
    phases = (first_index + np.arange(w)) * math.pi
    phases.flags.writeable = False
    return phases


def shape_forces(state: ShapeState, s: np.ndarray, torque: np.ndarray, with_omega_s: bool = True) -> ShapeJacobian:
    """Jᵀ τ in ShapeJacobian's blocks (amplitude W, omega_s W, temporal_phase, offset)."""
    if state.basis != "halfwave":
        return shape_force(shape_jacobian(state, s, with_omega_s), torque)
    m, edges, omega, amplitude = state.steepness, state.edges, state.omega_s, state.amplitude
    w = len(omega)
    gap = np.subtract.outer(s, edges)  # s - e_j, N x (W+1)
    rising = np.tanh((0.5 * m) * gap)
    rising *= 0.5
    rising += 0.5  # σ(m(s - e_j))
    windows = rising[:, :-1] - rising[:, 1:]
    laws = gap[:, :-1] * omega
    laws += _edge_phases(state.first_index, w)
    phase = np.einsum("ij,ij->i", windows, laws)
    sin_phi, cos_phi = np.sin(phase), np.cos(phase)
    c = torque * (windows @ amplitude) * cos_phi  # τ_i A(s_i) cos φ_i
    d = torque * sin_phi
    f_amplitude = d @ windows
    # ∂φ/∂e_j and ∂A/∂e_j contracted with c and d: u_j = Σ_i (c_i ∂φ/∂e_j + d_i ∂A/∂e_j)
    slope = rising * (1.0 - rising)
    slope *= m
    jumps = np.zeros((len(s), w + 1))
    jumps[:, 1:] = laws
    jumps[:, :-1] -= laws  # L_{j-1} - L_j at each edge
    u = c @ (slope * jumps)
    u[:-1] -= omega * (c @ windows)
    step = np.zeros(w + 1)
    step[1:] = amplitude
    step[:-1] -= amplitude  # A_{j-1} - A_j
    u += (d @ slope) * step
    h = head_window(state.temporal_phase, state.first_index)
    total = u.sum()
    f_phase = total / omega[h]
    if not with_omega_s:
        return ShapeJacobian(f_amplitude, np.zeros(w), np.asarray(f_phase), np.asarray(torque.sum()))
    # u @ ∂e/∂ω: edge j moves with window l's length when l lies between the head window and j
    behind = total - u.cumsum()[:-1]  # Σ_{j > l} u_j
    behind[:h] -= total
    f_omega = (c @ (windows * gap[:, :-1])) - (math.pi / omega**2) * behind
    f_omega[h] -= edges[h] / omega[h] * total
    return ShapeJacobian(f_amplitude, f_omega, np.asarray(f_phase), np.asarray(torque.sum()))
