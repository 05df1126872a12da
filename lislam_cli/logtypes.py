"""The values every log reader returns: topics, raw messages, and foreign errors as text."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from rosbags.highlevel import AnyReaderError
from rosbags.rosbag1 import ReaderError as Reader1Error
from rosbags.rosbag2 import ReaderError as Reader2Error
from rosbags.serde import SerdeError
from rosbags.typesys import TypesysError

__all__ = ["RawMessage", "TopicInfo", "describe_error"]

_ROSBAGS_ERRORS = (AnyReaderError, Reader1Error, Reader2Error, SerdeError, TypesysError)


@dataclass(frozen=True)
class TopicInfo:
    """A topic of a log: its message type and number of messages."""

    name: str
    msgtype: str
    count: int


@dataclass(frozen=True)
class RawMessage:
    """One deserialised message with its log time (ns)."""

    topic: str
    msgtype: str
    log_time_ns: int
    msg: Any


def describe_error(err: BaseException) -> str:
    """One line for a foreign exception."""
    if isinstance(err, OSError) and err.strerror:
        return err.strerror
    text = " ".join(str(err).split())
    if isinstance(err, _ROSBAGS_ERRORS):
        return text or type(err).__name__
    return f"{type(err).__name__}: {text}" if text else type(err).__name__
