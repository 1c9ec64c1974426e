# SPDX-License-Identifier: Apache-2.0
"""
ccc_tools.bagio.

Reading real rosbag2 bags in every layout, writing Jazzy-style MCAP bags, crash recovery.
"""

from __future__ import annotations

import os
from pathlib import Path
import shutil
import subprocess
import sys

import pytest
from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin
from rosbags.rosbag2 import Reader as RosbagsReader
from rosbags.rosbag2 import Writer as RosbagsWriter
from rosbags.rosbag2.storage_mcap import McapWriter
import yaml

from ccc_tools.bagio import _FlushingMcapWriter, BagReader, BagReadError, BagWriter, TYPESTORE

# shared/ lies beside the checkout (here and in CI); CCC_ROSBAG2_FIXTURES overrides it
FIXTURES = Path(
    os.environ.get("CCC_ROSBAG2_FIXTURES")
    or Path(__file__).resolve().parents[4].parent / "shared" / "fixtures" / "rosbag2"
)
FIXTURE_FOLDERS = sorted(p.parent for p in FIXTURES.rglob("metadata.yaml"))
FIXTURE_FILES = sorted([*FIXTURES.rglob("*.mcap"), *FIXTURES.rglob("*.db3")])
needs_fixtures = pytest.mark.skipif(
    not FIXTURES.exists(), reason="shared rosbag2 fixtures not present"
)

POINT = "geometry_msgs/msg/PointStamped"
STRING = "std_msgs/msg/String"
T = TYPESTORE.types


