"""transport.loop: the order of the calls, idle on no update, the stop flag, the Barrier's wake-up bound."""
from __future__ import annotations

from transport import loop
from transport.runtime import StopFlag


class Script:
    """A controller that updates on every other wake-up and stops after ``n`` wake-ups."""

    def __init__(self, stop: StopFlag, n: int):
        self.stop, self.n, self.calls, self.wakes = stop, n, [], 0

    def wake_at(self) -> float:
        return -1.0  # in the past: the barrier does not sleep

    def read(self, now: float, late: float):
        self.wakes += 1
        if self.wakes >= self.n:
            self.stop.set()
        self.calls.append("read")
        return self.wakes if self.wakes % 2 == 0 else None

    def update(self, inputs, now: float):
        self.calls.append("update")
        return inputs * 10

    def write(self, outputs, now: float) -> None:
        self.calls.append(("write", outputs))

    def idle(self, now: float) -> None:
        self.calls.append("idle")


def test_read_update_write_in_order_idle_when_read_gives_none():
    stop = StopFlag()
    timeouts = []
    c = Script(stop, 4)
    ran = loop.run(c, loop.Barrier(timeouts.append), stop)
    assert c.calls == ["read", "idle", "read", "update", ("write", 20), "read", "idle", "read", "update",
                       ("write", 40)]
    assert ran.updates == 2
    assert timeouts == [0.0] * 4  # a deadline in the past: no sleep


def test_barrier_waits_at_most_a_tenth_of_a_second_per_step():
    import time

    class Later(Script):
        def wake_at(self) -> float:
            return time.monotonic() + 5.0

    stop = StopFlag()
    timeouts: list[float] = []
    loop.run(Later(stop, 1), loop.Barrier(timeouts.append), stop)
    assert timeouts == [0.1]


def test_a_stop_before_the_first_wake_runs_nothing():
    stop = StopFlag()
    stop.set()
    c = Script(stop, 10)
    assert loop.run(c, loop.Barrier(lambda t: None), stop).updates == 0 and c.calls == []
