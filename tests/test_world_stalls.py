"""The realtime world counts its stalls: episodes of ticks that started late by more than a module's encoder timeout."""
import pytest

from sim_world.process import STALL_S, StallMeter


def test_a_stall_is_counted_once_however_many_late_ticks_it_makes_up():
    meter = StallMeter()
    for late in (0.0, 0.002, 0.06, 0.05, 0.04, 0.001, 0.07, 0.3, 0.26, 0.02, 0.0):
        meter.see(late)
    assert meter.count == 2 and meter.longest == pytest.approx(0.3)


def test_late_ticks_within_the_threshold_are_no_stall():
    meter = StallMeter()
    for late in (0.0, STALL_S, 0.01, STALL_S):
        meter.see(late)
    assert meter.count == 0 and meter.longest == STALL_S
