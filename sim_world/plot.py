"""Top-view plot of a trial: pegs, field boundary, mean-marker path, body snapshots.

matplotlib is imported here only, lazily, with the Agg backend (headless).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np


def plot_trial(result, path: str | Path) -> Path:
    """Write a PNG top view of `result` (a TrialResult) to `path`."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import PatchCollection
    from matplotlib.patches import Circle

    fig, ax = plt.subplots(figsize=(7, 7))
    pegs = [Circle((x, y), result.peg_radius) for x, y in result.pegs_xy]
    ax.add_collection(PatchCollection(pegs, facecolor="0.35", edgecolor="none"))
    ax.add_patch(Circle((0, 0), result.field_radius, fill=False, ls="--", color="0.5", lw=0.8))
    colors = plt.cm.viridis(np.linspace(0.0, 1.0, max(2, len(result.snapshots))))
    for (t, markers), color in zip(result.snapshots, colors):
        ax.plot(markers[:, 0], markers[:, 1], "-o", color=color, ms=2.5, lw=1.5, alpha=0.8)
        ax.plot(markers[0, 0], markers[0, 1], "o", color=color, ms=5)
    xy = result.trajectory_xy
    ax.plot(xy[:, 0], xy[:, 1], color="tab:red", lw=1.2, label="mean marker")
    ax.set_aspect("equal")
    r = result.field_radius + 0.3
    ax.set_xlim(-r, r)
    ax.set_ylim(-r, r)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(f"{result.controller}, seed {result.seed}: {result.cycles_per_meter:.2f} cycles/m, "
                 f"{'escaped' if result.escaped else 'did not escape'}, {result.jams} jams", fontsize=10)
    ax.legend(loc="upper right", fontsize=8)
    path = Path(path)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path
