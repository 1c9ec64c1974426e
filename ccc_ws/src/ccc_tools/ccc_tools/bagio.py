# SPDX-License-Identifier: Apache-2.0
"""
Reading and writing rosbag2 bags without a ROS installation (the ``rosbags`` library).

Reading (:class:`BagReader`) accepts what ``ros2 bag record`` and :mod:`ccc_tools.bag_recorder`
write: a bag folder (``metadata.yaml`` versions 4 to 9, MCAP or sqlite3 storage, optionally
compressed), a folder without ``metadata.yaml`` (the recorder was killed), or a bare ``.mcap`` /
``.db3`` file, including an MCAP file cut off without its summary and footer. Messages are read
straight from the storage files and matched by topic name only, because in some real bags the QoS
written in ``metadata.yaml`` disagrees with the one in the storage file (``rosbags``' folder reader
then returns no message at all); only the requested topics are touched, so service-event topics
whose types no type store knows never get in the way.

Writing (:class:`BagWriter`) produces what Jazzy's ``ros2 bag record -s mcap`` produces: a folder
with a version 9 ``metadata.yaml`` (offered QoS profiles, RIHS01 type hashes) and one MCAP file
whose channels carry ``offered_qos_profiles`` and ``topic_type_hash``. Messages are collected into
MCAP chunks that are written and flushed to the file when they reach ``chunk_size`` bytes or are
``flush_period`` seconds old, so a writer killed with SIGKILL leaves every flushed chunk readable.

ROS-free: no rclpy import.
"""

from __future__ import annotations

from collections.abc import Callable, Collection, Iterator, Sequence
from contextlib import ExitStack, suppress
from dataclasses import dataclass
import errno
from io import BytesIO
from pathlib import Path
import struct
import sys
import time
from typing import Any, Optional, Union

from rosbags.interfaces import Connection, Qos
from rosbags.rosbag2 import ReaderError, StoragePlugin, Writer, WriterError
from rosbags.rosbag2.reader import DirectoryReader
from rosbags.rosbag2.storage_mcap import (
    Channel,
    McapReader,
    McapWriter,
    read_sized,
    read_string,
    Statistics,
    write_channel,
    write_string,
)
from rosbags.rosbag2.storage_sqlite3 import Sqlite3Reader
from rosbags.typesys import get_typestore, Stores
import yaml

from ccc_common import topics

if sys.version_info >= (3, 14):
    from compression import zstd
else:
    from backports import zstd

# Topic (as recorded in the root namespace) -> message type, docs/interfaces.md.
_TOPIC_TYPES = {
    topics.PATH: "nav_msgs/msg/Path",
    topics.PATH_DESCRIPTION: "std_msgs/msg/String",
    topics.REFERENCE: "trajectory_msgs/msg/MultiDOFJointTrajectory",
    topics.SETPOINT: "geometry_msgs/msg/PointStamped",
    topics.POSITION: "geometry_msgs/msg/PointStamped",
    topics.TRUE_POSITION: "geometry_msgs/msg/PointStamped",
    topics.COMMAND: "geometry_msgs/msg/Vector3Stamped",
    topics.TRACKING_ERROR: "geometry_msgs/msg/Vector3Stamped",
    topics.CONTOUR_ERROR: "geometry_msgs/msg/Vector3Stamped",
    topics.CONTROLLER_CONFIG: "std_msgs/msg/String",
    topics.DIAGNOSTICS: "diagnostic_msgs/msg/DiagnosticArray",
    topics.CLOCK: "rosgraph_msgs/msg/Clock",
}
CCC_TOPIC_TYPES: dict[str, str] = {
    topics.resolve(name): msgtype for name, msgtype in _TOPIC_TYPES.items()
}
CCC_TOPICS: tuple[str, ...] = tuple(CCC_TOPIC_TYPES)
# /diagnostics and /clock exist in any ROS graph: only these say that a bag recorded a ccc run.
CCC_SPECIFIC_TOPICS: tuple[str, ...] = tuple(
    t for t in CCC_TOPICS if t.startswith(("/ccc/", "/stage/"))
)
# The same, relative: a suite run under ``__ns:=/stage2`` records /stage2/stage/position etc.
_SPECIFIC_RELATIVE: tuple[str, ...] = tuple(n for n in _TOPIC_TYPES if not n.startswith("/"))


