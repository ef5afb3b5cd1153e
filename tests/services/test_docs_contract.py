"""docs/services.md states the stream table that `services.keys.STREAMS` defines."""

from __future__ import annotations

from pathlib import Path

from services import keys, messages

DOC = Path(__file__).resolve().parents[2] / "docs" / "services.md"


def test_stream_table_in_the_docs_is_generated_from_streams():
    text = DOC.read_text()
    begin, end = "<!-- streams:begin -->\n", "\n<!-- streams:end -->"
    assert begin in text and end in text, "docs/services.md lost its stream-table markers"
    table = text.split(begin, 1)[1].split(end, 1)[0]
    assert table == keys.streams_markdown(), "regenerate with services.keys.streams_markdown()"


def test_every_control_stream_has_a_message_type_and_every_type_tag_is_documented():
    for s in keys.CONTROL_STREAMS:
        assert issubclass(keys.stream_type(s), messages.Message)
    text = DOC.read_text()
    for tag in messages.MESSAGE_TYPES:
        assert f"`{tag}`" in text, f"message type {tag!r} missing from docs/services.md"
