"""Fault injection over a real network: every process on its own namespace host, Zenoh between them.

Each test runs one realtime lab run of a 6-module robot (deploy.faultlab.faults) with
several faults in sequence, then compares the injectors' record with what the
processes reported. The targets (docs/faults.md) are asserted with a margin for a loaded
2-core machine (the figures measured go to the test output, `-rA`); the full
18-module, 10-seed runs are `snake faults` (docs/faults.md).
"""
import json

import pytest

from deploy.faultlab.faults import Fault, Scenario, analyse, run_scenario
from deploy.faultlab.netlab import available

usable, why = available()
pytestmark = pytest.mark.skipif(not usable, reason=why)


def run(tmp_path, name, *faults, **kw) -> dict:
    sc = Scenario(name, "test", tuple(faults), **kw)
    out = run_scenario(sc, tmp_path / name, prefix=f"sft{abs(hash(name)) % 1000}")
    row = analyse(out)
    print(json.dumps(row, indent=1, default=str))  # the measured figures, in the test report
    assert row["crashes"] == [], row["crashes"]
    assert row["within_limits"] is not False, f"a joint was commanded to {row['max_abs_command']} rad"
    return row


def fault(row, kind):
    return next(f for f in row["faults"] if f["kind"] == kind)


def test_a_module_cut_off_from_the_head_alone_rejoins_after_the_cut(tmp_path):
    # module 2 and the head drop each other's packets for 2 s, more than the 1 s lease, while both
    # keep their links to everyone else: Zenoh alone does not link them again (docs/faults.md)
    row = run(tmp_path, "cut", Fault("cut", 2.0, 2.0, target=2), duration=7.0)
    cut = fault(row, "cut")
    assert cut["detection_ms"] is not None and cut["detection_ms"] <= 250, cut
    assert cut["recovery_ms"] is not None and cut["recovery_ms"] <= 2500, cut  # typically 0.4-1.3 s
    assert cut["working_at_end"] >= 0.5, cut  # and still working: not a backlog's moment
    assert not set(row["modules_safe_stopped"]) - {2}, row


def test_module_killed_frozen_partitioned_is_dropped_and_rejoins(tmp_path):
    row = run(tmp_path, "modules",
              Fault("kill_restart", 2.0, 1.0, target=2), Fault("freeze", 4.5, 2.0, target=4),
              Fault("partition", 8.0, 2.0, target=0), duration=15.0)
    kill, freeze, cut = fault(row, "kill_restart"), fault(row, "freeze"), fault(row, "partition")
    # targets: detection <= 100 ms (asserted with margin), rejoin <= 1 s
    assert kill["detection_ms"] is not None and kill["detection_ms"] <= 250, kill
    assert kill["drop_reason"] in ("token", "age"), kill  # whichever the head noticed first
    assert freeze["detection_ms"] is not None and freeze["detection_ms"] <= 250, freeze
    assert cut["detection_ms"] is not None and cut["detection_ms"] <= 250, cut
    assert kill["recovery_ms"] is not None and kill["recovery_ms"] <= 2500, kill
    assert freeze["recovery_ms"] is not None and freeze["recovery_ms"] <= 2500, freeze
    # after a partition longer than the lease Zenoh's links usually come back in 0.1-0.4 s; when they
    # do not, the module reopens its session once one input has been silent for 2 s (docs/faults.md):
    # the run goes on 5 s past the partition, so that path has the time to show
    assert cut["recovery_ms"] is not None and cut["recovery_ms"] <= 2500, cut
    # and still working at the end: a rejoin after a partition can be a backlog's moment, then nothing
    assert all(f["working_at_end"] >= 0.5 for f in (kill, freeze, cut)), (kill, freeze, cut)
    # the resumed module acted on fresh data only: no position command from old encoders reached the world
    assert freeze["resumed_logged"]
    assert freeze["stale_after_resume"] == 0, freeze
    # the modules no fault touched kept the gait (the touched ones may safe-stop: reported)
    assert not set(row["modules_safe_stopped"]) & {1, 3, 5}, row
    print("modules that safe-stopped:", row["modules_safe_stopped"])


def test_standby_takes_over_when_the_head_is_killed(tmp_path):
    row = run(tmp_path, "standby", Fault("head_kill", 2.5), standby=True, duration=5.0)
    kill = fault(row, "head_kill")
    # target: takeover <= 200 ms of the head's death (asserted with margin); here the token says it at once
    assert kill["detection_ms"] is not None and kill["detection_ms"] <= 400, kill
    assert kill["all_obey_new_epoch_ms"] is not None and kill["all_obey_new_epoch_ms"] <= 1000, kill
    print("modules that safe-stopped before the new head reached them:", kill["safe_stopped"])