def topic_namespace(topic: str) -> Optional[str]:
    """
    Return the namespace of a ccc-specific topic, None for any other topic.

    ``/stage2/stage/position`` -> ``/stage2``, ``/ccc/path`` -> ``""``. The relative name at the
    end of the topic fixes the prefix: no ccc name is the end of another one.
    """
    for relative in _SPECIFIC_RELATIVE:
        if topic == "/" + relative:
            return ""
        if topic.endswith("/" + relative) and topic.startswith("/"):
            return topic[: -len(relative) - 1]
    return None


def ccc_namespaces(topic_names: Collection[str]) -> tuple[str, ...]:
    """Return every namespace a ccc suite was recorded under, sorted (the root ``""`` first)."""
    found = {topic_namespace(name) for name in topic_names}
    return tuple(sorted(ns for ns in found if ns is not None))


MCAP_MAGIC = b"\x89MCAP0\r\n"
MAX_CHUNK_SIZE = 2**20  # bytes: rosbags' McapWriter closes a chunk at this size on its own
DEFAULT_CHUNK_SIZE = 256 * 1024  # bytes: about 1 s of every ccc topic at 1 kHz
DEFAULT_FLUSH_PERIOD = 1.0  # s
_OPCODE_HEADER, _OPCODE_FOOTER = 0x01, 0x02
_RECORD_PREFIX = 9  # opcode (1 byte) + record length (uint64)

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)

StorageReader = Union[McapReader, Sqlite3Reader]


class BagReadError(ValueError):
    """A bag that cannot be read; the message is one line saying what is wrong and what to do."""


class BagWriteError(RuntimeError):
    """
    Writing the bag failed (disk full, I/O error): the writer is closed, the file keeps its chunks.

    The message is one line: the file, the error, the bytes and flushed messages on disk and what
    to do. ``messages_on_disk`` counts the messages in chunks flushed before the error.
    """

    def __init__(self, message: str, messages_on_disk: int, bytes_on_disk: Optional[int]) -> None:
        super().__init__(message)
        self.messages_on_disk = messages_on_disk
        self.bytes_on_disk = bytes_on_disk


@dataclass(frozen=True)
class TopicInfo:
    """
    One topic of a bag.

    Name, type (``pkg/msg/Type``), number of readable messages, RIHS01 hash ('' if unknown).
    """

    name: str
    msgtype: str
    message_count: int
    type_hash: str


@dataclass(frozen=True)
class BagInfo:
    """
    What was opened.

    The path given, the storage files read, how (``layout``), the storage plugin, the
    ``metadata.yaml`` version (None without one), the topics, and notes on anything unusual
    (missing metadata, recovered truncated file).
    """

    path: Path
    files: tuple[Path, ...]
    layout: str  # "folder" | "folder-without-metadata" | "file"
    storage: str  # "mcap" | "sqlite3" | "mcap+sqlite3"
    metadata_version: Optional[int]
    topics: tuple[TopicInfo, ...]
    notes: tuple[str, ...]
    #: messages metadata.yaml lists that the storage files do not hold (a cut-off end): lost
    lost_messages: int = 0

    @property
    def message_count(self) -> int:
        return sum(topic.message_count for topic in self.topics)

    @property
    def topic_names(self) -> tuple[str, ...]:
        return tuple(topic.name for topic in self.topics)

    def ccc_topics(self) -> tuple[str, ...]:
        """
        Return the ccc-specific topics present in the bag.

        ``/ccc/*``, ``/stage/*``, or the same under a namespace such as ``/stage2/stage/*``.
        """
        return tuple(name for name in self.topic_names if topic_namespace(name) is not None)

    def ccc_namespaces(self) -> tuple[str, ...]:
        """Return the namespaces of the ccc suites in the bag (``""``: the root namespace)."""
        return ccc_namespaces(self.topic_names)


