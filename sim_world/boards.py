"""Named peg boards: the peg field and the friction of the board, as one preset.

* "paper" (the default, `PegParams()` and `WorldParams()`): irregular pegs with pinch
  points, dart-thrown with a minimum centre distance of two peg radii plus just over a
  body diameter and a mean spacing below saturation (0.18 m), so nearest-neighbour gaps
  spread from 0.055 m to ~0.25 m, at the half-wave scale (0.38 m); the sleeve sliding on
  smooth pegs (mu_peg 0.05); a 3.5 m field, 6 or more nominal cycles from the centre.
  Calibrated on tuning seeds (docs/results.md, "Board calibration").
* "slick": a saturated dart-thrown packing (minimum 0.15 m, mean 0.19 m) of
  near-frictionless pegs (mu_peg 0.02) in a 1.5 m field, where the open-loop wave
  glides.
* "regular": equally spaced pegs, a hexagonal lattice of 0.25 m (the paper's equally
  spaced case), with the paper board's friction and size.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

from sim_world.params import WorldParams
from sim_world.pegs import PegParams


@dataclass(frozen=True)
class Board:
    """A named board: its peg field and the world's friction parameters."""

    name: str
    pegs: PegParams
    world: WorldParams


_PAPER = Board("paper", PegParams(), WorldParams())
BOARDS: dict[str, Board] = {
    "paper": _PAPER,
    "slick": Board("slick", PegParams(min_distance=0.15, spacing=0.19, field_radius=1.5),
                   replace(WorldParams(), mu_peg=0.02)),
    "regular": Board("regular", replace(_PAPER.pegs, kind="hex", spacing=0.25), _PAPER.world),
}
BOARD_NAMES = tuple(BOARDS)
DEFAULT_BOARD = "paper"


def board(name: str) -> Board:
    """The board called `name` (ValueError naming the choices otherwise)."""
    try:
        return BOARDS[name]
    except KeyError:
        raise ValueError(f"unknown board {name!r}; choose one of {', '.join(BOARD_NAMES)}") from None


def board_name(pegs: PegParams, world: WorldParams) -> str | None:
    """The name of the board these pegs and this friction are, or None for a custom one."""
    for b in BOARDS.values():
        if pegs == b.pegs and (world.mu_peg, world.mu_ground) == (b.world.mu_peg, b.world.mu_ground):
            return b.name
    return None