def test_partitioned_head_is_replaced_and_the_robot_ends_on_the_new_head(tmp_path):
    row = run(tmp_path, "split", Fault("head_partition", 2.5, 2.0), standby=True, duration=7.0)
    cut = fault(row, "head_partition")
    # the standby takes over on the broadcast's age while it still hears the modules
    assert cut["detection_ms"] is not None and cut["detection_ms"] <= 400, cut
    assert cut["all_obey_new_epoch_ms"] is not None and cut["all_obey_new_epoch_ms"] <= 1000, cut
    # no split brain: every module ends on the new epoch. In between, a module whose new head fell
    # silent for --epoch-silence (a stall on a loaded machine) obeys the healed old head, the live
    # one, until the new head speaks again (modules.policy.epoch_to_follow).
    for i, epochs in cut["epochs_obeyed"].items():
        assert epochs[-1] == max(epochs) > epochs[0], (i, epochs)
    # healed, the old head steps down if it hears the new one (recovery_ms; None when the healed
    # head's Zenoh links do not come back within the run: docs/faults.md, "Known gaps")
    print("old head stepped down after", cut["recovery_ms"], "ms; old epoch ignored by", cut["old_epoch_ignored_by"])


def test_head_alone_then_world_killed_modules_safe_stop_limp(tmp_path):
    # the world dies 0.8 s after the head, before the modules' session reopen (at the earliest 1.5 s
    # after their last broadcast: silent a lease, the head's subscription gone 0.5 s): a module busy
    # closing its old session logs its stale encoders only once that is done, which a loaded machine
    # can take seconds over
    row = run(tmp_path, "limp", Fault("head_kill", 2.0), Fault("world_kill", 2.8), safe_stop="limp", duration=6.0)
    head, world = fault(row, "head_kill"), fault(row, "world_kill")
    assert head["detection_ms"] is not None and head["detection_ms"] <= 250, head  # dead reckoning begins
    # dead reckoning for the 0.25 s grace after the last broadcast each module got, then the safe
    # stop, limp as configured; counted from the kill it can be shorter: a loaded head may not have
    # broadcast for 100 ms or more when it is killed
    assert head["all_safe_stopped_ms"] is not None and head["all_safe_stopped_ms"] <= 800, head
    assert all(a is not None and 250 <= a <= 600 for a in head["stop_shape_age_ms"]), head
    assert head["stop_modes"] == ["limp"], head
    # world gone: every module's encoders go stale (50 ms deadline) and it stops, limp
    assert world["modules_stale"] == 6, world
    assert world["detection_ms"] is not None and world["detection_ms"] <= 400, world
    assert world["stop_modes"] == ["limp"], world


def test_flood_is_rejected_counted_and_the_gait_goes_on(tmp_path):
    row = run(tmp_path, "flood", Fault("flood", 1.5, 3.5, amount=100), duration=6.0)
    sent = fault(row, "flood")["sent"]
    assert sent and sum(sent.values()) > 1000, sent
    reasons = set(row["rejected_by_reason"])
    assert {"malformed", "truncated", "oversized", "wrong_version", "wrong_robot", "replayed",
            "out_of_range"} <= reasons, row["rejected_by_reason"]
    assert row["max_abs_command"] <= 1.57  # the 3 rad commands of the flood were never applied
    # the gait went on: on a loaded 2-core machine a module may miss the head for a grace period
    # (the head's broadcasts dropped under load), but never for long
    assert all(s <= 0.5 for s in row["safe_stop_s"].values()), row["safe_stop_s"]
    print("seconds in safe stop during the flood run:", row["safe_stop_s"])


def test_thirty_percent_loss_degrades_but_stays_safe(tmp_path):
    row = run(tmp_path, "loss30", Fault("loss", 0.0, 1e9, amount=30), duration=6.0)
    assert row["cycles_per_meter"] is not None  # the run finished
    assert row["max_abs_command"] <= 1.57


def test_udp_module_restart_and_head_takeover(tmp_path):
    row = run(tmp_path, "udp", Fault("kill_restart", 2.0, 1.0, target=2), Fault("head_kill", 5.0), standby=True,
              transport="udp", duration=8.0)
    kill, head = fault(row, "kill_restart"), fault(row, "head_kill")
    # over UDP a dead peer's socket usually tells nobody, so detection is by data age (50 ms); the
    # token can go first (within ~15 ms) when the killed socket's port becomes unreachable
    assert kill["drop_reason"] in ("age", "token"), kill
    assert kill["detection_ms"] is not None and kill["detection_ms"] <= 400, kill
    assert kill["recovery_ms"] is not None and kill["recovery_ms"] <= 2500, kill
    assert head["detection_ms"] is not None and head["detection_ms"] <= 400, head
    assert head["all_obey_new_epoch_ms"] is not None, head