@dataclass(frozen=True)
class RawMessage:
    """
    A serialized (CDR) message.

    Topic, type, log time (ns, when the recorder received it), bytes.
    """

    topic: str
    msgtype: str
    log_time_ns: int
    data: bytes


class _UnfinishedMcapReader(McapReader):
    """
    An MCAP file whose writer stopped before writing the summary and footer (killed, power lost).

    The top-level records are walked from the start; the data section ends after the last record
    that lies completely in the file (a chunk cut off in the middle is dropped), then rosbags'
    linear scan reads schemas, channels and messages from the complete records.
    """

    dropped_bytes = 0

    def _open(self) -> None:
        bio = self.bio
        assert bio is not None
        size = bio.seek(0, 2)
        _ = bio.seek(0)
        if bio.read(8) != MCAP_MAGIC:
            raise ReaderError("File magic is invalid.")
        if bio.read(1) != bytes([_OPCODE_HEADER]):
            raise ReaderError("MCAP header record missing.")
        header = BytesIO(read_sized(bio))
        if read_string(header) != "ros2":
            raise ReaderError("Profile is not ros2.")
        self.data_start = bio.tell()
        end = self.data_start
        while end + _RECORD_PREFIX <= size:
            _ = bio.seek(end)
            prefix = bio.read(_RECORD_PREFIX)
            opcode, length = prefix[0], int.from_bytes(prefix[1:], "little")
            if opcode == _OPCODE_FOOTER or end + _RECORD_PREFIX + length > size:
                break
            end += _RECORD_PREFIX + length
        self.data_end = end
        self.dropped_bytes = size - end
        self.meta_scan()
        statistics = self.statistics
        assert isinstance(statistics, Statistics)
        counts = statistics.channel_message_counts
        self.connections = [c._replace(msgcount=counts.get(c.id, 0)) for c in self.connections]
        count = statistics.message_count
        self.metadata = self.metadata._replace(
            duration=statistics.end_time - statistics.start_time + 1 if count else 0,
            start_time=statistics.start_time if count else 2**63 - 1,
            end_time=statistics.end_time + 1 if count else 0,
            message_count=count,
        )

    def messages(
        self,
        connections: Collection[Connection],
        start: Optional[int] = None,
        stop: Optional[int] = None,
    ) -> Iterator[tuple[Connection, int, bytes]]:
        # File order: without an index there is no promise that log times increase.
        yield from self.messages_scan(connections, start, stop)


def _channel_type_hashes(storage: StorageReader) -> dict[int, str]:
    """Channel id -> RIHS01 hash from the channels' ``topic_type_hash`` (Jazzy writes it)."""
    hashes: dict[int, str] = {}
    if isinstance(storage, McapReader):
        for channel_id, channel in storage.channels.items():
            entries = BytesIO(channel.metadata)
            while entries.tell() < len(channel.metadata):
                key, value = read_string(entries), read_string(entries)
                if key == "topic_type_hash" and value.startswith("RIHS01_"):
                    hashes[channel_id] = value
    return hashes


