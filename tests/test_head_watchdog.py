"""The head watches its robot, and a robot taken by another head comes back.

- pure: ``watch_robot`` names the modules that follow another epoch or stopped answering;
  ``epoch_to_follow`` (modules.policy) obeys the highest epoch until its head has been
  silent for ``epoch_silence``, then any live one; a module's ``Received`` keeps to it;
- lockstep, real processes: a foreign head with a higher epoch takes the modules, the real
  head reports itself degraded and logs which modules follow the other epoch; once the
  foreign head is killed, every module returns to the real head's broadcasts and the run
  ends whole;
- a lockstep head left behind by its robot (the modules went on under a foreign head, or
  without a late one) rejoins the tick most of its modules reached, and one module's
  feedback, a forged tick say, does not move it.
"""
from __future__ import annotations

import json
import os
import signal
import time
from types import SimpleNamespace

import pytest

from head_planner.process import LockstepHead, RobotWatch, watch_robot
from modules.policy import (
    FALLBACK_EPOCH, IGNORE_EPOCH, NEW_EPOCH, SAME_EPOCH, Deadlines, epoch_to_follow, outranks,
)
from modules.process import Received
from systemrun import finish, start


# -- the lockstep head's tick ---------------------------------------------------------------
def _head_behind(feedback):
    """A LockstepHead at tick 10 of a robot with active modules 0, 2, 4, handed `feedback`
    (index, tick) once; its budget for the tick has run out."""
    import logging

    queue = [SimpleNamespace(index=i, tick=k, t=0.005 * k, torque=0.1, output_angle=0.2) for i, k in feedback]
    h = SimpleNamespace(spec=SimpleNamespace(active=[0, 2, 4]), args=SimpleNamespace(input_timeout=0.05),
                        gone=lambda: set(), collect=lambda timeout: [queue.pop() for _ in list(queue)],
                        log=logging.getLogger("test"), state=SimpleNamespace(t=0.05))
    head = LockstepHead(h, 10, time.monotonic() - 1.0)
    return head, head.read(time.monotonic(), 0.0)


def test_a_lockstep_head_behind_its_robot_rejoins_the_tick_most_modules_reached():
    head, inputs = _head_behind([(0, 400), (2, 400), (4, 399)])
    assert head.k == 400 and set(head.got) == {0, 2}
    torques, _angles, t = inputs
    assert t == pytest.approx(2.0) and list(torques[:2]) == [0.1, 0.1]
    head, _ = _head_behind([(0, 700), (2, 400)])  # the newest tick two of three reached
    assert head.k == 400 and set(head.got) == {2} and head.ahead[0].tick == 700


def test_one_modules_feedback_from_far_ahead_does_not_move_the_lockstep_head():
    head, inputs = _head_behind([(2, 2**40)])
    assert head.k == 10 and head.got == {} and inputs[2] == pytest.approx(0.05)


def test_a_lockstep_module_behind_its_world_acts_within_its_budget_however_fast_frames_come():
    """Frames that come faster than the module's wait for a missing broadcast do not restart it."""
    from modules.process import LockstepModule

    frames = []
    spec = SimpleNamespace(is_active=True, is_cpg=False)
    p = SimpleNamespace(spec=spec, args=SimpleNamespace(input_timeout=0.05, resend=1.0),
                        inbox=SimpleNamespace(drain=lambda: []), hw=SimpleNamespace(peek=lambda: frames[-1]),
                        rx=SimpleNamespace(shapes={}, newest_shape=None), dispatch=None)
    module = LockstepModule(p)  # type: ignore[arg-type]
    t0 = time.monotonic()
    for k in range(12):  # a frame every 10 ms, none of whose broadcasts ever comes
        frames.append(SimpleNamespace(tick=k, sync=0, received=t0 + 0.01 * k, t=0.005 * k, motor=0.0, output=0.0))
        got = module.read(t0 + 0.01 * k + 0.009, 0.0)
        if got is not None:
            break
    assert got is not None and got[0].tick == 5  # 50 ms after the first frame it waited on
    assert got[1].shape is None


# -- pure ----------------------------------------------------------------------------------
def test_watch_names_modules_on_another_epoch_and_silent_ones():
    last = {0: (1, 10.0), 2: (5, 10.0), 4: (1, 7.0), 6: (0, 10.0)}  # module -> (shape_epoch, arrival)
    w = watch_robot(last, (0, 2, 4, 6, 8), own_epoch=1, now=10.1, silent_after=1.0)
    assert w.foreign == {2: 5} and w.silent == frozenset({4}) and w.degraded
    # 0 is "no broadcast obeyed yet", 8 never heard (start-up: the alive list shows it), neither degrades
    assert not watch_robot({0: (1, 10.0), 6: (0, 10.0)}, (0, 6, 8), 1, 10.1, 1.0).degraded
    assert RobotWatch({}, frozenset()).degraded is False


def test_a_silent_module_is_not_judged_by_its_old_epoch():
    w = watch_robot({2: (5, 0.0)}, (2,), own_epoch=1, now=5.0, silent_after=1.0)
    assert w.silent == frozenset({2}) and w.foreign == {}


