"""Peg fields (pure numpy): irregular dart-thrown arrays and square / hexagonal lattices.

A field is a disc of radius `field_radius` around a centre filled with vertical pegs;
the outermost peg is the outer boundary a trial escapes through. The robot is put down
on the board as drawn: a peg the body would overlap is pushed out to touch it
(`settle_pegs`), or removed if there is no room for it there.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

PEG_KINDS = ("irregular", "square", "hex", "none")
#: a peg pushed out of the body stops this far beyond touching (m): contact, no overlap
TOUCH_GAP = 1e-6


@dataclass(frozen=True)
class PegParams:
    """What kind of field, how dense, how big. The defaults are the "paper" board (sim_world.boards)."""

    kind: str = "irregular"
    radius: float = 0.02  # m, peg radius
    #: irregular: minimum centre-to-centre distance: two radii plus just over a body
    #: diameter (0.051 m), so the narrowest gaps are pinch points the body barely passes
    min_distance: float = 0.095
    #: irregular: target mean spacing 1/sqrt(density); lattices: the lattice spacing.
    #: 0.18 m is below saturation (~1.2 x min_distance): nearest-neighbour gaps spread from
    #: 0.055 m (one body diameter) to ~0.25 m, at the half-wave scale
    spacing: float = 0.18
    #: m, the outer boundary: a glide at the slip-free pace needs 5-6 nominal cycles to take
    #: the front half beyond it, a typical escape 6-10 (docs/results.md, "Board calibration")
    field_radius: float = 3.5
    max_attempts_per_peg: int = 40  # dart throwing gives up after this many misses per peg

    def __post_init__(self) -> None:
        if self.kind not in PEG_KINDS:
            raise ValueError(f"unknown peg kind {self.kind!r}; choose one of {', '.join(PEG_KINDS)}")
        for name in ("radius", "min_distance", "spacing", "field_radius"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"pegs.{name} must be a finite number > 0, got {value}")
        if self.max_attempts_per_peg < 1:
            raise ValueError(f"pegs.max_attempts_per_peg must be >= 1, got {self.max_attempts_per_peg}")


def density_of(params: PegParams) -> float:
    """Pegs per square metre that the spacing asks for (lattices: exact)."""
    if params.kind == "hex":
        return 2.0 / (np.sqrt(3.0) * params.spacing**2)
    return 1.0 / params.spacing**2


def irregular_pegs(params: PegParams, rng: np.random.Generator) -> np.ndarray:
    """Dart throwing in the disc: uniform candidates kept if >= min_distance from all kept.

    Stops at the target count (density x area) or after max_attempts_per_peg x target
    candidates; random sequential adsorption saturates near 0.547 disc coverage, so a
    spacing below about 1.2 x min_distance is not reachable and gives a saturated field.
    Kept pegs are bucketed in a grid of min_distance cells, so a candidate is checked
    against its 3 x 3 neighbouring cells only (the same field as checking all of them).
    """
    area = np.pi * params.field_radius**2
    target = int(round(density_of(params) * area))
    kept = np.empty((target, 2))
    count = 0
    cell, d2 = params.min_distance, params.min_distance**2
    grid: dict[tuple[int, int], list[tuple[float, float]]] = {}
    uniform, cos, sin, sqrt = rng.uniform, np.cos, np.sin, np.sqrt
    for _ in range(params.max_attempts_per_peg * target):
        if count == target:
            break
        r = params.field_radius * sqrt(uniform())
        a = uniform(0.0, 2.0 * np.pi)
        x, y = float(r * cos(a)), float(r * sin(a))
        i, j = int(np.floor(x / cell)), int(np.floor(y / cell))
        if any((x - px) ** 2 + (y - py) ** 2 < d2
               for di in (-1, 0, 1) for dj in (-1, 0, 1) for px, py in grid.get((i + di, j + dj), ())):
            continue
        grid.setdefault((i, j), []).append((x, y))
        kept[count] = x, y
        count += 1
    return kept[:count]


def lattice_pegs(params: PegParams, rng: np.random.Generator) -> np.ndarray:
    """Square or hexagonal (triangular) lattice of the given spacing, random offset, in the disc."""
    a = params.spacing
    n = int(np.ceil(params.field_radius / a)) + 2
    i, j = np.meshgrid(np.arange(-n, n + 1), np.arange(-n, n + 1), indexing="ij")
    if params.kind == "square":
        points = np.stack([i * a, j * a], axis=-1).reshape(-1, 2)
        cell = np.array([a, a])
    elif params.kind == "hex":
        points = np.stack([(i + 0.5 * j) * a, j * a * np.sqrt(3.0) / 2.0], axis=-1).reshape(-1, 2)
        cell = np.array([a, a * np.sqrt(3.0) / 2.0])
    else:
        raise ValueError(f"not a lattice kind: {params.kind!r}")
    points = points + rng.uniform(0.0, 1.0, size=2) * cell
    return points[np.hypot(points[:, 0], points[:, 1]) <= params.field_radius]


def nearest_on_polyline(points: np.ndarray, polyline: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For each point (n, 2): (distance to the polyline (m, 2), nearest point on it, index of its segment)."""
    points = np.asarray(points, dtype=float).reshape(-1, 2)
    polyline = np.asarray(polyline, dtype=float)
    a, ab = polyline[:-1], np.diff(polyline, axis=0)
    rel = points[:, None, :] - a[None, :, :]
    u = np.clip(np.sum(rel * ab, axis=2) / np.maximum(np.sum(ab * ab, axis=1), 1e-12), 0.0, 1.0)
    nearest = a[None] + u[..., None] * ab[None]
    d = np.linalg.norm(points[:, None, :] - nearest, axis=2)
    segment = np.argmin(d, axis=1) if len(points) else np.zeros(0, dtype=int)
    rows = np.arange(len(points))
    return d[rows, segment], nearest[rows, segment], segment