class BagReader:
    """
    Open a bag folder or a bare ``.mcap`` / ``.db3`` file for reading (use as a context manager).

    Raises :class:`BagReadError` (one line: what is wrong, what to do) for anything unreadable.
    """

    def __init__(self, path: Union[str, Path]) -> None:
        self.path = Path(path)
        self._stack = ExitStack()
        self._storages: list[StorageReader] = []
        self._decompress_messages = False
        try:
            self.info = self._open()
        except BaseException:
            self._stack.close()
            raise

    def __enter__(self) -> BagReader:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    def close(self) -> None:
        self._stack.close()
        self._storages.clear()

    def _open(self) -> BagInfo:
        path = self.path
        if not path.exists():
            raise BagReadError(
                f"{path}: does not exist; pass a rosbag2 bag folder or a .mcap/.db3 file"
            )
        notes: list[str] = []
        version: Optional[int] = None
        metadata_hashes: dict[str, str] = {}
        listed: dict[str, int] = {}
        if path.is_dir():
            metadata_file = path / "metadata.yaml"
            files: list[Path]
            if metadata_file.exists():
                version, metadata_hashes, listed = _read_metadata(metadata_file)
                try:
                    directory = DirectoryReader(path)
                    directory.open()
                except (ReaderError, OSError, KeyError, TypeError, ValueError) as error:
                    notes.append(
                        f"metadata.yaml not usable ({_one_line(error)}); read the storage files "
                        "directly"
                    )
                    files = _storage_files_in(path)
                    layout = "folder"
                else:
                    self._stack.callback(directory.close)
                    self._storages = list(directory.storages)
                    self._decompress_messages = directory.metadata.compression_mode == "message"
                    files = [Path(s.path) for s in self._storages]
                    layout = "folder"
                    notes.append(f"metadata.yaml version {version}")
            else:
                files = _storage_files_in(path)
                layout = "folder-without-metadata"
                notes.append(
                    "no metadata.yaml (the recorder did not close the bag): read the storage "
                    "files directly"
                )
            if not files:
                what = (
                    "an unusable metadata.yaml" if metadata_file.exists() else "no metadata.yaml"
                )
                raise BagReadError(
                    f"{path}: folder holds {what} and no .mcap/.db3 file; pass a rosbag2 bag "
                    "folder"
                )
        else:
            if path.suffix not in (".mcap", ".db3"):
                raise BagReadError(
                    f"{path}: not a bag (expected a folder, a .mcap or a .db3 file, got "
                    f"'{path.suffix or 'no suffix'}')"
                )
            files = [path]
            layout = "file"
        if not self._storages:
            self._storages = [self._open_storage_file(f, notes) for f in files]
        storages = sorted(
            {"mcap" if isinstance(s, McapReader) else "sqlite3" for s in self._storages}
        )
        topics = self._topics(metadata_hashes)
        readable = {topic.name: topic.message_count for topic in topics}
        lost = sum(max(0, count - readable.get(name, 0)) for name, count in listed.items())
        if lost:
            notes.append(
                f"{lost} of {sum(listed.values())} messages that metadata.yaml lists are not in "
                f"the storage files (their end is cut off): lost; `ccc_reindex {path}` makes "
                "the summary and metadata.yaml match what is there"
            )
        return BagInfo(
            path=path,
            files=tuple(files),
            layout=layout,
            storage="+".join(storages),
            metadata_version=version,
            topics=topics,
            notes=tuple(notes),
            lost_messages=lost,
        )

    def _open_storage_file(self, file: Path, notes: list[str]) -> StorageReader:
        if file.stat().st_size == 0:
            raise BagReadError(
                f"{file}: empty file (the recorder wrote nothing, or was killed before its first "
                "flush)"
            )
        storage: StorageReader
        try:
            if file.suffix == ".db3":
                storage = Sqlite3Reader(file)
                storage.open()
            else:
                storage = McapReader(file)
                try:
                    storage.open()
                except ReaderError as error:
                    if "end magic" not in str(error):
                        raise
                    storage = _UnfinishedMcapReader(file)
                    storage.open()
                    dropped = storage.dropped_bytes
                    notes.append(
                        f"{file.name}: no MCAP summary/footer (the writer was killed); read its "
                        "complete records"
                        + (
                            f", dropped the last {dropped} bytes (an unfinished record)"
                            if dropped
                            else ""
                        )
                    )
        except ReaderError as error:
            raise BagReadError(
                f"{file}: unreadable bag file ({_one_line(error)}); record it again or pass "
                "another bag"
            ) from None
        except Exception as error:  # corrupt files make the parsers fail in many ways
            raise BagReadError(
                f"{file}: corrupt bag file ({type(error).__name__}: {_one_line(error)}); record "
                "it again or pass another bag"
            ) from None
        self._stack.callback(storage.close)
        return storage

    def _topics(self, metadata_hashes: dict[str, str]) -> tuple[TopicInfo, ...]:
        by_name: dict[str, TopicInfo] = {}
        for storage in self._storages:
            channel_hashes = _channel_type_hashes(storage)
            for connection in storage.connections:
                known = by_name.get(connection.topic)
                count = connection.msgcount + (known.message_count if known else 0)
                type_hash = (
                    channel_hashes.get(connection.id)
                    or metadata_hashes.get(connection.topic)
                    or (known.type_hash if known else "")
                )
                by_name[connection.topic] = TopicInfo(
                    connection.topic, connection.msgtype, count, type_hash
                )
        return tuple(by_name[name] for name in sorted(by_name))

    def connections(self) -> list[Connection]:
        """Return the storage files' topics as rosbags Connections (definition, offered QoS)."""
        return [c for storage in self._storages for c in storage.connections]

    def raw_messages(self, topics: Collection[str]) -> Iterator[RawMessage]:
        """
        Serialized messages of the given topics, storage file by file.

        In log-time order within an indexed file, in file order in a recovered one.
        """
        wanted = set(topics)
        for storage in self._storages:
            connections = [c for c in storage.connections if c.topic in wanted]
            if not connections:
                continue
            try:
                for connection, log_time_ns, data in storage.messages(connections):
                    payload = zstd.decompress(data) if self._decompress_messages else bytes(data)
                    yield RawMessage(connection.topic, connection.msgtype, log_time_ns, payload)
            except ReaderError as error:
                raise BagReadError(
                    f"{storage.path}: unreadable messages ({_one_line(error)}); record it again "
                    "or pass another bag"
                ) from None
            except Exception as error:  # a corrupt chunk makes the parsers fail in many ways
                raise BagReadError(
                    f"{storage.path}: corrupt messages ({type(error).__name__}: "
                    f"{_one_line(error)}); "
                    "record it again or pass another bag"
                ) from None

    def messages(self, topics: Collection[str]) -> Iterator[tuple[RawMessage, Any]]:
        """(raw, decoded) pairs of the given topics, decoded with the ROS 2 Jazzy type store."""
        for raw in self.raw_messages(topics):
            try:
                decoded = TYPESTORE.deserialize_cdr(raw.data, raw.msgtype)
            except KeyError:
                raise BagReadError(
                    f"{self.path}: topic {raw.topic} has type {raw.msgtype}, which is not a ROS 2 "
                    "Jazzy standard "
                    "message; record the ccc topics with their documented types "
                    "(docs/interfaces.md)"
                ) from None
            except Exception as error:  # rosbags raises plain errors for truncated/garbled CDR
                raise BagReadError(
                    f"{self.path}: a {raw.msgtype} message on {raw.topic} does not decode "
                    f"({type(error).__name__}: {_one_line(error)}); the bag is corrupt, record it "
                    "again"
                ) from None
            yield raw, decoded