def point_message(k: int) -> bytes:
    """Serialize (CDR) a PointStamped stamped k ms with x = k nm."""
    header = T["std_msgs/msg/Header"](
        T["builtin_interfaces/msg/Time"](k // 1000, (k % 1000) * 1_000_000), "stage"
    )
    message = T[POINT](header, T["geometry_msgs/msg/Point"](k * 1e-9, 0.0, 0.0))
    return bytes(TYPESTORE.serialize_cdr(message, POINT))


def fixture_id(path: Path) -> str:
    return str(path.relative_to(FIXTURES))


@needs_fixtures
@pytest.mark.parametrize("bag", FIXTURE_FOLDERS + FIXTURE_FILES, ids=fixture_id)
def test_every_fixture_opens_and_all_its_messages_read(bag: Path) -> None:
    with BagReader(bag) as reader:
        info = reader.info
        messages = list(reader.raw_messages(info.topic_names))
    assert info.message_count > 0
    assert len(messages) == info.message_count
    assert info.ccc_topics() == ()
    assert info.layout == ("folder" if bag.is_dir() else "file")
    if bag.is_dir():
        assert info.metadata_version in (4, 6, 7, 8)


@needs_fixtures
@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_talker_folder_yields_its_20_messages_despite_the_qos_mismatch(storage: str) -> None:
    folder = FIXTURES / "rosbag2_py/test/resources" / storage / "talker"
    with BagReader(folder) as reader:
        strings = [message.data for _, message in reader.messages(["/topic"])]
        total = sum(1 for _ in reader.raw_messages(reader.info.topic_names))
    assert total == 20
    assert strings == [f"Hello, world! {k}" for k in range(10)]


@needs_fixtures
@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_topics_beside_service_events_read_without_touching_them(storage: str) -> None:
    folder = FIXTURES / "rosbag2_tests/resources" / storage / "bag_with_topics_and_service_events"
    with BagReader(folder) as reader:
        topics = {t.name: t for t in reader.info.topics}
        messages = list(reader.raw_messages(["/test_topic1", "/test_topic2"]))
    assert topics["/test_service1/_service_event"].message_count == 4
    assert [m.topic for m in messages].count("/test_topic1") == 1
    assert len(messages) == 2
    assert (
        topics["/test_topic1"].type_hash
        == "RIHS01_eee55533636293ac7c94c62432eedb5777eb849847d2a17b4dcead8c4a20ab32"
    )


def write_bag(folder: Path, count: int, **options: object) -> BagWriter:
    writer = BagWriter(folder, **options)  # type: ignore[arg-type]
    writer.add_topic("/stage/position", POINT)
    writer.add_topic("/ccc/path_description", STRING)
    writer.write(
        "/ccc/path_description", 1, bytes(TYPESTORE.serialize_cdr(T[STRING]("{}"), STRING))
    )
    for k in range(count):
        writer.write("/stage/position", 1_000_000 * (k + 1), point_message(k))
    return writer


def test_written_bag_is_version_9_mcap_with_type_hashes_and_reads_back(tmp_path: Path) -> None:
    folder = tmp_path / "run"
    write_bag(folder, 300).close()
    metadata = yaml.safe_load((folder / "metadata.yaml").read_text())[
        "rosbag2_bagfile_information"
    ]
    assert metadata["version"] == 9
    assert metadata["storage_identifier"] == "mcap"
    assert metadata["message_count"] == 301
    topics = {t["topic_metadata"]["name"]: t for t in metadata["topics_with_message_count"]}
    assert topics["/stage/position"]["message_count"] == 300
    assert topics["/stage/position"]["topic_metadata"][
        "type_description_hash"
    ] == TYPESTORE.hash_rihs01(POINT)
    with BagReader(folder) as reader:
        xs = [message.point.x for _, message in reader.messages(["/stage/position"])]
    assert xs == pytest.approx([k * 1e-9 for k in range(300)], abs=0.0)
    # The hash in the MCAP channel metadata (what Jazzy's MCAP plugin writes), read from the bare
    # file.
    with BagReader(folder / "run.mcap") as bare:
        assert {t.name: t.type_hash for t in bare.info.topics}[
            "/stage/position"
        ] == TYPESTORE.hash_rihs01(POINT)
    # An independent reader (rosbags' own folder reader) agrees.
    with RosbagsReader(folder) as independent:
        assert sum(1 for _ in independent.messages()) == 301


def test_fast_record_writes_the_bytes_rosbags_writes(tmp_path: Path, monkeypatch) -> None:
    """The MCAP Message records BagWriter packs itself equal rosbags' own, byte for byte."""
    fast = tmp_path / "fast" / "run"
    # 40,000 messages: several chunks closed at rosbags' 1 MiB limit, out-of-order log times too
    fast.parent.mkdir()
    writer = write_bag(fast, 40_000)
    writer.write("/stage/position", 5, point_message(7))
    writer.close()

    def rosbags_write(self, connection, timestamp, data):  # the pre-optimisation path
        self.messages_pending += 1
        McapWriter.write(self, connection, timestamp, data)

    monkeypatch.setattr(_FlushingMcapWriter, "write", rosbags_write)
    monkeypatch.setattr(BagWriter, "write", _rosbags_bag_write)
    reference = tmp_path / "rosbags" / "run"
    reference.parent.mkdir()
    writer = write_bag(reference, 40_000)
    writer.write("/stage/position", 5, point_message(7))
    writer.close()
    assert (fast / "run.mcap").stat().st_size > 3 * 2**20
    assert (fast / "run.mcap").read_bytes() == (reference / "run.mcap").read_bytes()
    assert (fast / "metadata.yaml").read_text() == (reference / "metadata.yaml").read_text()


def _rosbags_bag_write(self: BagWriter, topic: str, log_time_ns: int, data: bytes) -> None:
    connection = self._connections[topic]
    storage = self._storage
    if storage.messages_pending == 0:
        self._pending_since = self._clock()
    self._writer.write(connection, int(log_time_ns), data)  # rosbags' Writer.write
    self.counts[topic] += 1
    if storage.messages_pending and storage.chunk.bio.tell() >= self.chunk_size:
        storage.close_chunk()


def test_chunks_are_flushed_at_the_size_limit(tmp_path: Path) -> None:
    message_bytes = len(point_message(0))
    writer = write_bag(tmp_path / "run", 0, chunk_size=20 * message_bytes, flush_period=3600.0)
    writer.flush()  # the first chunk also holds the schemas and channels
    assert writer.messages_on_disk == 1
    on_disk = []
    for k in range(100):
        writer.write("/stage/position", 10**9 + k, point_message(k))
        on_disk.append(writer.messages_on_disk)
    assert writer.messages_on_disk + writer.messages_pending == 101
    writer.close()
    steps = sorted(set(on_disk))
    # Each chunk holds fewer than 20 messages (record framing adds bytes) and is flushed when full.
    assert steps[0] == 1 and len(steps) >= 5
    assert all(0 < b - a < 20 for a, b in zip(steps, steps[1:]))


def test_chunk_is_flushed_once_its_oldest_message_is_flush_period_old(tmp_path: Path) -> None:
    now = [0.0]
    writer = write_bag(tmp_path / "run", 0, flush_period=1.0, clock=lambda: now[0])
    now[0] = 0.5
    assert not writer.flush_if_due()
    assert writer.messages_on_disk == 0 and writer.messages_pending == 1
    writer.write("/stage/position", 5, point_message(5))
    assert writer.messages_on_disk == 0
    now[0] = 1.0
    assert writer.flush_if_due()
    assert writer.messages_on_disk == 2 and writer.messages_pending == 0
    now[0] = 5.0
    assert not writer.flush_if_due()  # nothing pending
    writer.close()


def test_killed_writer_leaves_every_flushed_message_readable(tmp_path: Path) -> None:
    folder = tmp_path / "killed"
    script = (
        "import os, sys\n"
        "from test_bagio import write_bag\n"
        "from pathlib import Path\n"
        f"writer = write_bag(Path({str(folder)!r}), 1000, chunk_size=2000)\n"
        "print(writer.messages_on_disk, writer.messages_pending, flush=True)\n"
        "os._exit(0)\n"
    )
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(Path(__file__).parent), *sys.path]))
    result = subprocess.run(
        [sys.executable, "-c", script], env=env, capture_output=True, text=True, check=True
    )
    on_disk, pending = map(int, result.stdout.split())
    assert on_disk > 0 and pending > 0 and on_disk + pending == 1001
    assert not (folder / "metadata.yaml").exists()
    for opened in (folder, folder / "killed.mcap"):
        with BagReader(opened) as reader:
            assert reader.info.message_count == on_disk
            assert (
                sum(1 for _ in reader.messages(["/stage/position", "/ccc/path_description"]))
                == on_disk
            )
            assert any("no MCAP summary/footer" in note for note in reader.info.notes)