def distance_to_polyline(points: np.ndarray, polyline: np.ndarray) -> np.ndarray:
    """Shortest distance from each point (n, 2) to a polyline (m, 2)."""
    return nearest_on_polyline(points, polyline)[0]


def settle_pegs(pegs: np.ndarray, body_core: np.ndarray, body_radius: float, peg_radius: float) -> np.ndarray:
    """The pegs once the body is put down: none overlaps it, contact is allowed.

    `body_core` is the polyline whose `body_radius` neighbourhood is the body's collision
    shape (geometry.body_core). Each peg closer than touching (body_radius + peg_radius)
    moves away along the perpendicular from its nearest point on the body to just beyond
    touching (TOUCH_GAP); one that then overlaps another part of the body is removed.
    """
    pegs = np.asarray(pegs, dtype=float).reshape(-1, 2).copy()
    if len(pegs) == 0:
        return pegs
    touch = body_radius + peg_radius
    d, nearest, segment = nearest_on_polyline(pegs, body_core)
    inside = np.flatnonzero(d < touch)
    if len(inside) == 0:
        return pegs
    away = pegs[inside] - nearest[inside]
    length = np.hypot(away[:, 0], away[:, 1])
    ab = np.diff(body_core, axis=0)[segment[inside]]
    left = np.column_stack([-ab[:, 1], ab[:, 0]]) / np.maximum(np.hypot(ab[:, 0], ab[:, 1]), 1e-12)[:, None]
    on_axis = length < 1e-12  # a centre on the axis itself goes to the segment's left
    direction = np.where(on_axis[:, None], left, away / np.where(on_axis, 1.0, length)[:, None])
    pegs[inside] = nearest[inside] + (touch + TOUCH_GAP) * direction
    still = distance_to_polyline(pegs[inside], body_core) < touch
    return np.delete(pegs, inside[still], axis=0)


def peg_field(params: PegParams, seed: int, center=(0.0, 0.0), body_radius: float = 0.0255) -> np.ndarray:
    """Peg centres (n, 2) of the field of `params` around `center`, as drawn (before the body is put down)."""
    if params.kind not in PEG_KINDS:
        raise ValueError(f"unknown peg kind {params.kind!r}; choose one of {', '.join(PEG_KINDS)}")
    if params.kind == "none":
        return np.zeros((0, 2))
    if params.kind == "irregular" and params.min_distance - 2 * params.radius <= 2 * body_radius:
        raise ValueError("irregular pegs need a gap (min_distance - 2 radius) wider than the body")
    rng = np.random.default_rng([seed, 0x9E6])
    local = irregular_pegs(params, rng) if params.kind == "irregular" else lattice_pegs(params, rng)
    return local + np.asarray(center, dtype=float)


def outer_radius(pegs: np.ndarray, center=(0.0, 0.0)) -> float:
    """Distance from `center` to the farthest peg centre: the field's outer boundary (0 without pegs)."""
    d = np.asarray(pegs, dtype=float).reshape(-1, 2) - np.asarray(center, dtype=float)
    return float(np.hypot(d[:, 0], d[:, 1]).max()) if len(d) else 0.0


def outside(points: np.ndarray, center, radius: float) -> np.ndarray:
    """True for each point farther than `radius` from `center`."""
    d = np.asarray(points, dtype=float).reshape(-1, 2) - np.asarray(center, dtype=float)
    return np.hypot(d[:, 0], d[:, 1]) > radius
