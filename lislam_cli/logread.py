"""Reading input logs through rosbags: MCAP files, ROS 1 bags, ROS 2 bag directories.

Every failure of the layers below (rosbags, the file system, corrupt or truncated data)
becomes one :class:`LogError` line naming the file, and the topic and time where known.
Messages are deserialised with the log's own embedded definitions.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Collection, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any, Self

from rosbags.highlevel import AnyReader, AnyReaderError
from rosbags.rosbag1 import ReaderError as Reader1Error
from rosbags.rosbag2 import ReaderError as Reader2Error
from rosbags.serde import SerdeError
from rosbags.typesys import TypesysError

from .errors import LogError
from .messages import format_stamp
from .schemas import normalize_msgtype, typestore

__all__ = ["LogReader", "RawMessage", "TopicInfo", "find_topics", "log_format", "open_log"]

MCAP_MAGIC = b"\x89MCAP0\r\n"
_ROSBAGS_ERRORS = (AnyReaderError, Reader1Error, Reader2Error, SerdeError, TypesysError)
_FORMAT_NAMES = {"mcap": "MCAP file", "ros1": "ROS 1 bag", "rosbag2": "ROS 2 bag"}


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


def _describe(err: BaseException) -> str:
    """One line for a foreign exception."""
    if isinstance(err, OSError) and err.strerror:
        return err.strerror
    text = " ".join(str(err).split())
    if isinstance(err, _ROSBAGS_ERRORS):
        return text or type(err).__name__
    return f"{type(err).__name__}: {text}" if text else type(err).__name__


def log_format(path: Path) -> str:
    """``"mcap"``, ``"ros1"`` or ``"rosbag2"`` for a readable-looking ``path``, else LogError."""
    expected = "expected an .mcap file, a ROS 1 .bag or a ROS 2 bag directory"
    try:
        if not path.exists():
            msg = f"{path}: no such file or directory"
            raise LogError(msg)
        if path.is_dir():
            if (path / "metadata.yaml").is_file():
                return "rosbag2"
            msg = f"{path}: is a directory without metadata.yaml ({expected})"
            raise LogError(msg)
        if path.suffix == ".mcap":
            return "mcap"
        if path.suffix == ".bag":
            return "ros1"
        with path.open("rb") as file:
            magic = file.read(len(MCAP_MAGIC))
    except OSError as err:
        msg = f"{path}: {_describe(err)}"
        raise LogError(msg) from err
    hint = "; it looks like MCAP: name it .mcap" if magic == MCAP_MAGIC else ""
    msg = f"{path}: unknown log format ({expected}{hint})"
    raise LogError(msg)


class LogReader:
    """An open log (see :func:`open_log`); a context manager that closes it."""

    def __init__(self, path: str | os.PathLike[str]) -> None:
        """Open ``path``; raises LogError if it cannot be read."""
        self._path = Path(path)
        self._format = log_format(self._path)
        self._what = f"{self._path}: cannot read {_FORMAT_NAMES[self._format]}"
        try:
            self._reader = AnyReader([self._path], default_typestore=typestore())
            self._reader.open()
        except Exception as err:
            msg = f"{self._what}: {_describe(err)}"
            raise LogError(msg) from err
        try:
            count = self._reader.message_count
            self._start = self._reader.start_time if count else 0
            self._end = self._reader.end_time - 1 if count else 0  # rosbags: end is exclusive
            self._topics = self._read_topics()
        except Exception as err:
            with contextlib.suppress(Exception):
                self._reader.close()
            msg = f"{self._what}: {_describe(err)}"
            raise LogError(msg) from err
        self._message_count = count
        self._open = True

    def _read_topics(self) -> dict[str, TopicInfo]:
        topics = {}
        for name, info in self._reader.topics.items():
            msgtype = info.msgtype or ", ".join(sorted({c.msgtype for c in info.connections}))
            topics[name] = TopicInfo(name=name, msgtype=msgtype, count=int(info.msgcount))
        return dict(sorted(topics.items()))

    @property
    def path(self) -> Path:
        """The log's path."""
        return self._path

    @property
    def format(self) -> str:
        """``"mcap"``, ``"ros1"`` or ``"rosbag2"``."""
        return self._format

    @property
    def start_ns(self) -> int:
        """Log time of the first message (0 for a log without messages)."""
        return self._start

    @property
    def end_ns(self) -> int:
        """Log time of the last message, inclusive (0 for a log without messages)."""
        return self._end

    @property
    def message_count(self) -> int:
        """Number of messages on all topics."""
        return self._message_count

    def topics(self) -> dict[str, TopicInfo]:
        """The topics by name (sorted)."""
        return dict(self._topics)

    def messages(self, topics: Collection[str]) -> Iterator[RawMessage]:
        """The messages of ``topics`` in log-time order; unknown topics raise LogError."""
        if not self._open:
            msg = f"{self._path}: log is closed"
            raise LogError(msg)
        wanted = set(topics)
        if missing := sorted(wanted - self._topics.keys()):
            msg = f"{self._path}: no topic {', '.join(missing)} in the log"
            raise LogError(msg)
        connections = [c for c in self._reader.connections if c.topic in wanted]
        return self._iterate(connections)

    def _iterate(self, connections: list[Any]) -> Iterator[RawMessage]:
        if not connections:  # rosbags reads every topic when given none
            return
        source = self._reader.messages(connections=connections)
        while True:
            try:
                connection, log_time, raw = next(source)
            except StopIteration:
                return
            except Exception as err:
                msg = f"{self._what}: {_describe(err)}"
                raise LogError(msg) from err
            try:
                decoded = self._reader.deserialize(raw, connection.msgtype)
            except Exception as err:
                msg = (
                    f"{self._path}: topic {connection.topic} at {format_stamp(log_time)}: "
                    f"cannot decode {connection.msgtype}: {_describe(err)}"
                )
                raise LogError(msg) from err
            yield RawMessage(connection.topic, connection.msgtype, log_time, decoded)

    def close(self) -> None:
        """Close the log (idempotent)."""
        if self._open:
            self._open = False
            try:
                self._reader.close()
            except Exception as err:
                msg = f"{self._what}: {_describe(err)}"
                raise LogError(msg) from err

    def __enter__(self) -> Self:
        """Return self (the log is open already)."""
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        """Close the log."""
        self.close()


def open_log(path: str | os.PathLike[str]) -> LogReader:
    """Open a log for reading; raises LogError if it cannot be read."""
    return LogReader(path)


def find_topics(topics: Mapping[str, TopicInfo], msgtype: str) -> list[str]:
    """Names of the topics of type ``msgtype`` (``pkg/Type`` or ``pkg/msg/Type``), sorted."""
    want = normalize_msgtype(msgtype)
    return sorted(n for n, t in topics.items() if normalize_msgtype(t.msgtype) == want)