def _storage_files_in(folder: Path) -> list[Path]:
    return sorted(p for p in folder.iterdir() if p.is_file() and p.suffix in (".mcap", ".db3"))


def _read_metadata(
    metadata_file: Path,
) -> tuple[Optional[int], dict[str, str], dict[str, int]]:
    """
    (version, topic -> type_description_hash, topic -> message count listed) of a metadata.yaml.

    (None, {}, {}) where unreadable.
    """
    try:
        information = yaml.safe_load(metadata_file.read_text())["rosbag2_bagfile_information"]
        version = information.get("version")
        entries = information.get("topics_with_message_count") or []
        hashes = {
            entry["topic_metadata"]["name"]: entry["topic_metadata"].get(
                "type_description_hash", ""
            )
            for entry in entries
        }
        listed = {
            entry["topic_metadata"]["name"]: int(entry.get("message_count") or 0)
            for entry in entries
        }
    except (OSError, yaml.YAMLError, KeyError, TypeError, AttributeError, ValueError):
        return None, {}, {}
    return (
        (version if isinstance(version, int) else None),
        {k: v for k, v in hashes.items() if v},
        listed,
    )


def _one_line(error: BaseException) -> str:
    return " ".join(str(error).split()) or type(error).__name__


def open_bag(path: Union[str, Path]) -> BagReader:
    """:class:`BagReader` for ``path`` (bag folder, ``.mcap`` or ``.db3``)."""
    return BagReader(path)


