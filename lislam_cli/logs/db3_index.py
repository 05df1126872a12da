"""A ROS 2 sqlite3 bag read in batches of rows, its messages as arrays over one buffer.

``lislam run``'s fast path for ROS 2 bags with sqlite3 storage, as :mod:`logs.mcap_index`
is for MCAP: one SQL query per storage file (``apsw``, rosbags' SQLite binding, whose rows
cost a quarter less than the standard library's; read-only and immutable, as rosbags
opens it) pulls the wanted topics' ``(topic_id, timestamp, data)`` rows in the order
rosbags' reader yields them — the files in ``metadata.yaml``'s order, in each ``ORDER BY
timestamp`` (ties in row order: the timestamp index's order) — and each batch of rows
becomes a :class:`logs.mcap_index.Chunk`: connection, log time,
offset and size of every message over the batch's concatenated CDR bytes.
:func:`open_chunked_db3` returns None for a bag it does not serve (compressed, another
storage, a file without the timestamp index, anything unexpected): the caller then reads
it message by message.
"""

from __future__ import annotations

import contextlib
import itertools
from collections.abc import Collection, Iterator
from pathlib import Path, PurePath
from typing import cast

import apsw
import numpy as np
import yaml
from numpy.typing import NDArray

from lislam_cli.errors import LogError
from lislam_cli.logs.mcap_index import Chunk
from lislam_cli.logs.types import describe_error

__all__ = ["BATCH_ROWS", "ChunkedDb3", "open_chunked_db3"]

#: Rows per batch (a batch is one chunk of the chunk reader; about 1 MB of IMU messages).
BATCH_ROWS = 4096


def _connect(path: Path) -> apsw.Connection:
    flags = apsw.SQLITE_OPEN_READONLY | apsw.SQLITE_OPEN_URI
    return apsw.Connection(f"{path.resolve().as_uri()}?immutable=1", flags=flags)


class ChunkedDb3:
    """An open sqlite3 ROS 2 bag (see :func:`open_chunked_db3`).

    ``channels`` maps an id of this reader (one per topic and type) to ``(topic, type)``;
    the same id stands for the topic in every storage file.
    """

    def __init__(self, path: Path, files: list[Path], topics: Collection[str]) -> None:
        self.path = path
        self._files = files
        self._wanted = set(topics)
        self.channels: dict[int, tuple[str, str]] = {}
        self._ids: list[dict[int, int]] = []  # per file: its topic id -> our id
        self._open: list[apsw.Connection] = []
        ours: dict[tuple[str, str], int] = {}
        for file in files:
            with contextlib.closing(_connect(file)) as db:
                rows = db.execute("SELECT id, name, type FROM topics ORDER BY id").fetchall()
            mapping = {}
            for tid, name, msgtype in rows:
                key = (str(name), str(msgtype))
                if key not in ours:
                    ours[key] = len(ours) + 1
                    self.channels[ours[key]] = key
                mapping[int(cast(int, tid))] = ours[key]  # not an integer: declined
            self._ids.append(mapping)

    def close(self) -> None:
        """Close the database a reading left open (one stopped early, as the prepass's)."""
        while self._open:
            self._open.pop().close()

    def chunks(self) -> Iterator[tuple[Chunk, int]]:
        """Every batch of the wanted topics' messages and its size in bytes (progress)."""
        for file, mapping in zip(self._files, self._ids, strict=True):
            yield from self._file_chunks(file, mapping)

    def _file_chunks(self, file: Path, mapping: dict[int, int]) -> Iterator[tuple[Chunk, int]]:
        wanted = [tid for tid, cid in mapping.items() if self.channels[cid][0] in self._wanted]
        if not wanted:
            return
        ours = np.zeros(max(mapping) + 1, dtype=np.int64)
        for tid, cid in mapping.items():
            ours[tid] = cid
        query = (
            "SELECT topic_id, timestamp, data FROM messages "
            f"WHERE topic_id IN ({','.join('?' * len(wanted))}) ORDER BY timestamp, id"
        )
        where = f"{self.path}: {file.name}"
        try:
            db = _connect(file)
        except apsw.Error as err:
            raise LogError(f"{where}: {describe_error(err)}") from err
        self._open.append(db)
        try:
            cursor = db.execute(query, wanted)
            while True:
                rows = list(itertools.islice(cursor, BATCH_ROWS))
                if not rows:
                    return
                yield self._chunk(rows, ours, where)
        except apsw.Error as err:
            raise LogError(f"{where}: {describe_error(err)} (damaged file?)") from err
        finally:
            db.close()
            if db in self._open:
                self._open.remove(db)

    @staticmethod
    def _chunk(
        rows: list[tuple[int, int, bytes]], ours: NDArray[np.int64], where: str
    ) -> tuple[Chunk, int]:
        """One batch of rows as a chunk over their concatenated bytes."""
        tids, stamps, blobs = zip(*rows, strict=True)
        n = len(rows)
        try:  # a value that is not a blob fails one of these
            data = b"".join(blobs)
            lengths = np.fromiter(map(len, blobs), dtype=np.int64, count=n)
        except TypeError as err:
            raise LogError(f"{where}: a message's data is not a blob (damaged file?)") from err
        starts = np.zeros(n, dtype=np.int64)
        np.cumsum(lengths[:-1], out=starts[1:])
        channel = ours[np.array(tids, dtype=np.int64)]
        log_time = np.array(stamps, dtype=np.int64)
        buffer = np.frombuffer(data, dtype=np.uint8)
        return Chunk(buffer, channel, log_time, starts, lengths), len(data)


def _has_timestamp_index(db: apsw.Connection) -> bool:
    """Whether ``messages`` has an index led by ``timestamp`` (rosbag2's ``timestamp_idx``):
    rosbags' ``ORDER BY timestamp`` then yields equal stamps in row order."""
    for (name,) in db.execute(
        "SELECT name FROM sqlite_master WHERE type = 'index' AND tbl_name = 'messages'"
    ):
        columns = db.execute(f"PRAGMA index_info({_quote(str(name))})").fetchall()
        if columns and columns[0][2] == "timestamp":
            return True
    return False


def _quote(name: str) -> str:
    return '"' + name.replace('"', '""') + '"'


def _storage_files(path: Path) -> list[Path] | None:
    """The bag's sqlite3 files in ``metadata.yaml``'s order, if uncompressed CDR."""
    info = yaml.safe_load((path / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    if info.get("storage_identifier") != "sqlite3":
        return None
    mode = str(info.get("compression_mode") or "").lower()
    if mode not in ("", "none") or info.get("compression_format"):
        return None
    for topic in info.get("topics_with_message_count", []):
        if topic["topic_metadata"].get("serialization_format") != "cdr":
            return None
    files = [path / PurePath(str(x)).name for x in info["relative_file_paths"]]
    if not files or not all(f.is_file() and f.suffix == ".db3" for f in files):
        return None
    return files


def open_chunked_db3(path: Path, topics: Collection[str]) -> ChunkedDb3 | None:
    """The bag directory ``path`` for batch reading of ``topics``, or None when it needs
    the message reader."""
    try:
        if not (path / "metadata.yaml").is_file():
            return None
        files = _storage_files(path)
        if files is None:
            return None
        for file in files:
            with contextlib.closing(_connect(file)) as db:
                if not _has_timestamp_index(db):
                    return None
        return ChunkedDb3(path, files, topics)
    except Exception:  # any trouble: the message reader names it
        return None
