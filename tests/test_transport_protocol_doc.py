"""PROTOCOL.md says what the code does: generated field tables, every stream, every reason."""
from pathlib import Path

from transport import keys, protocol, rejections
from transport.messages import MESSAGES, markdown_table

DOC = (Path(__file__).resolve().parents[1] / "transport" / "PROTOCOL.md").read_text()


def test_field_tables_match_the_declarations():
    for cls in MESSAGES:
        assert markdown_table(cls) in DOC, f"regenerate the {cls.__name__} table in PROTOCOL.md"


def test_every_stream_key_and_message_documented():
    for s in protocol.STREAMS:
        assert s.message.__name__ in DOC
        example = protocol.concrete_keys("robot", 1)
        assert any(k.endswith("/" + s.name) for k in example)
        template = next(k for k in example if k.endswith("/" + s.name)).replace("robot", "<robot>", 1)
        assert template.replace("/module/0/", "/module/<i>/") in DOC
    assert "snake/<robot>/alive/<role>/<id>" in DOC
    for role in keys.ROLES:
        assert f"`{role}`" in DOC


def test_every_reason_documented():
    for reason in rejections.REASONS:
        assert f"`{reason}`" in DOC, reason
