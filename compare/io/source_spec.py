"""One source entry of a topic map: which topic, which message type, which stamp, which options.

The entry is plain data, so the converters (``compare.io.converters``), the
range checks (``compare.io.ranges``) and the column-map reader
(``compare.io.csvlog``) can take it without knowing how a topic map is parsed
(``compare.io.topicmap``); the converter of an entry is
``converters.converter_for(spec.msgtype)``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

#: how a source's samples are stamped: the message header stamp, or the bag's record (receive) time
STAMP_MODES = ("header", "receive")


@dataclass(frozen=True)
class SourceSpec:
    """One topic-map entry: source name, topic, message type, stamp mode (one of ``STAMP_MODES``),
    and the options its converter parsed (a converter's options dataclass)."""

    name: str
    topic: str
    msgtype: str
    stamp: str
    options: Any