#: MCAP Message record: opcode, record length, then channel id, sequence, log and publish time.
_MESSAGE_RECORD = struct.Struct("<BQHIQQ")
_MESSAGE_OPCODE = 0x05
_MESSAGE_FIELDS_SIZE = 2 + 4 + 8 + 8
#: rosbags' McapWriter closes a chunk past this many bytes.
ROSBAGS_CHUNK_LIMIT = 2**20


class _FlushingMcapWriter(McapWriter):
    """
    rosbags' MCAP storage writer plus what Jazzy's MCAP plugin writes and a crash-safe file.

    - every channel's metadata holds ``topic_type_hash`` (the RIHS01 hash) beside
      ``offered_qos_profiles``, as rosbag2_storage_mcap does;
    - every closed chunk is flushed from Python's buffer to the file, so it survives SIGKILL;
    - a chunk without messages gets message start/end time 0 (MCAP specification), not the
      "empty" sentinels rosbags leaves in it.
    """

    def __init__(self, path: Path, compression: Any) -> None:
        super().__init__(path, compression)
        self.messages_on_disk = 0
        self.messages_pending = 0

    def add_connection(self, connection: Connection, offered_qos_profiles: str) -> None:
        metadata = BytesIO()
        write_string(metadata, "offered_qos_profiles")
        write_string(metadata, offered_qos_profiles)
        write_string(metadata, "topic_type_hash")
        write_string(metadata, connection.digest)
        serialization_format = getattr(connection.ext, "serialization_format", "cdr")
        self.channels.append(
            Channel(
                connection.id,
                connection.msgtype,
                connection.topic,
                serialization_format,
                metadata.getvalue(),
            )
        )
        self.channel_stats[connection.id] = 0
        write_channel(self.chunk.bio, self.channels[-1], self.schemas)

    def write(
        self, connection: Connection, timestamp: int, data: Union[bytes, memoryview]
    ) -> None:
        """
        Write one message: rosbags' ``McapWriter.write``, its record packed in one call.

        The same bytes (``test_bagio`` compares the files): opcode 0x05, record length, channel
        id, sequence 0, log and publish time, then the data. rosbags builds them in a BytesIO
        with five writes, about 4x the time, and a recorder writes six messages per sample.
        """
        self.messages_pending += 1
        channel = connection.id
        if timestamp < self.message_start_time:
            self.message_start_time = timestamp
        if timestamp > self.message_end_time:
            self.message_end_time = timestamp
        self.channel_stats[channel] += 1
        chunk = self.chunk
        if timestamp < chunk.message_start_time:
            chunk.message_start_time = timestamp
        if timestamp > chunk.message_end_time:
            chunk.message_end_time = timestamp
        bio = chunk.bio
        chunk.msgs[channel].append((timestamp, bio.tell()))
        bio.write(
            _MESSAGE_RECORD.pack(
                _MESSAGE_OPCODE, _MESSAGE_FIELDS_SIZE + len(data), channel, 0, timestamp, timestamp
            )
        )
        bio.write(data)
        if bio.tell() > ROSBAGS_CHUNK_LIMIT:
            self.close_chunk()

    def close_chunk(self) -> None:
        if not self.chunk.msgs:
            self.chunk.message_start_time = 0
            self.chunk.message_end_time = 0
        super().close_chunk()
        self.bio.flush()
        self.messages_on_disk += self.messages_pending
        self.messages_pending = 0


class _Rosbag2Writer(Writer):
    STORAGE_PLUGINS = {StoragePlugin.MCAP: _FlushingMcapWriter}


