"""The one read -> update -> write loop of the head and the modules, with the waiting policy passed in.

As ros2_control's controller manager: the loop waits, reads the inputs, calls
the pure update and writes the outputs. What a process computes lives in its
:class:`Controller`; when it runs lives in the waiting policy:

- :class:`Barrier`: sleep until an input arrives or the controller's
  ``wake_at`` passes, then read. Lockstep uses it (tick k runs once its
  inputs of tick k are here, or their wait ran out: ``read`` decides), and so
  does a realtime module, whose update follows its inputs (a new encoder
  frame, a new head state) with a timer when none comes.
- :class:`Periodic`: a fixed rate on the wall clock (transport.runtime.FixedRate).

Staleness, dead reckoning and the safe stop are not here: they are in the
pure update (modules.core, modules.policy, head_planner), which gets the
inputs' ages from ``read``. The loop only orders the calls, so the lockstep
result is the in-process trial's, bit for bit.
"""
from __future__ import annotations

import time
from typing import Any, Callable, Generic, Protocol, TypeVar

from transport.runtime import FixedRate, StopFlag

I = TypeVar("I")  # noqa: E741 - the inputs of one update
O = TypeVar("O")


class Controller(Protocol[I, O]):
    """One process's I/O around its pure update."""

    def wake_at(self) -> float:
        """Monotonic time by which a :class:`Barrier` wakes without input (re-sends, timeouts, timers)."""

    def read(self, now: float, late: float) -> I | None:
        """Take what arrived and judge it; the inputs of an update, or None for no update now.

        ``late``: how late this wake-up is against the policy's schedule (0 for a barrier).
        """

    def update(self, inputs: I, now: float) -> O:
        """The pure update on ``inputs``."""

    def write(self, outputs: O, now: float) -> None:
        """Publish the update's outputs."""

    def idle(self, now: float) -> None:
        """No update this wake-up (``read`` gave None): re-sends and status only."""


class Waiting(Protocol):
    def wait(self, controller: Controller, stop: StopFlag) -> float:
        """Block until the loop should read; returns how late that is (s)."""


class Barrier:
    """Wake on the next input or at the controller's ``wake_at`` (bounded to 0.1 s steps for the stop flag).

    ``wait_input(timeout)`` blocks until an input waits or ``timeout`` s passed
    (transport.inbox.Inbox.wait), releasing the GIL: no polling, and the loop
    runs as soon as a sample arrives.
    """

    def __init__(self, wait_input: Callable[[float], Any]):
        self.wait_input = wait_input

    def wait(self, controller: Controller, stop: StopFlag) -> float:
        self.wait_input(min(0.1, max(0.0, controller.wake_at() - time.monotonic())))
        return 0.0


class Periodic:
    """A fixed rate (transport.runtime.FixedRate): wake at every ``period``, late ticks not made up."""

    def __init__(self, period: float):
        self.clock = FixedRate(period)

    @property
    def missed(self) -> int:
        return self.clock.missed

    def wait(self, controller: Controller, stop: StopFlag) -> float:
        return self.clock.wait(stop)


class Loop(Generic[I, O]):
    """``run``: wait (the policy), read, update, write, until ``stop``; ``updates`` counts the updates."""

    def __init__(self, controller: Controller[I, O], waiting: Waiting):
        self.controller, self.waiting = controller, waiting
        self.updates = 0

    def run(self, stop: StopFlag) -> None:
        c = self.controller
        while not stop:
            late = self.waiting.wait(c, stop)
            if stop:
                break
            now = time.monotonic()
            inputs = c.read(now, late)
            if inputs is None:
                c.idle(now)
                continue
            outputs = c.update(inputs, now)
            c.write(outputs, now)
            self.updates += 1


def run(controller: Controller, waiting: Waiting, stop: StopFlag) -> Loop:
    """Run ``controller`` under ``waiting`` until ``stop``; the loop, for its counts."""
    loop: Loop = Loop(controller, waiting)
    loop.run(stop)
    return loop
