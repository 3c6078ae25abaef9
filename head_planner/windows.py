"""Activation windows: sigmoid rectangles (eq. 11) whose edges ride the wave's zero crossings.

The edges' placement, births and retirements are head_planner.core.window_edges (plain floats,
shared with the modules); this file holds the head's vectorized side.
"""
from __future__ import annotations

import math

import numpy as np

from head_planner.core.window_edges import head_window


def sigmoid(x: np.ndarray) -> np.ndarray:
    """Logistic function, overflow-free."""
    return 0.5 * (1.0 + np.tanh(0.5 * x))


def activation_windows(s: np.ndarray, edges: np.ndarray, steepness: float) -> np.ndarray:
    """Eq. (11) windows a_j(s), shape (len(s), W).

    a_j = 1/(1+e^{-m(s-start)}) + 1/(1+e^{m(s-end)}) - 1, computed as the equal
    σ(m(s-start)) - σ(m(s-end)), which keeps its precision far from the edges.
    """
    rising = sigmoid(steepness * (np.asarray(s, dtype=float)[:, None] - edges[None, :]))
    return rising[:, :-1] - rising[:, 1:]


def travelling_edge_derivatives(
    temporal_phase: float, first_index: int, omega_s: np.ndarray, edges: np.ndarray
) -> tuple[np.ndarray, float]:
    """∂e/∂ωs ((W+1) x W) and ∂e/∂Ωt (the same for every edge) of travelling_edges."""
    h = head_window(temporal_phase, first_index)
    w = len(omega_s)
    # edge j moves with window l's length if l lies between the head window and j
    ahead = np.tri(w + 1, w, -1) - (np.arange(w) < h)
    d_edges = ahead * (-math.pi / omega_s**2)
    d_edges[:, h] -= edges[h] / omega_s[h]
    return d_edges, 1.0 / omega_s[h]


def fixed_edges(joint_s: np.ndarray, basis: str, pad: float) -> np.ndarray:
    """Edges of the fixed bases: one window for the body, or one per joint (edges midway)."""
    if basis == "global":
        return np.array([-pad, 1.0 + pad])
    if basis == "joint":
        middles = 0.5 * (joint_s[1:] + joint_s[:-1])
        return np.concatenate(([-pad], middles, [1.0 + pad]))
    raise ValueError(f"basis {basis!r} has travelling edges")


def windows_on_body(edges: np.ndarray) -> int:
    """How many windows overlap the body s in [0, 1]."""
    return int(np.count_nonzero((edges[1:] > 0.0) & (edges[:-1] < 1.0)))
