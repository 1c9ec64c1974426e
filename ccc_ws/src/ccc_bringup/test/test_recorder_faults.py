# SPDX-License-Identifier: Apache-2.0
"""
Recorder faults: disk full under bag_recorder, and ccc_reindex after SIGKILL (issue #10 rows 8, 9).

The ROS tests run the real recorder and a test publisher as separate processes on a private
ROS_DOMAIN_ID restricted to localhost.
"""

from __future__ import annotations

from collections import Counter
import os
from pathlib import Path
import random
import re
import shutil
import signal
import subprocess
import sys
import time
from typing import Iterator

import pytest
from rosbags.highlevel import AnyReader
from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from rosbags.rosbag2.storage_mcap import McapReader
import yaml

from ccc_tools import reindex
from ccc_tools.bagio import BagReader, BagWriteError, BagWriter

POSITION = "/stage/position"
POINT = "geometry_msgs/msg/PointStamped"
# a PointStamped in CDR: header (stamp, frame_id "stage") and point
POINT_CDR = bytes(4) + bytes(8) + (6).to_bytes(4, "little") + b"stage\x00" + bytes(6) + bytes(24)

LATCHED = Qos(
    QosHistory.UNKNOWN,
    0,
    QosReliability.RELIABLE,
    QosDurability.TRANSIENT_LOCAL,
    QosTime(9223372036, 854775807),
    QosTime(9223372036, 854775807),
    QosLiveliness.AUTOMATIC,
    QosTime(9223372036, 854775807),
    False,
)

PUBLISHER = r"""
import sys, time
import rclpy
from rclpy.node import Node
from geometry_msgs.msg import PointStamped

rate, padding = float(sys.argv[1]), int(sys.argv[2])
rclpy.init()
node = Node("ccc_fault_publisher")
publisher = node.create_publisher(PointStamped, "/stage/position", 100)
message = PointStamped()
message.header.frame_id = "s" * padding
start, k = time.monotonic(), 0
while True:
    delay = start + k / rate - time.monotonic()
    if delay > 0.0:
        time.sleep(delay)
    message.header.stamp = node.get_clock().now().to_msg()
    message.point.x = float(k)
    publisher.publish(message)
    k += 1
"""


def counts_per_topic(path: Path) -> dict[str, int]:
    with BagReader(path) as reader:
        topics = reader.info.topic_names
        return dict(Counter(m.topic for m in reader.raw_messages(topics)))


def anyreader_counts(folder: Path) -> dict[str, int]:
    with AnyReader([folder]) as reader:
        return dict(Counter(connection.topic for connection, _, _ in reader.messages()))


def killed_bag(tmp_path: Path, messages: int, extra_bytes: int) -> tuple[Path, int]:
    """A bag as SIGKILL leaves it: flushed chunks, then ``extra_bytes`` of a cut-off chunk."""
    folder = tmp_path / "killed"
    writer = BagWriter(folder, chunk_size=2048, clock=lambda: 0.0)
    writer.add_topic(POSITION, POINT)
    writer.add_topic("/ccc/path_description", "std_msgs/msg/String", offered_qos=[LATCHED])
    writer.write("/ccc/path_description", 1, bytes(4) + (3).to_bytes(4, "little") + b"{}\x00")
    for k in range(messages):
        writer.write(POSITION, 1000 + k, POINT_CDR)
    writer.flush()
    on_disk = writer.messages_on_disk
    data = writer.mcap_file.read_bytes()
    for k in range(50):
        writer.write(POSITION, 10**6 + k, POINT_CDR)
    writer.close()
    complete = writer.mcap_file.read_bytes()
    shutil.rmtree(folder)
    folder.mkdir()
    (folder / "killed.mcap").write_bytes(complete[: len(data) + extra_bytes])
    return folder, on_disk