class BagWriter:
    """
    Write serialized messages to a new rosbag2 bag folder (metadata version 9, MCAP storage).

    chunk_size (bytes, 1 .. 2**20): a chunk is written and flushed once it holds this much;
    flush_period (s, > 0): ... or once its oldest message is this old (checked on every write and
    by :meth:`flush_if_due`); clock: monotonic time source in s (a parameter so tests can drive
    it).
    """

    def __init__(
        self,
        folder: Union[str, Path],
        *,
        chunk_size: int = DEFAULT_CHUNK_SIZE,
        flush_period: float = DEFAULT_FLUSH_PERIOD,
        storage: str = "mcap",
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if storage != "mcap":
            raise ValueError(
                "storage must be 'mcap' (the only crash-safe storage this writer has), got "
                f"{storage!r}"
            )
        if (
            isinstance(chunk_size, bool)
            or not isinstance(chunk_size, int)
            or not 1 <= chunk_size <= MAX_CHUNK_SIZE
        ):
            raise ValueError(
                f"chunk_size must be an integer number of bytes in 1..{MAX_CHUNK_SIZE}, got "
                f"{chunk_size!r}"
            )
        if not (
            isinstance(flush_period, (int, float))
            and flush_period > 0.0
            and flush_period < float("inf")
        ):
            raise ValueError(
                f"flush_period must be a finite number of seconds > 0, got {flush_period!r}"
            )
        self.folder = Path(folder)
        self.chunk_size = chunk_size
        self.flush_period = float(flush_period)
        self._clock = clock
        self._pending_since: Optional[float] = None
        self._connections: dict[str, Connection] = {}
        self.counts: dict[str, int] = {}
        if self.folder.exists():
            raise ValueError(
                f"cannot create bag {self.folder}: it exists already; choose a new output folder"
            )
        self._writer = _Rosbag2Writer(self.folder, version=9, storage_plugin=StoragePlugin.MCAP)
        self.failure: Optional[BagWriteError] = None
        try:
            self._writer.open()
        except (WriterError, OSError) as error:
            reason = (
                error.strerror
                if isinstance(error, OSError) and error.strerror
                else _one_line(error)
            )
            raise ValueError(
                f"cannot create bag {self.folder}: {reason}; choose a writable, new output folder"
            ) from None
        storage = self._writer.storage
        assert isinstance(storage, _FlushingMcapWriter)
        self._file_writer = storage

    def _failed(self, error: OSError) -> BagWriteError:
        """
        Close the file after a failed write without writing anything more; describe the failure.

        Python's buffer still holds what did not reach the file: it is dropped (closing the file
        normally would try to write it again and fail again). Every chunk flushed before stays
        complete; a record cut off by the error is what a reader of the unfinished file skips.
        """
        storage, self._writer.storage = self._writer.storage, None
        if storage is not None:
            with suppress(Exception):
                storage.bio.raw.close()  # type: ignore[attr-defined]
        with suppress(OSError):
            (self.folder / "metadata.yaml.tmp").unlink()
        try:
            size: Optional[int] = self.mcap_file.stat().st_size
        except OSError:
            size = None
        on_disk = self._file_writer.messages_on_disk
        received = sum(self.counts.values())
        code = errno.errorcode.get(error.errno or 0, "")
        reason = (error.strerror or _one_line(error)) + (f" [{code}]" if code else "")
        written = "an unknown number of" if size is None else str(size)
        self.failure = BagWriteError(
            f"cannot write bag file {self.mcap_file}: {reason}; recording stopped: {written} "
            f"bytes with {on_disk} complete messages are on disk and readable "
            f"({received - on_disk} received messages lost); free space, then run "
            f"`ccc_reindex {self.folder}` (python -m ccc_tools.reindex) to add metadata.yaml "
            "and the MCAP summary",
            on_disk,
            size,
        )
        return self.failure

    @property
    def _storage(self) -> _FlushingMcapWriter:
        storage = self._writer.storage
        if not isinstance(storage, _FlushingMcapWriter):
            raise ValueError(f"bag {self.folder} is closed; open a new BagWriter to record again")
        return storage

    @property
    def mcap_file(self) -> Path:
        return self.folder / f"{self.folder.name}.mcap"

    @property
    def messages_on_disk(self) -> int:
        """Messages in chunks already flushed to the file (what a SIGKILL now leaves readable)."""
        return self._file_writer.messages_on_disk

    @property
    def messages_pending(self) -> int:
        """Messages held in memory in the chunk being built."""
        return self._file_writer.messages_pending

    @property
    def topics(self) -> tuple[str, ...]:
        return tuple(self._connections)

    def add_topic(
        self,
        topic: str,
        msgtype: str,
        *,
        type_hash: str = "",
        offered_qos: Sequence[Qos] = (),
        msgdef: str = "",
    ) -> None:
        """
        Declare a topic before writing to it.

        Type ``pkg/msg/Type``, RIHS01 hash of the publishers ('' = compute it from the Jazzy type
        store), their offered QoS profiles (for ``metadata.yaml``), the message definition to
        store for a type the Jazzy type store does not know (with its ``type_hash``).
        """
        if topic in self._connections:
            raise ValueError(f"topic {topic} is already in bag {self.folder}; add each topic once")
        known = msgtype in TYPESTORE.fielddefs
        if known:
            msgdef, _ = TYPESTORE.generate_msgdef(msgtype, ros_version=2)
            rihs01 = type_hash or TYPESTORE.hash_rihs01(msgtype)
        elif type_hash:
            rihs01 = type_hash  # rosbag2 also records types whose definition it cannot find
        else:
            raise ValueError(
                f"type {msgtype} of topic {topic} is not a ROS 2 Jazzy standard message; pass the "
                "publisher's type_hash"
            )
        self._connections[topic] = self._writer.add_connection(
            topic, msgtype, msgdef=msgdef, rihs01=rihs01, offered_qos_profiles=list(offered_qos)
        )
        self.counts[topic] = 0

    def write(self, topic: str, log_time_ns: int, data: bytes) -> None:
        """Append one serialized message received at ``log_time_ns`` (ns, the recorder's clock)."""
        connection = self._connections.get(topic)
        if connection is None:
            raise ValueError(
                f"topic {topic} was not added to bag {self.folder}; call add_topic first"
            )
        if log_time_ns < 0:
            raise ValueError(f"log time must be >= 0 ns, got {log_time_ns}")
        storage = self._storage
        if storage.messages_pending == 0:
            self._pending_since = self._clock()
        try:
            # rosbags' Writer.write, less its search of the connection list (compared field by
            # field) and its per-message compression, which this writer never sets
            log_time_ns = int(log_time_ns)
            storage.write(connection, log_time_ns, data)
            writer = self._writer
            writer.counts[connection.id] += 1
            if log_time_ns < writer.min_timestamp:
                writer.min_timestamp = log_time_ns
            if log_time_ns > writer.max_timestamp:
                writer.max_timestamp = log_time_ns
            self.counts[topic] += 1
            if storage.messages_pending == 0:
                return  # rosbags closed the chunk itself at its 1 MiB limit
            if storage.chunk.bio.tell() >= self.chunk_size:
                storage.close_chunk()
                return
        except OSError as error:
            raise self._failed(error) from None
        self.flush_if_due()

    def flush_if_due(self) -> bool:
        """
        Write the pending chunk if its oldest message is ``flush_period`` old.

        True if it did. Raises :class:`BagWriteError` (the writer is then closed) if the file
        cannot be written, in every writing method.
        """
        storage = self._storage
        if storage.messages_pending and self._pending_since is not None:
            if self._clock() - self._pending_since >= self.flush_period:
                try:
                    storage.close_chunk()
                except OSError as error:
                    raise self._failed(error) from None
                return True
        return False

    def flush(self) -> None:
        """Write the pending chunk (if it holds messages) and flush the file."""
        storage = self._storage
        if storage.messages_pending:
            try:
                storage.close_chunk()
            except OSError as error:
                raise self._failed(error) from None

    def close(self) -> None:
        """Write the last chunk, the MCAP summary and footer, and ``metadata.yaml``."""
        if self._writer.storage is not None:
            try:
                self._writer.close()
            except OSError as error:
                raise self._failed(error) from None

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()
