"""The head's per-window eq. (7) step in plain floats is admittance_step and np.clip, bit for bit."""
import numpy as np

from head_planner.core.admittance import Admittance, admittance_step
from head_planner.head import _comply


def _reference(value, rate, nominal, force, gains, dt, bounds=None):
    """The array form: admittance_step on the deviations, then np.clip and a stopped rate."""
    deviation, rate = admittance_step(np.asarray(value) - nominal, np.asarray(rate), np.asarray(force), gains, dt)
    value = nominal + deviation
    if bounds is not None and (value.min() < bounds[0] or value.max() > bounds[1]):
        clipped = np.clip(value, *bounds)
        rate = np.where(clipped != value, 0.0, rate)
        value = clipped
    return value, rate


def test_plain_float_step_matches_the_array_form_bit_for_bit():
    rng = np.random.default_rng(7)
    gains = Admittance(mass=0.917, damping=11.0, stiffness=3.0)
    for case in range(400):
        n = int(rng.integers(1, 14))
        value = (0.785 + rng.normal(0, 0.6, n)).tolist()
        rate = rng.normal(0, 3, n).tolist()
        force = rng.normal(0, 20 if case % 3 else 200, n).tolist()  # every third case hits the bounds hard
        if case % 50 == 0:
            force[0] = float("nan")  # numpy's min of a NaN is NaN: no bound stops it
        bounds = (0.0, 1.5708) if case % 4 else None
        got = _comply(value, rate, 0.785, force, gains, 0.01, bounds)
        want = _reference(value, rate, 0.785, force, gains, 0.01, bounds)
        for g, w in zip(got, want):
            assert np.array_equal(np.asarray(g), w, equal_nan=True)
            assert [np.signbit(x) for x in g] == np.signbit(w).tolist()  # zeros keep their sign
