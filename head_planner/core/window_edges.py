"""Where the travelling windows' edges are, and their births and retirements (plain floats).

Window j of a travelling basis carries a phase index k_j = first_index + j and spans the
half-wave where the accumulated phase φ(s) runs from k_j π to (k_j + 1) π. Its length is
π / ωs,j. Edges are anchored at the head, where φ(0, t) = -Ωt (eq. 12 in accumulated
form): the head sits in window h = floor(-Ωt / π) - first_index, and the other edges
follow by adding window lengths. So a window whose ωs shrinks grows longer and pushes
the windows behind it toward the tail, and the count of windows on the body changes.

No numpy: a module computer dead-reckons with these, and a few windows are cheaper in
plain floats. The head's vectorized code wraps the lists in arrays (head_planner.windows).
"""
from __future__ import annotations

import math
from typing import Mapping, Sequence


def head_window(temporal_phase: float, first_index: int) -> int:
    """List position of the window that contains the head (s = 0)."""
    return math.floor(-temporal_phase / math.pi) - first_index


def edge_phases(travelling: bool, first_index: int, temporal_phase: float, omega_s: Sequence[float],
                edges: Sequence[float]) -> list[float]:
    """Phase at each window edge: kπ for travelling windows, accumulated from the head otherwise."""
    if travelling:
        return [(first_index + j) * math.pi for j in range(len(edges))]
    start = -temporal_phase + omega_s[0] * edges[0]  # so that φ(0) = -Ωt
    accumulated, phases = 0.0, [start]
    for w, a, b in zip(omega_s, edges, edges[1:]):
        accumulated += w * (b - a)
        phases.append(start + accumulated)
    return phases


def travelling_edges(temporal_phase: float, first_index: int, omega_s: Sequence[float]) -> list[float]:
    """Edges (W+1) of travelling windows: zero crossings of the sharp-window shape."""
    h = head_window(temporal_phase, first_index)
    if not 0 <= h < len(omega_s):
        raise ValueError(f"head window {h} outside the window list of {len(omega_s)}; maintain windows first")
    head_start = ((first_index + h) * math.pi + temporal_phase) / omega_s[h]
    cumulative = [0.0]
    for w in omega_s:
        cumulative.append(cumulative[-1] + math.pi / w)
    base = head_start - cumulative[h]
    return [base + c for c in cumulative]


def maintain_windows(
    temporal_phase: float,
    first_index: int,
    columns: Mapping[str, Sequence[float]],
    birth: Mapping[str, float],
    pad: float,
) -> tuple[int, dict[str, list[float]], list[float]]:
    """Births at the head and tail, retirements past either end, so windows cover [-pad, 1+pad].

    `columns` holds per-window values (ωs,j, A_j, their rates); a new window takes the
    `birth` values. Returns (first_index, columns, edges).
    """
    cols = {name: list(v) for name, v in columns.items()}

    def prepend(count: int) -> None:
        for name in cols:
            cols[name][:0] = [birth[name]] * count

    slack = 0.1 * pad  # hysteresis: a window is retired a little past where one is born
    h = head_window(temporal_phase, first_index)
    if h < 0:  # the head ran ahead of the first window: windows born at the head
        prepend(-h)
        first_index += h
    elif h >= len(cols["omega_s"]):  # the wave ran backwards past the list: births at the tail
        for name in cols:
            cols[name].extend([birth[name]] * (h - len(cols[name]) + 1))
    for _ in range(10_000):
        edges = travelling_edges(temporal_phase, first_index, cols["omega_s"])
        if edges[0] > -pad:
            prepend(1)
            first_index -= 1
        elif len(edges) > 2 and edges[1] <= -pad - slack and head_window(temporal_phase, first_index) > 0:
            for v in cols.values():
                del v[0]
            first_index += 1
        elif edges[-1] < 1.0 + pad:
            for name, v in cols.items():
                v.append(birth[name])
        elif len(edges) > 2 and edges[-2] >= 1.0 + pad + slack:
            for v in cols.values():
                del v[-1]
        else:
            return first_index, cols, edges
    raise RuntimeError("window maintenance did not converge")
