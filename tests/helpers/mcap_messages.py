"""Run-log messages decoded by independent readers: the mcap library for the file, its ROS 2
support (what ROS 2 tools and Foxglove do) for the CDR channels, `json` for the JSON ones.

Tests read logs through this, never through `afsmc_tools.analyze`, so a bug the writer and
the analyser share cannot hide.
"""

from __future__ import annotations

import json
from collections.abc import Collection
from pathlib import Path
from typing import Any

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory


def plain(value: Any) -> Any:
    """A decoded ROS 2 message as dicts, lists, bytes and numbers."""
    slots = getattr(type(value), "__slots__", None)
    if slots is not None and not isinstance(value, bytes | str):
        return {name: plain(getattr(value, name)) for name in slots}
    if isinstance(value, list):
        return [plain(v) for v in value]
    return value


def messages_by_topic(
    path: Path, topics: Collection[str] | None = None
) -> dict[str, list[tuple[int, dict[str, Any]]]]:
    """Topic -> (log time, message as a dict) in file order."""
    out: dict[str, list[tuple[int, dict[str, Any]]]] = {}
    ros2 = DecoderFactory()
    with path.open("rb") as f:
        reader = make_reader(f)
        decoders: dict[int, Any] = {}
        for schema, channel, message in reader.iter_messages(
            topics=list(topics) if topics is not None else None
        ):
            if channel.message_encoding == "json":
                decoded = json.loads(message.data)
            else:
                decoder = decoders.get(channel.id)
                if decoder is None:
                    decoder = ros2.decoder_for(channel.message_encoding, schema)
                    assert decoder is not None, (channel.topic, channel.message_encoding)
                    decoders[channel.id] = decoder
                decoded = plain(decoder(message.data))
            out.setdefault(channel.topic, []).append((message.log_time, decoded))
    return out


def messages(path: Path, topic: str) -> list[dict[str, Any]]:
    """The messages of one topic, decoded."""
    return [m for _, m in messages_by_topic(path, [topic]).get(topic, [])]