def test_file_cut_inside_a_chunk_keeps_the_chunks_before_the_cut(tmp_path: Path) -> None:
    writer = write_bag(tmp_path / "run", 0, flush_period=3600.0)
    sizes = []
    for chunk in range(5):
        for k in range(10):
            writer.write("/stage/position", 10**9 + 10 * chunk + k, point_message(10 * chunk + k))
        writer.flush()
        sizes.append((writer.mcap_file.stat().st_size, writer.messages_on_disk))
    writer.close()
    whole = writer.mcap_file.read_bytes()
    for (size, on_disk), (next_size, _) in zip(sizes, sizes[1:]):
        cut = tmp_path / f"cut_{size}.mcap"
        cut.write_bytes(whole[: (size + next_size) // 2])  # half of the next chunk written
        with BagReader(cut) as reader:
            assert reader.info.message_count == on_disk
            assert (
                sum(1 for _ in reader.raw_messages(["/stage/position", "/ccc/path_description"]))
                == on_disk
            )


def one_line_error(path: Path) -> str:
    with pytest.raises(BagReadError) as caught:
        BagReader(path)
    message = str(caught.value)
    assert "\n" not in message and message.startswith(str(path))
    return message


def test_unreadable_inputs_raise_one_line_saying_what_to_do(tmp_path: Path) -> None:
    assert "does not exist" in one_line_error(tmp_path / "missing")
    (tmp_path / "notes.txt").write_text("hello")
    assert "not a bag" in one_line_error(tmp_path / "notes.txt")
    (tmp_path / "empty.mcap").write_bytes(b"")
    assert "empty file" in one_line_error(tmp_path / "empty.mcap")
    (tmp_path / "noise.mcap").write_bytes(os.urandom(4096))
    assert "record it again" in one_line_error(tmp_path / "noise.mcap")
    (tmp_path / "noise.db3").write_bytes(os.urandom(4096))
    assert "record it again" in one_line_error(tmp_path / "noise.db3")
    (tmp_path / "nothing").mkdir()
    assert "no metadata.yaml and no .mcap/.db3" in one_line_error(tmp_path / "nothing")


def test_broken_metadata_falls_back_to_the_storage_file(tmp_path: Path) -> None:
    folder = tmp_path / "run"
    write_bag(folder, 10).close()
    (folder / "metadata.yaml").write_text("rosbag2_bagfile_information: {version: 99}\n")
    with BagReader(folder) as reader:
        assert reader.info.message_count == 11
        assert any("metadata.yaml not usable" in note for note in reader.info.notes)


def test_garbled_message_is_reported_not_crashed_on(tmp_path: Path) -> None:
    writer = BagWriter(tmp_path / "run")
    writer.add_topic("/stage/position", POINT)
    writer.write("/stage/position", 1, b"\x00\x01\x00\x00\x01")
    writer.close()
    with (
        BagReader(tmp_path / "run") as reader,
        pytest.raises(BagReadError, match="does not decode"),
    ):
        list(reader.messages(["/stage/position"]))


def test_corrupt_chunk_is_reported_not_crashed_on(tmp_path: Path) -> None:
    write_bag(tmp_path / "run", 500).close()
    garbled = bytearray((tmp_path / "run" / "run.mcap").read_bytes())
    for offset in range(2000, 2400):  # inside the first chunk, past the schemas and channels
        garbled[offset] ^= 0xFF
    (tmp_path / "bad.mcap").write_bytes(garbled)
    with pytest.raises(BagReadError) as caught:
        with BagReader(tmp_path / "bad.mcap") as reader:
            list(reader.messages(["/stage/position", "/ccc/path_description"]))
    assert "\n" not in str(caught.value) and "record it again" in str(caught.value)


def test_folder_with_only_an_unusable_metadata_file_says_so(tmp_path: Path) -> None:
    write_bag(tmp_path / "run", 1).close()
    (tmp_path / "run" / "run.mcap").unlink()
    assert "unusable metadata.yaml and no .mcap/.db3" in one_line_error(tmp_path / "run")


def test_writer_rejects_bad_arguments(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="chunk_size"):
        BagWriter(tmp_path / "a", chunk_size=0)
    with pytest.raises(ValueError, match="chunk_size"):
        BagWriter(tmp_path / "a", chunk_size=2**21)
    with pytest.raises(ValueError, match="flush_period"):
        BagWriter(tmp_path / "a", flush_period=-1.0)
    with pytest.raises(ValueError, match="storage must be 'mcap'"):
        BagWriter(tmp_path / "a", storage="sqlite3")
    (tmp_path / "exists").mkdir()
    with pytest.raises(ValueError, match="exists already"):
        BagWriter(tmp_path / "exists")
    writer = BagWriter(tmp_path / "b")
    with pytest.raises(ValueError, match="add_topic first"):
        writer.write("/stage/position", 1, point_message(0))
    writer.add_topic("/stage/position", POINT)
    with pytest.raises(ValueError, match="already in bag"):
        writer.add_topic("/stage/position", POINT)
    with pytest.raises(ValueError, match="not a ROS 2 Jazzy standard message"):
        writer.add_topic("/custom", "my_msgs/msg/Thing")
    with pytest.raises(ValueError, match=">= 0 ns"):
        writer.write("/stage/position", -1, point_message(0))
    writer.close()
    with pytest.raises(ValueError, match="is closed"):
        writer.write("/stage/position", 1, point_message(0))
    shutil.rmtree(tmp_path / "b")


@pytest.mark.parametrize(
    "mode", [CompressionMode.MESSAGE, CompressionMode.FILE, CompressionMode.STORAGE]
)
def test_compressed_bags_read_back(tmp_path: Path, mode: CompressionMode) -> None:
    folder = tmp_path / "compressed"
    writer = RosbagsWriter(folder, version=9, storage_plugin=StoragePlugin.MCAP)
    writer.set_compression(mode, CompressionFormat.ZSTD)
    with writer:
        connection = writer.add_connection("/stage/position", POINT, typestore=TYPESTORE)
        for k in range(50):
            writer.write(connection, 10**9 + k, point_message(k))
    with BagReader(folder) as reader:
        xs = [message.point.x for _, message in reader.messages(["/stage/position"])]
    assert xs == [k * 1e-9 for k in range(50)]
