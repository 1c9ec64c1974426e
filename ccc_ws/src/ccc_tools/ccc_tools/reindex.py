# SPDX-License-Identifier: Apache-2.0
"""
``ccc_reindex BAG_FOLDER``: complete a bag whose recorder was killed or ran out of disk.

What ``ros2 bag reindex`` does for rosbag2, for the one-file MCAP bags of
:mod:`ccc_tools.bag_recorder` (and ``ros2 bag record -s mcap``): every complete record of the MCAP
file is read with :class:`ccc_tools.bagio.BagReader` (which tolerates a missing summary and footer
and drops a chunk cut off in the middle), then written again as a complete MCAP file (header,
schemas, channels, chunks with their indexes, summary, footer) beside a version 9
``metadata.yaml``, as Jazzy's rosbag2 writes them. Each topic keeps its type, its RIHS01 hash and
the offered QoS profiles recorded in its MCAP channel. Messages keep their log times and bytes.

The new files are written in a temporary folder inside the bag, then moved into place (an atomic
rename each); the original storage file stays as ``<file>.orig`` (and an earlier
``metadata.yaml`` as ``metadata.yaml.orig``) unless such a file exists already. One line on stdout
says what was recovered; exit status 0, or 1 with one line on stderr (not a bag folder, unreadable
file, cannot write), 2 for a wrong command line.

ROS-free: no rclpy import.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
import os
from pathlib import Path
import shutil
import sys
import time
from typing import Optional, Sequence

from ccc_tools.bagio import BagReader, BagReadError, BagWriteError, BagWriter, MAX_CHUNK_SIZE

TEMPORARY = ".ccc_reindex"


class ReindexError(ValueError):
    """The bag cannot be reindexed; the message is one line: what is wrong, what to do."""


@dataclass(frozen=True)
class ReindexResult:
    """The rewritten file, messages per topic, notes of the reader, the kept original."""

    folder: Path
    file: Path
    counts: dict[str, int]
    notes: tuple[str, ...]
    original: Optional[Path]
    seconds: float

    @property
    def message_count(self) -> int:
        return sum(self.counts.values())

    def summary(self) -> str:
        counts = ", ".join(f"{topic} {n}" for topic, n in self.counts.items()) or "no topic"
        kept = f"; original kept as {self.original.name}" if self.original else ""
        unfinished = [n for n in self.notes if "dropped the last" in n]
        dropped = "; " + unfinished[0].split(", ", 1)[1] if unfinished else ""
        return (
            f"reindexed {self.folder}: {self.message_count} messages recovered ({counts})"
            f"{dropped}{kept} ({self.seconds:.2f} s)"
        )


def _storage_file(folder: Path) -> Path:
    if not folder.is_dir():
        what = "a file" if folder.exists() else "no such folder"
        raise ReindexError(
            f"{folder}: not a bag folder ({what}); pass the folder bag_recorder or ros2 bag "
            "record wrote"
        )
    mcaps = sorted(p for p in folder.iterdir() if p.is_file() and p.suffix == ".mcap")
    if not mcaps:
        sqlite = any(p.suffix == ".db3" for p in folder.iterdir())
        raise ReindexError(
            f"{folder}: not a bag folder (no .mcap file in it); "
            + (
                "sqlite3 bags: use `ros2 bag reindex -s sqlite3` on a full install"
                if sqlite
                else "pass the folder bag_recorder or ros2 bag record wrote"
            )
        )
    if len(mcaps) > 1:
        raise ReindexError(
            f"{folder}: holds {len(mcaps)} .mcap files ({', '.join(p.name for p in mcaps)}); "
            "ccc_reindex rewrites one-file bags: use `ros2 bag reindex -s mcap` for split bags"
        )
    return mcaps[0]


def _keep(path: Path) -> Optional[Path]:
    """Keep ``path`` as ``<path>.orig`` (a hard link, else a copy) unless that exists already."""
    original = path.with_name(path.name + ".orig")
    if not path.exists() or original.exists():
        return None
    try:
        os.link(path, original)
    except OSError:
        shutil.copy2(path, original)
    return original


def reindex(folder: Path) -> ReindexResult:
    """Rewrite the bag folder's MCAP file completely and its ``metadata.yaml`` (see module doc)."""
    start = time.monotonic()
    folder = Path(folder)
    file = _storage_file(folder)
    temporary = folder / TEMPORARY
    if temporary.exists():
        shutil.rmtree(temporary)  # left by an interrupted ccc_reindex
    try:
        with BagReader(file) as reader:
            expected = {t.name: t.message_count for t in reader.info.topics}
            hashes = {t.name: t.type_hash for t in reader.info.topics}
            # the writer names the file after its folder: <temporary>/<stem>/<stem>.mcap
            writer = BagWriter(
                temporary / file.stem,
                chunk_size=MAX_CHUNK_SIZE,
                flush_period=1.0,
                clock=lambda: 0.0,  # chunks close by size only
            )
            for connection in reader.connections():
                if connection.topic in writer.topics:
                    continue  # a topic in several channels: its messages go to the first one
                writer.add_topic(
                    connection.topic,
                    connection.msgtype,
                    type_hash=hashes.get(connection.topic, "") or connection.digest,
                    offered_qos=getattr(connection.ext, "offered_qos_profiles", []),
                    msgdef=connection.msgdef.data,
                )
            for message in reader.raw_messages(writer.topics):
                writer.write(message.topic, message.log_time_ns, message.data)
            writer.close()
            notes = reader.info.notes
        counts = dict(writer.counts)
        if counts != {topic: expected[topic] for topic in counts}:
            raise ReindexError(
                f"{file}: read {counts} messages but the file's records count {expected}; "
                "the file is corrupt, nothing was replaced"
            )
        original = _keep(file)
        _keep(folder / "metadata.yaml")
        os.replace(writer.mcap_file, file)
        os.replace(writer.folder / "metadata.yaml", folder / "metadata.yaml")
    except BagReadError as error:
        raise ReindexError(str(error)) from None
    except (BagWriteError, OSError) as error:
        reason = error.strerror if isinstance(error, OSError) and error.strerror else str(error)
        raise ReindexError(
            f"{folder}: cannot write the reindexed bag ({reason}); free space or fix the "
            "permissions, then run ccc_reindex again (the original file is unchanged)"
        ) from None
    except ValueError as error:  # the writer refuses a topic (unknown type without hash)
        if isinstance(error, ReindexError):
            raise
        raise ReindexError(f"{folder}: cannot rewrite the bag ({error})") from None
    finally:
        shutil.rmtree(temporary, ignore_errors=True)
    return ReindexResult(
        folder, file, counts, tuple(notes), original, time.monotonic() - start
    )


def main(argv: Optional[Sequence[str]] = None) -> int:
    parser = argparse.ArgumentParser(
        prog="ccc_reindex",
        description="Rewrite the MCAP summary and metadata.yaml of a bag whose recorder was "
        "killed (SIGKILL, disk full), so rosbags, the mcap library and rosbag2 open it.",
    )
    parser.add_argument("bag", type=Path, help="the bag folder (holding one .mcap file)")
    options = parser.parse_args(argv)
    try:
        result = reindex(options.bag)
    except ReindexError as error:
        print(f"ccc_reindex: {error}", file=sys.stderr)
        return 1
    print(result.summary())
    return 0


if __name__ == "__main__":
    sys.exit(main())