def test_reindex_makes_a_killed_bag_complete(
    tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    folder, on_disk = killed_bag(tmp_path, 500, extra_bytes=100)
    before = counts_per_topic(folder)
    assert sum(before.values()) == on_disk == 501
    with pytest.raises(Exception):
        anyreader_counts(folder)  # no metadata.yaml: rosbags refuses it
    assert reindex.main([str(folder)]) == 0
    out = capsys.readouterr().out.strip().splitlines()
    assert len(out) == 1 and "501 messages recovered" in out[0], out
    assert anyreader_counts(folder) == before
    metadata = yaml.safe_load((folder / "metadata.yaml").read_text())
    metadata = metadata["rosbag2_bagfile_information"]
    assert metadata["version"] == 9
    assert metadata["relative_file_paths"] == ["killed.mcap"]
    qos = {
        entry["topic_metadata"]["name"]: entry["topic_metadata"]["offered_qos_profiles"]
        for entry in metadata["topics_with_message_count"]
    }
    assert qos["/ccc/path_description"][0]["durability"] == "transient_local"
    assert qos["/ccc/path_description"][0]["reliability"] == "reliable"
    assert (folder / "killed.mcap.orig").exists()
    assert not (folder / reindex.TEMPORARY).exists()
    reader = McapReader(folder / "killed.mcap")  # summary and footer: the indexed reader opens it
    reader.open()
    assert reader.metadata.message_count == 501
    reader.close()
    # again on the complete bag: same content
    assert reindex.main([str(folder)]) == 0
    assert anyreader_counts(folder) == before


@pytest.mark.parametrize("case", ["missing", "file", "empty", "garbage"])
def test_reindex_errors_are_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture, case: str
) -> None:
    target = tmp_path / "bag"
    if case == "file":
        target.write_text("x")
    elif case == "empty":
        target.mkdir()
    elif case == "garbage":
        target.mkdir()
        (target / "bag.mcap").write_bytes(b"not an mcap file at all")
    assert reindex.main([str(target)]) == 1
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and str(target) in lines[0] and "Traceback" not in captured.err
    assert captured.out == ""


def test_writer_reports_a_full_disk_in_one_error(tmp_path: Path) -> None:
    writer = BagWriter(tmp_path / "full", chunk_size=1024, clock=lambda: 0.0)
    writer.add_topic(POSITION, POINT)
    for k in range(100):
        writer.write(POSITION, k, POINT_CDR)
    on_disk = writer.messages_on_disk
    assert on_disk > 0

    def full(*_: object) -> None:
        raise OSError(28, "No space left on device")

    writer._file_writer.bio.flush = full  # type: ignore[method-assign]
    with pytest.raises(BagWriteError) as raised:
        for k in range(100):
            writer.write(POSITION, 100 + k, POINT_CDR)
    message = str(raised.value)
    assert "\n" not in message and str(writer.mcap_file) in message and "ENOSPC" in message
    assert f"{on_disk} complete messages" in message and "ccc_reindex" in message
    writer.close()  # closed already: nothing more happens
    assert counts_per_topic(writer.folder)[POSITION] >= on_disk


# --- ROS process tests ----------------------------------------------------------------------


@pytest.fixture
def ros_env() -> dict[str, str]:
    pytest.importorskip("rclpy")
    return dict(
        os.environ,
        ROS_DOMAIN_ID=str(random.randint(150, 199)),
        ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
        PYTHONUNBUFFERED="1",
    )


@pytest.fixture
def started() -> Iterator[list]:
    processes: list = []
    yield processes
    for process in processes:
        if process.popen.poll() is None:
            process.popen.kill()
            process.popen.wait(5.0)


def start_publisher(started: list, env: dict[str, str], tmp_path: Path, rate: float, padding: int):
    from ccc_bringup.launcher import start_process

    script = tmp_path / "publisher.py"
    script.write_text(PUBLISHER)
    process = start_process(
        "publisher", [sys.executable, str(script), str(rate), str(padding)], env, echo=False
    )
    started.append(process)
    return process


def start_recorder(started: list, env: dict[str, str], bag: Path, *parameters: str):
    from ccc_bringup.launcher import recorder_command, start_process

    argv = recorder_command(str(bag), topics=[POSITION])
    for parameter in parameters:
        argv += ["-p", parameter]
    argv += ["--log-level", "bag_recorder:=debug"]
    process = start_process("recorder", argv, env, echo=False)
    started.append(process)
    return process


