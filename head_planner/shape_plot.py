"""Figures for `snake shape` (and the best controller of a trial): the paper's Figs. 1-4.

Imported only when a plot is asked for; module computers never need matplotlib.
"""
from __future__ import annotations

import numpy as np


def window_field(record: dict, s_grid: np.ndarray, key: str) -> np.ndarray:
    """A window parameter over (t, s): the value of the window covering each s."""
    field = np.full((len(record["t"]), len(s_grid)), np.nan)
    for k, windows in enumerate(record["windows"]):
        for w in windows:
            inside = (s_grid >= w["start"]) & (s_grid < w["end"])
            field[k, inside] = w[key]
    return field


def plot_shape_record(record: dict, path: str) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = np.array(record["t"])
    joint_s = np.array(record["joint_s"])
    theta = np.array(record["theta_d"])
    deviation = np.array(record["phase"]) - (record["initial_phase"] + record["omega_t"] * t)
    fig, axes = plt.subplots(2, 2, figsize=(12, 8), constrained_layout=True)
    fig.suptitle(f"snake shape: {record['controller']}")
    s_grid = np.linspace(0, 1, 200)
    pushes = record.get("pushes", [])

    ax = axes[0, 0]
    if record["windows"] and any(record["windows"]):
        for key, nominal, label in (("omega_s", record["nominal_omega_s"], "ωs / ωs,0"),
                                    ("amplitude", record["nominal_amplitude"], "A / A0")):
            field = window_field(record, joint_s, key) / nominal
            for p in sorted({p["joint"] for p in pushes} or {len(joint_s) // 2}):
                ax.plot(t, field[:, p], label=f"{label} at joint {p}")
    ax.axhline(1.0, color="k", lw=0.5)
    ax.set(title="shape parameters at the pushed (or middle) joint (Fig. 1)", xlabel="t (s)")
    ax.legend(loc="best", fontsize=8)

    ax = axes[0, 1]
    ax.plot(t, deviation, color="C3")
    ax.set(title="temporal phase Ωt − ωT t (Fig. 4)", xlabel="t (s)", ylabel="rad")

    ax = axes[1, 0]
    if any(record["windows"]):
        field = window_field(record, s_grid, "omega_s")
        mesh = ax.pcolormesh(s_grid, t, field, shading="auto", cmap="viridis")
        fig.colorbar(mesh, ax=ax, label="ωs,j (rad per body length)")
        for k in range(0, len(t), max(1, len(t) // 400)):
            for w in record["windows"][k]:
                for edge in (w["start"], w["end"]):
                    if 0 <= edge <= 1:
                        ax.plot(edge, t[k], ",", color="w")
    for s in joint_s:
        ax.axvline(s, color="k", lw=0.3)
    ax.set(title="windows over s and t, joints as lines (Figs. 2-3)", xlabel="s", ylabel="t (s)")

    ax = axes[1, 1]
    mesh = ax.pcolormesh(joint_s, t, theta, shading="nearest", cmap="coolwarm")
    fig.colorbar(mesh, ax=ax, label="θd (rad)")
    ax.set(title="joint setpoints", xlabel="s", ylabel="t (s)")
    for p in pushes:
        for a in (axes[0, 0], axes[0, 1]):
            a.axvspan(p["start"], p["end"], color="0.85", zorder=0)
    fig.savefig(path, dpi=90)
    plt.close(fig)