def test_the_highest_epoch_rules_until_its_head_falls_silent():
    assert outranks(2, 1) and not outranks(1, 1) and not outranks(0, 1)
    assert epoch_to_follow(-1, None, 1, 0.0, 1.0) == NEW_EPOCH  # the first broadcast
    assert epoch_to_follow(1, 5.0, 1, 5.1, 1.0) == SAME_EPOCH
    assert epoch_to_follow(1, 5.0, 7, 5.1, 1.0) == NEW_EPOCH
    assert epoch_to_follow(7, 5.0, 1, 5.5, 1.0) == IGNORE_EPOCH  # the foreign head still speaks
    assert epoch_to_follow(7, 5.0, 1, 5.999, 1.0) == IGNORE_EPOCH
    assert epoch_to_follow(7, 5.0, 1, 6.0, 1.0) == FALLBACK_EPOCH  # silent for its deadline: the live one
    assert Deadlines().epoch_silence > Deadlines().shape_grace  # a late broadcast is not a lost head


def _shape(epoch: int, tick: int = 0):
    return SimpleNamespace(epoch=epoch, tick=tick, sender=f"h{epoch}", inc=epoch)


def test_a_module_returns_to_the_live_head_once_the_foreign_one_is_silent():
    rx = Received(silence=1.0)
    assert rx.add_shape(_shape(1, 0), 0.0) == NEW_EPOCH
    assert rx.add_shape(_shape(5, 1), 0.5) == NEW_EPOCH  # a foreign head with a higher epoch takes it
    assert rx.add_shape(_shape(1, 1), 0.6) == IGNORE_EPOCH and rx.epoch == 5
    assert rx.add_shape(_shape(5, 2), 1.0) is None  # the foreign head speaks: kept
    assert rx.add_shape(_shape(1, 2), 1.9) == IGNORE_EPOCH  # 0.9 s of silence: not yet
    assert rx.add_shape(_shape(1, 3), 2.0) == FALLBACK_EPOCH  # 1 s: back to the live head
    assert rx.epoch == 1 and rx.newest_shape[0].tick == 3 and list(rx.shapes) == [3]
    assert rx.add_shape(_shape(5, 4), 2.1) == NEW_EPOCH  # a foreign head that speaks again outranks it
    assert rx.old_epoch == 2


# -- lockstep, real processes ----------------------------------------------------------------
def _events(path) -> list[dict]:
    out: list[dict] = []
    if not path.exists():
        return out
    for line in path.read_text(errors="replace").splitlines():
        if "EVENT " in line:
            try:
                out.append(json.loads(line.split("EVENT ", 1)[1]))
            except json.JSONDecodeError:
                pass
    return out


def test_lockstep_robot_returns_to_its_head_after_a_foreign_head_goes_silent(tmp_path):
    from transport.config import free_tcp_endpoint

    robot, hub, n = "watchdog", free_tcp_endpoint(), 6
    logs, result = tmp_path / "logs", tmp_path / "result.json"
    launcher = start("launch", "--modules", str(n), "--duration", "20", "--seed", "1", "--robot", robot,
                     "--hub", hub, "--json", str(result), "--log-dir", str(logs), "--no-stop-on-escape")
    rogue = None
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and not any(e["event"] == "first_tick" for e in _events(logs / "world.log")):
            time.sleep(0.2)
        rogue = start("head", "--modules", str(n), "--robot", robot, "--hub", hub, "--epoch", "9", "--id", "rogue",
                      "--mode", "lockstep", stderr=open(tmp_path / "rogue.log", "w"))
        taken = time.monotonic() + 60
        while time.monotonic() < taken and not any(e["event"] == "module_epoch" and e.get("foreign")
                                                   for e in _events(logs / "head.log")):
            time.sleep(0.2)
        time.sleep(1.0)
        os.killpg(rogue.pid, signal.SIGKILL)
        rogue.wait(10)
        code, _out, err = finish(launcher, 240)
    finally:
        for p in (rogue, launcher):
            if p is not None and p.poll() is None:
                os.killpg(p.pid, signal.SIGKILL)
    assert code == 0, err[-3000:]
    head = _events(logs / "head.log")
    foreign = [e for e in head if e["event"] == "module_epoch" and e.get("foreign")]
    assert foreign and {e["epoch"] for e in foreign} == {9}, head[-20:]
    assert any(e["event"] == "robot_watch" and e["degraded"] for e in head)
    # every active module took the foreign epoch and then came back to the head's (1)
    for m in range(0, n, 2):
        ev = [e for e in _events(logs / f"module{m}.log") if e["event"] == "epoch"]
        assert [e["epoch"] for e in ev][-2:] == [9, 1], (m, ev)
        assert ev[-1]["fallback"] is True
        status = [e for e in _events(logs / f"module{m}.log") if e["event"] == "status"]
        assert status[-1]["status"] == "ok", (m, status[-3:])
    back = [e for e in head if e["event"] == "robot_watch"]
    assert back[-1]["degraded"] is False, back  # the head saw its robot whole again
    assert not json.loads(result.read_text()).get("partial")
