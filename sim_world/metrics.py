"""The paper's metric and our jam count, from the motion-capture path (pure numpy).

* distance: arc length of the mean marker's path after a moving average over one
  nominal gait period (the body wave's lateral sway of the mean marker repeats every
  period, so the average removes it and leaves the progress). The ends are padded
  with the first and last sample so the smoothed path spans the whole trial.
* cycles: nominal body-wave cycles, omega_T t / 2 pi, the same clock for every
  controller (CPGs included).
* cycles per metre = cycles / distance: the paper's "time to traverse".
* unstable: the mean marker faster than `blowup_speed` (a numerical blow-up, e.g.
  a controller fighting the SEA spring at high gain): the trial stops there, the
  distance counts up to that moment and the cycles to the time limit.
* loads: mean, 95th percentile and maximum of |tau_ext| (N*m) over the active joints
  and every control tick, the evidence that the pegs load the body.
* a jam: a run of >= `jam_min_cycles` consecutive nominal cycles in each of which the
  smoothed mean marker advanced less than `jam_advance` (m). The slip-free advance is
  about 0.65 m per cycle, a glide among pegs about 0.3 m, so 0.05 m is a stall.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class MetricParams:
    jam_advance: float = 0.05  # m per nominal cycle
    jam_min_cycles: int = 2
    #: A body whose mean marker moves faster than this over `blowup_window` has left
    #: physics: the slip-free gait moves it at 0.26 m/s, and a body wedged in a pinch
    #: whose wound-up SEA springs let go shoots out at up to ~1.1 m/s, which is physics
    #: and goes on. The trial stops as unstable and counts as jammed from there to its
    #: time limit.
    blowup_speed: float = 3.0  # m/s
    blowup_window: float = 0.05  # s


def smooth_path(xy: np.ndarray, window: int) -> np.ndarray:
    """Moving average of a path (n, 2) over `window` samples, edge-padded, same length."""
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    window = max(1, min(int(window), len(xy)))
    if window == 1 or len(xy) < 2:
        return xy.copy()
    left = window // 2
    padded = np.pad(xy, ((left, window - 1 - left), (0, 0)), mode="edge")
    csum = np.cumsum(np.vstack([np.zeros((1, 2)), padded]), axis=0)
    return (csum[window:] - csum[:-window]) / window


def arc_length(xy: np.ndarray) -> float:
    """Sum of segment lengths of a path (n, 2)."""
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    return float(np.sum(np.hypot(*np.diff(xy, axis=0).T))) if len(xy) > 1 else 0.0


def nominal_cycles(omega_t: float, t: float) -> float:
    return omega_t * t / (2.0 * np.pi)


def cycles_per_meter(cycles: float, distance: float) -> float:
    """Time to traverse; a trial that never moved gets cycles / 1 mm rather than infinity."""
    return cycles / max(distance, 1e-3)


def jam_runs(smoothed: np.ndarray, samples_per_cycle: int, params: MetricParams) -> tuple[int, int]:
    """(number of jams, number of stalled cycles inside jams) of a smoothed path."""
    per_cycle = np.asarray(smoothed)[:: max(1, int(samples_per_cycle))]
    if len(per_cycle) < 2:
        return 0, 0
    stalled = np.hypot(*np.diff(per_cycle, axis=0).T) < params.jam_advance
    jams = jammed = run = 0
    for s in list(stalled) + [False]:
        if s:
            run += 1
            continue
        if run >= params.jam_min_cycles:
            jams, jammed = jams + 1, jammed + run
        run = 0
    return jams, jammed


def load_summary(abs_torque: np.ndarray) -> dict[str, float]:
    """{"mean_abs_torque", "p95_abs_torque", "max_abs_torque"} of |tau_ext| samples, N*m (0 if none)."""
    values = np.asarray(abs_torque, dtype=float).ravel()
    if len(values) == 0:
        return {"mean_abs_torque": 0.0, "p95_abs_torque": 0.0, "max_abs_torque": 0.0}
    return {"mean_abs_torque": float(values.mean()), "p95_abs_torque": float(np.percentile(values, 95)),
            "max_abs_torque": float(values.max())}
