"""The module's hardware interface: read the two encoders, write a motor command.

``SimulatedHardware`` talks to the world process over Zenoh (world/encoders in,
module/<i>/command out). A real module replaces only this class with a driver
that reads its encoders and drives its motor with the same two calls; the
loop and the control update do not change (ros2_control's read/update/write).
"""
from __future__ import annotations

import time
from typing import Protocol

import msgspec

from transport import keys
from transport.inbox import Delivery, Inbox
from transport.messages import EncoderReading, MotorCommand
from transport.messages import INCARNATION, encode
from transport.rejections import INCONSISTENT
from transport.session import Decoder, declare_control_publisher, matching
from transport.rejections import REPLAYED
from transport.staleness import DelayBaseline, NewerGate

ENCODERS = "encoders"


class Reading(msgspec.Struct, frozen=True):
    """One encoder read: motor and output angle (rad), the reading's time (s) and world tick (a Struct: one per frame)."""

    motor: float
    output: float
    t: float
    tick: int
    received: float  # local monotonic time of arrival
    fresh_at: float  # when it would have arrived on time (DelayBaseline); its age is now - fresh_at
    sync: int = 0  # +1 whenever the ticks start over (a restarted world, or a re-sync after a bad tick)


class Hardware(Protocol):
    def read(self) -> Reading | None:
        """The newest reading not returned before, or None."""

    def write(self, motor_angle: float, mode: str, t: float, tick: int) -> None:
        """Command the motor (rad, already within the joint range)."""


class SimulatedHardware:
    """Encoders from the world's EncoderReading frames, commands as MotorCommand messages."""

    def __init__(self, session, inbox: Inbox, robot: str, index: int, n_modules: int, decoder: Decoder):
        self.robot, self.index, self.n_modules = robot, index, n_modules
        self.decoder = decoder
        self._newest: Reading | None = None
        self._fresh = False
        self._seq = 0
        self._delay = DelayBaseline()
        self._sync = 0
        self._ticks = NewerGate()  # ticks newer within the world's incarnation (transport.staleness)
        self.bind(session, inbox)

    def bind(self, session, inbox: Inbox) -> None:
        """The command publisher and the encoder subscription on a session (again after a reopen)."""
        self._pub = declare_control_publisher(session, keys.module_command(self.robot, self.index))
        inbox.subscribe(keys.world_encoders(self.robot), ENCODERS)

    def heard(self) -> bool:
        """Does a subscriber (the world) match the command key now? Zenoh's own declaration state."""
        return matching(self._pub.matching_status)

    def accept(self, delivery: Delivery, now: float) -> bool:
        """Take an encoder frame from the inbox; True if it was valid and newer."""
        msg = self.decoder.decode(delivery.raw, now)
        if msg is None:
            return False
        if msg.n_modules != self.n_modules:
            self.decoder.counter.reject(delivery.raw.key, INCONSISTENT, now,
                                        f"frame of {msg.n_modules} modules, robot has {self.n_modules}")
            return False
        ticks, inc, tick = self._ticks, msg.inc, msg.tick
        if not ticks.accepts(inc, tick, now):
            if not ticks.is_duplicate(inc, tick):  # not the world's resend of a tick read
                self._ticks = ticks = ticks.refuse()
                self.decoder.counter.reject(delivery.raw.key, REPLAYED, now,
                                            f"tick {tick} after {ticks.last} (incarnation {inc:#x})")
            return False
        if ticks.last is not None and not (inc == ticks.inc and tick > ticks.last):
            self._sync += 1  # ticks start over: a restarted world, or a re-sync past an extreme tick
            if inc != ticks.inc:  # another process: its own clock
                self._delay = DelayBaseline()
        self._ticks = ticks.accept(inc, tick, now)
        stamp, index = msg.stamp, self.index
        self._delay = delay = self._delay.seen(stamp, now)
        self._newest = Reading(msg.motor_angle[index], msg.output_angle[index], msg.t, tick, now,
                               delay.effective_arrival(stamp, now), self._sync)
        self._fresh = True
        return True

    def peek(self) -> Reading | None:
        """The newest reading, returned or not."""
        return self._newest

    def read(self) -> Reading | None:
        if not self._fresh:
            return None
        self._fresh = False
        return self._newest

    def write(self, motor_angle: float, mode: str, t: float, tick: int) -> None:
        self._seq += 1
        self._pub.put(encode(MotorCommand(robot=self.robot, inc=INCARNATION, index=self.index, stamp=time.monotonic(),
                                          seq=self._seq, tick=tick, t=t, motor_angle=motor_angle, mode=mode)))

    def close(self) -> None:
        self._pub.undeclare()


def encoder_decoder(robot: str, counter=None) -> Decoder:
    return Decoder(robot, EncoderReading, **({"counter": counter} if counter is not None else {}))
