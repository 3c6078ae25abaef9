"""Peg fields (pure numpy): irregular dart-thrown arrays and square / hexagonal lattices.

A field is a disc of radius `field_radius` around a centre (the outer boundary a trial
escapes through), filled with vertical pegs. With the "fit" placement (the default) the
trial puts the body down between the pegs, as on the paper's board, and no peg moves;
with "clear" (sessions 1-2) the pegs that the first drawn pose would touch are removed.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

PEG_KINDS = ("irregular", "square", "hex", "none")
#: fit: the start pose is drawn until the body lies between the pegs (sim_world.trial);
#: clear: the first pose is kept and the pegs within reach of it removed, which leaves a
#: body-shaped corridor where a wave can wiggle in place without grip (README, Fig. 6)
PLACEMENTS = ("fit", "clear")


@dataclass(frozen=True)
class PegParams:
    """What kind of field, how dense, how big."""

    kind: str = "irregular"
    radius: float = 0.02  # m, peg radius
    #: irregular: minimum centre-to-centre distance (gap 0.11 m, wider than the 0.051 m body)
    min_distance: float = 0.15
    #: irregular: target mean spacing 1/sqrt(density); lattices: the lattice spacing
    spacing: float = 0.19
    field_radius: float = 1.5  # m, the outer boundary, about 1.3 body lengths
    clearance: float = 0.005  # m, free gap kept between the initial body surface and a peg
    placement: str = "fit"  # PLACEMENTS; "clear" with clearance 0.03 is sessions 1-2's protocol
    max_attempts_per_peg: int = 40  # dart throwing gives up after this many misses per peg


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
    """
    area = np.pi * params.field_radius**2
    target = int(round(density_of(params) * area))
    kept = np.empty((target, 2))
    count = 0
    d2 = params.min_distance**2
    for _ in range(params.max_attempts_per_peg * target):
        if count == target:
            break
        r = params.field_radius * np.sqrt(rng.uniform())
        a = rng.uniform(0.0, 2.0 * np.pi)
        candidate = np.array([r * np.cos(a), r * np.sin(a)])
        if count == 0 or np.min(np.sum((kept[:count] - candidate) ** 2, axis=1)) >= d2:
            kept[count] = candidate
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


def distance_to_polyline(points: np.ndarray, polyline: np.ndarray) -> np.ndarray:
    """Shortest distance from each point (n, 2) to a polyline (m, 2)."""
    points = np.asarray(points, dtype=float).reshape(-1, 2)
    a, b = polyline[:-1], polyline[1:]
    ab = b - a
    rel = points[:, None, :] - a[None, :, :]
    u = np.clip(np.sum(rel * ab, axis=2) / np.maximum(np.sum(ab * ab, axis=1), 1e-12), 0.0, 1.0)
    nearest = a[None] + u[..., None] * ab[None]
    return np.min(np.linalg.norm(points[:, None, :] - nearest, axis=2), axis=1) if len(points) else np.zeros(0)


def clear_around(pegs: np.ndarray, polyline: np.ndarray, min_distance: float) -> np.ndarray:
    """Drop pegs whose centre is closer than min_distance to the body axis polyline."""
    if len(pegs) == 0:
        return pegs.reshape(0, 2)
    return pegs[distance_to_polyline(pegs, polyline) >= min_distance]


def peg_field(params: PegParams, seed: int, center: np.ndarray, body_radius: float) -> np.ndarray:
    """Peg centres (n, 2) of the field of `params` around `center`, before any placement."""
    if params.kind not in PEG_KINDS:
        raise ValueError(f"unknown peg kind {params.kind!r}; choose one of {', '.join(PEG_KINDS)}")
    if params.placement not in PLACEMENTS:
        raise ValueError(f"unknown placement {params.placement!r}; choose one of {', '.join(PLACEMENTS)}")
    if params.kind == "none":
        return np.zeros((0, 2))
    if params.kind == "irregular" and params.min_distance - 2 * params.radius <= 2 * body_radius:
        raise ValueError("irregular pegs need a gap (min_distance - 2 radius) wider than the body")
    rng = np.random.default_rng([seed, 0x9E6])
    local = irregular_pegs(params, rng) if params.kind == "irregular" else lattice_pegs(params, rng)
    return local + np.asarray(center, dtype=float)


def start_distance(params: PegParams, body_radius: float) -> float:
    """Least distance from the initial body axis to a peg centre: radii plus the clearance."""
    return body_radius + params.radius + params.clearance


def body_fits(pegs: np.ndarray, body_axis: np.ndarray, params: PegParams, body_radius: float) -> bool:
    """True if no peg lies within start_distance of the body axis polyline."""
    return len(pegs) == 0 or bool(distance_to_polyline(pegs, body_axis).min() >= start_distance(params, body_radius))


def make_field(
    params: PegParams, seed: int, center: np.ndarray, body_axis: np.ndarray, body_radius: float
) -> np.ndarray:
    """Peg centres (n, 2): the field of `params` around `center`, cleared around `body_axis`.

    A pose that fits (body_fits) clears nothing: the "fit" placement's field is unchanged.
    """
    pegs = peg_field(params, seed, center, body_radius)
    return clear_around(pegs, body_axis, start_distance(params, body_radius))


def outside_field(points: np.ndarray, center: np.ndarray, params: PegParams) -> np.ndarray:
    """True for each point beyond the field's outer boundary."""
    d = np.asarray(points, dtype=float).reshape(-1, 2) - np.asarray(center, dtype=float)
    return np.hypot(d[:, 0], d[:, 1]) > params.field_radius
