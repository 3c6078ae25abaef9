"""Figures of `snake bench fig6` and `snake bench spacing` (matplotlib, imported lazily)."""
from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from sim_world.trial import TrialConfig


def _pyplot():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def plot_fig6_bars(rows: list[dict], floor: float, path: Path, board: str = "paper") -> None:
    """Mean cycles per metre with 95 % bootstrap-interval bars, in the style of the paper's Fig. 6."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(10, 4.5), constrained_layout=True)
    x = np.arange(len(rows))
    means = np.array([r["mean_cycles_per_meter"] for r in rows])
    ci = np.array([r["ci95_cycles_per_meter"] for r in rows]).reshape(-1, 2)
    errors = np.clip(np.vstack([means - ci[:, 0], ci[:, 1] - means]), 0.0, None)
    ax.bar(x, means, yerr=errors, color="#c0392b", capsize=4, width=0.6)
    ax.axhline(floor, color="k", ls="--", lw=1, label=f"slip-free limit {floor:.2f}")
    for xi, r in zip(x, rows):
        ax.text(xi, 0, f"{r['escaped']}/{r['trials']}", ha="center", va="bottom", color="w", fontsize=8)
    ax.set_xticks(x, [r["controller"] for r in rows], rotation=20)
    ax.set_ylabel("time to traverse (cycles per metre)")
    ax.set_title(f"{board} board: mean and 95 % bootstrap interval (escapes inside the bars)")
    ax.legend()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def plot_trajectories(results: list[dict], controllers: list[str], path: Path) -> None:
    """Top views, one panel per controller: pegs of the first seed, every seed's path."""
    plt = _pyplot()
    cols = min(4, len(controllers))
    rows = int(np.ceil(len(controllers) / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(4 * cols, 4 * rows), squeeze=False, constrained_layout=True)
    for ax, name in zip(axes.flat, controllers):
        mine = [r for r in results if r["controller"] == name]
        if mine:
            pegs = np.array(mine[0]["pegs_xy"]).reshape(-1, 2)
            ax.plot(pegs[:, 0], pegs[:, 1], ".", color="0.7", ms=3)
        for r in mine:
            ax.plot(r["trajectory"]["x"], r["trajectory"]["y"], lw=1, color="C0" if r["escaped"] else "C3")
        ax.set_aspect("equal")
        ax.set_title(f"{name} (red: did not escape)", fontsize=9)
    for ax in list(axes.flat)[len(controllers):]:
        ax.axis("off")
    fig.savefig(path, dpi=90)
    plt.close(fig)


def plot_best_controller(config: TrialConfig, out: Path) -> None:
    """Re-run the best controller's trial with its trace: top view, shape parameters, windows over s, t."""
    from head_planner.shape_plot import plot_shape_record
    from sim_world.plot import plot_trial
    from sim_world.trial import run_trial

    name, seed = config.controller, config.seed
    result = run_trial(replace(config, record_controller=True))
    plot_trial(result, out / f"best_{name}_top.png")
    trace = result.controller_trace
    if not trace or not trace.get("t"):
        return
    from head_planner.controller import controller_params

    params = controller_params(name, initial_phase=result.initial.phase)
    record = dict(trace, controller=f"{name} in the pegs, seed {seed}", rate_hz=None, pushes=[],
                  joint_s=_joint_s(len(trace["theta_d"][0])), omega_t=params.wave.omega_t,
                  initial_phase=result.initial.phase, nominal_omega_s=params.wave.omega_s,
                  nominal_amplitude=params.wave.amplitude)
    plot_shape_record(record, str(out / f"best_{name}_shape.png"))


def _joint_s(n_active: int) -> list[float]:
    from head_planner.body import active_joint_arc_lengths
    return active_joint_arc_lengths(2 * n_active).tolist()


def plot_spacing(results: list[dict], controllers: list[str], kinds: tuple, spacings: list[float], path: Path) -> None:
    """Cycles per metre against spacing, one panel per peg layout, a line per controller."""
    plt = _pyplot()
    fig, axes = plt.subplots(1, len(kinds), figsize=(5 * len(kinds), 4), sharey=True, constrained_layout=True)
    for ax, kind in zip(np.atleast_1d(axes), kinds):
        for name in controllers:
            means, errs = [], []
            for spacing in spacings:
                cpm = np.array([r["cycles_per_meter"] for r in results
                                if r["kind"] == kind and r["controller"] == name and r["spacing"] == spacing])
                means.append(cpm.mean() if len(cpm) else np.nan)
                errs.append(cpm.std(ddof=1) / np.sqrt(len(cpm)) if len(cpm) > 1 else 0.0)
            ax.errorbar(spacings, means, yerr=errs, marker="o", capsize=3, label=name)
        ax.set(title=f"{kind} pegs", xlabel="spacing (m)")
        ax.set_yscale("log")
    np.atleast_1d(axes)[0].set_ylabel("cycles per metre")
    np.atleast_1d(axes)[0].legend(fontsize=8)
    fig.savefig(path, dpi=100)
    plt.close(fig)
