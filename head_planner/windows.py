"""Activation windows: sigmoid rectangles (eq. 11) whose edges ride the wave's zero crossings.

Window j of a travelling basis carries a phase index k_j = first_index + j and spans the
half-wave where the accumulated phase φ(s) runs from k_j π to (k_j + 1) π. Its length is
π / ωs,j. Edges are anchored at the head, where φ(0, t) = -Ωt (eq. 12 in accumulated
form): the head sits in window h = floor(-Ωt / π) - first_index, and the other edges
follow by adding window lengths. So a window whose ωs shrinks grows longer and pushes
the windows behind it toward the tail, and the count of windows on the body changes.
"""
from __future__ import annotations

import math

import numpy as np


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


def head_window(temporal_phase: float, first_index: int) -> int:
    """List position of the window that contains the head (s = 0)."""
    return math.floor(-temporal_phase / math.pi) - first_index


def travelling_edges(temporal_phase: float, first_index: int, omega_s: np.ndarray) -> np.ndarray:
    """Edges (W+1) of travelling windows: zero crossings of the sharp-window shape."""
    h = head_window(temporal_phase, first_index)
    if not 0 <= h < len(omega_s):
        raise ValueError(f"head window {h} outside the window list of {len(omega_s)}; maintain windows first")
    head_start = ((first_index + h) * math.pi + temporal_phase) / omega_s[h]
    cumulative = np.concatenate(([0.0], np.cumsum(math.pi / omega_s)))
    return head_start - cumulative[h] + cumulative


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


def maintain_windows(
    temporal_phase: float,
    first_index: int,
    columns: dict[str, np.ndarray],
    birth: dict[str, float],
    pad: float,
) -> tuple[int, dict[str, np.ndarray], np.ndarray]:
    """Births at the head and tail, retirements past either end, so windows cover [-pad, 1+pad].

    `columns` holds per-window arrays (ωs,j, A_j, their rates); a new window takes the
    `birth` values. Returns (first_index, columns, edges).
    """
    cols = {name: np.asarray(v, dtype=float) for name, v in columns.items()}

    def prepend(count: int) -> None:
        for name in cols:
            cols[name] = np.concatenate((np.full(count, birth[name]), cols[name]))

    slack = 0.1 * pad  # hysteresis: a window is retired a little past where one is born
    h = head_window(temporal_phase, first_index)
    if h < 0:  # the head ran ahead of the first window: windows born at the head
        prepend(-h)
        first_index += h
    elif h >= len(cols["omega_s"]):  # the wave ran backwards past the list: births at the tail
        for name in cols:
            cols[name] = np.concatenate((cols[name], np.full(h - len(cols[name]) + 1, birth[name])))
    for _ in range(10_000):
        edges = travelling_edges(temporal_phase, first_index, cols["omega_s"])
        if edges[0] > -pad:
            prepend(1)
            first_index -= 1
        elif len(edges) > 2 and edges[1] <= -pad - slack and head_window(temporal_phase, first_index) > 0:
            cols = {name: v[1:] for name, v in cols.items()}
            first_index += 1
        elif edges[-1] < 1.0 + pad:
            cols = {name: np.append(v, birth[name]) for name, v in cols.items()}
        elif len(edges) > 2 and edges[-2] >= 1.0 + pad + slack:
            cols = {name: v[:-1] for name, v in cols.items()}
        else:
            return first_index, cols, edges
    raise RuntimeError("window maintenance did not converge")


def windows_on_body(edges: np.ndarray) -> int:
    """How many windows overlap the body s in [0, 1]."""
    return int(np.count_nonzero((edges[1:] > 0.0) & (edges[:-1] < 1.0)))
