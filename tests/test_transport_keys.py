"""Key space: namespacing by robot, wildcards that never cross robots, strict parsing."""
import pytest
import zenoh

from transport import keys, protocol
from transport.keys import BadKey


def all_keys(robot, n=3):
    out = [keys.head_shape(robot), keys.head_status(robot), keys.world_encoders(robot),
           keys.world_clock(robot)]
    for i in range(n):
        out += [keys.module_feedback(robot, i), keys.module_neighbor(robot, i),
                keys.module_command(robot, i), keys.alive(robot, "module", i)]
    out += [keys.alive(robot, "head", "a"), keys.alive(robot, "standby", "b"),
            keys.alive(robot, "world", "w")]
    return out


def all_wildcards(robot):
    return [keys.all_feedback(robot), keys.all_neighbor(robot), keys.all_commands(robot),
            keys.all_alive(robot), keys.all_alive(robot, "module"), keys.everything(robot)]


def test_layout_is_namespaced():
    assert keys.head_shape("sea") == "snake/sea/head/shape"
    assert keys.module_feedback("sea", 7) == "snake/sea/module/7/feedback"
    assert keys.world_encoders("r-2") == "snake/r-2/world/encoders"
    assert keys.alive("sea", "module", 3) == "snake/sea/alive/module/3"
    assert keys.alive("sea", "head", "head-a") == "snake/sea/alive/head/head-a"


def test_every_key_is_a_valid_zenoh_key_and_parses_back():
    for key in all_keys("sea"):
        zenoh.KeyExpr(key)
        info = keys.parse(key, "sea")
        assert info.robot == "sea"
    info = keys.parse(keys.module_command("sea", 12))
    assert (info.stream, info.role, info.index) == ("command", "module", 12)
    info = keys.parse(keys.alive("sea", "standby", "h2"))
    assert (info.stream, info.role, info.ident, info.index) == ("alive", "standby", "h2", None)


def test_wildcards_match_own_keys():
    for wc in all_wildcards("sea"):
        assert any(zenoh.KeyExpr(wc).intersects(zenoh.KeyExpr(k)) for k in all_keys("sea"))
    fb = zenoh.KeyExpr(keys.all_feedback("sea"))
    assert all(fb.includes(zenoh.KeyExpr(keys.module_feedback("sea", i))) for i in range(256))
    assert not fb.intersects(zenoh.KeyExpr(keys.module_command("sea", 1)))


@pytest.mark.parametrize("a,b", [("sea", "seb"), ("sea", "sea2"), ("a", "a-b"), ("x_1", "x")])
def test_two_robots_never_cross_talk(a, b):
    for wc in all_wildcards(a):
        for key in all_keys(b):
            assert not zenoh.KeyExpr(wc).intersects(zenoh.KeyExpr(key)), (wc, key)
    for ka in all_keys(a):
        for kb in all_keys(b):
            assert not zenoh.KeyExpr(ka).intersects(zenoh.KeyExpr(kb))


@pytest.mark.parametrize("name", ["", "Sea", "a/b", "a*", "a b", "é", "a" * 33, "**", "$*", 3])
def test_bad_robot_names_refused(name):
    with pytest.raises(BadKey):
        keys.head_shape(name)


@pytest.mark.parametrize("index", [-1, 256, 1.0, True, "3", None])
def test_bad_indices_refused(index):
    with pytest.raises(BadKey):
        keys.module_feedback("sea", index)


def test_bad_roles_and_ids_refused():
    with pytest.raises(BadKey):
        keys.alive("sea", "boss", "x")
    with pytest.raises(BadKey):
        keys.alive("sea", "head", "A/B")
    with pytest.raises(BadKey):
        keys.all_module_stream("sea", "shape")


@pytest.mark.parametrize("key", [
    "snake/sea/module/01/feedback", "snake/sea/module/-1/feedback", "snake/sea/module/256/feedback",
    "snake/sea/module/x/feedback", "snake/sea/module/1/torque", "snake/sea/module/1/feedback/x",
    "snake/sea/head/shapes", "snake/sea/world/clock/x", "snake/Sea/head/shape", "robot/sea/head/shape",
    "snake/sea", "snake/sea/head", "snake/sea/alive/boss/x", "snake/sea/alive/module/a",
    "snake/sea/alive/head/A", "snake/sea/module/*/feedback", "", "snake//head/shape",
])
def test_malformed_keys_rejected(key):
    with pytest.raises(BadKey):
        keys.parse(key)


def test_foreign_robot_rejected_by_parse():
    with pytest.raises(BadKey, match="belongs to robot"):
        keys.parse(keys.head_shape("other"), robot="sea")


def test_protocol_table_covers_every_stream():
    assert {s.name for s in protocol.STREAMS} == set(keys.STREAMS)
    ks = protocol.concrete_keys("sea", 2)
    assert len(ks) == len(set(ks)) == 5 + 3 * 2
    for k in ks:
        assert protocol.message_for_key(k).__struct_config__.tag
    with pytest.raises(BadKey):
        protocol.message_for_key(keys.alive("sea", "module", 0))