def wait_for_line(process, pattern: str, timeout: float) -> re.Match[str]:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        for line in list(process.output):
            if match := re.search(pattern, line):
                return match
        if process.popen.poll() is not None:
            time.sleep(0.2)
            break
        time.sleep(0.05)
    for line in list(process.output):
        if match := re.search(pattern, line):
            return match
    raise AssertionError(f"no line matching {pattern!r}; output:\n" + "".join(process.output))


@pytest.mark.ros
def test_reindex_after_sigkill_opens_in_rosbags(
    tmp_path: Path, ros_env: dict[str, str], started: list
) -> None:
    bag = tmp_path / "run"
    recorder = start_recorder(started, ros_env, bag, "flush_period:=0.2")
    start_publisher(started, ros_env, tmp_path, 500.0, 0)
    wait_for_line(recorder, "subscribed /stage/position", 15.0)
    time.sleep(3.0)
    flushed = 0
    for line in list(recorder.output):
        if match := re.search(r"on disk: (\d+) messages", line):
            flushed = int(match.group(1))
    os.killpg(recorder.popen.pid, signal.SIGKILL)
    recorder.popen.wait(5.0)
    assert flushed > 500, "".join(recorder.output)
    assert not (bag / "metadata.yaml").exists()
    before = counts_per_topic(bag)
    assert before[POSITION] >= flushed
    result = subprocess.run(
        [sys.executable, "-m", "ccc_tools.reindex", str(bag)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert result.returncode == 0, result.stderr
    assert f"{before[POSITION]} messages recovered" in result.stdout
    assert anyreader_counts(bag) == before
    print(f"flushed before SIGKILL {flushed}, recovered {before}: {result.stdout.strip()}")


@pytest.mark.ros
def test_disk_full_is_one_line_and_a_non_zero_exit(
    tmp_path: Path, ros_env: dict[str, str], started: list
) -> None:
    mount = tmp_path / "tmpfs"
    mount.mkdir()
    try:
        subprocess.run(
            ["mount", "-t", "tmpfs", "-o", "size=2m", "tmpfs", str(mount)],
            check=True,
            capture_output=True,
            timeout=10,
        )
    except (OSError, subprocess.SubprocessError) as error:
        pytest.skip(f"cannot mount a 2 MiB tmpfs here ({error})")
    try:
        bag = mount / "run"
        recorder = start_recorder(
            started, ros_env, bag, "flush_period:=0.2", "max_cache_size:=65536"
        )
        start_publisher(started, ros_env, tmp_path, 1000.0, 1000)
        code = recorder.popen.wait(60.0)
        time.sleep(0.3)  # the output thread reads the last lines
        output = "".join(recorder.output)
        errors = [line for line in recorder.output if "ERROR" in line or "error" in line.lower()]
        assert code == 2, output
        assert "Traceback" not in output, output
        assert len(errors) == 1, output
        line = errors[0]
        assert str(bag / "run.mcap") in line and "ccc_reindex" in line, line
        match = re.search(r"(\d+) bytes with (\d+) complete messages", line)
        assert match, line
        on_disk = int(match.group(2))
        assert on_disk > 0
        with BagReader(bag) as reader:
            assert reader.info.message_count >= on_disk
            decoded = [msg.point.x for _, msg in reader.messages([POSITION])]
        assert len(decoded) >= on_disk
        # after freeing space (here: a copy elsewhere) ccc_reindex makes it readable by rosbags
        copy = tmp_path / "copy"
        shutil.copytree(bag, copy)
        assert reindex.main([str(copy)]) == 0
        assert anyreader_counts(copy)[POSITION] == len(decoded)
        print(f"disk full: {line.strip()}; reader {len(decoded)} messages")
    finally:
        for process in started:
            if process.popen.poll() is None:
                process.popen.kill()
                process.popen.wait(5.0)
        subprocess.run(["umount", str(mount)], check=False, timeout=10)
