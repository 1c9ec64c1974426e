# SPDX-License-Identifier: Apache-2.0
"""
The processes on this machine that run in a ROS domain, from ``/proc`` (standard library only).

With ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` only processes on this machine can join a test's
domain, and each carries the domain it was started in in its environment. The test harness uses
this to hand out domains nobody here is using (a suite left running by an earlier session or a
benchmark would otherwise join the test's graph) and to find processes a test left behind in
the domains it was given. Processes of other users cannot be read and are not listed; neither
are zombies.
"""

from __future__ import annotations

import itertools
import os
from pathlib import Path
import random
from typing import NamedTuple, Optional

PROC = Path("/proc")


class RosProcess(NamedTuple):
    domain: str  #: its ROS_DOMAIN_ID as set (a string: the environment's text)
    command_line: str


def pids() -> set[int]:
    """Every process id in ``/proc`` (empty where there is no ``/proc``)."""
    if not PROC.is_dir():
        return set()
    return {int(p.name) for p in PROC.iterdir() if p.name.isdigit()}


def ros_process(pid: int) -> Optional[RosProcess]:
    """``pid``'s domain and command line if it runs with ``ROS_DOMAIN_ID`` set, else None."""
    try:
        environ = (PROC / str(pid) / "environ").read_bytes()
        cmdline = (PROC / str(pid) / "cmdline").read_bytes()
        state = (PROC / str(pid) / "stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):  # gone, another user's, or not Linux's layout
        return None
    if state == "Z":
        return None
    domain = next(
        (entry[len(b"ROS_DOMAIN_ID="):] for entry in environ.split(b"\0")
         if entry.startswith(b"ROS_DOMAIN_ID=")),
        None,
    )
    if domain is None:
        return None
    return RosProcess(
        domain.decode(errors="replace"),
        cmdline.replace(b"\0", b" ").decode(errors="replace").strip(),
    )


def ros_processes(among: Optional[set[int]] = None) -> dict[int, RosProcess]:
    """The processes (of ``among``, default all) that run in a ROS domain."""
    found = {}
    for pid in pids() if among is None else among:
        process = ros_process(pid)
        if process is not None:
            found[pid] = process
    return found


#: Private domains (Fast DDS takes 0..232): above the low ones a lab's own graph usually uses.
PRIVATE_DOMAINS = range(120, 231)
_next_domains = itertools.islice(
    itertools.cycle(PRIVATE_DOMAINS), random.randrange(len(PRIVATE_DOMAINS)), None
)
#: Every domain :func:`free_domain` handed out in this process, in order (a test's are the tail).
handed_out: list[str] = []


def free_domain() -> str:
    """
    The next private domain no process on this machine runs in (:func:`ros_processes`).

    Handed out in turn from a random start, not drawn: one test session comes back to a domain
    only after every other one, and never to one where something still runs (a suite an earlier
    session or a benchmark left, which would join this test's graph). With localhost discovery
    only this machine's processes can join.
    """
    own = os.getpid()
    busy = {p.domain for pid, p in ros_processes().items() if pid != own}
    for _ in PRIVATE_DOMAINS:
        domain = str(next(_next_domains))
        if domain not in busy:
            handed_out.append(domain)
            return domain
    raise RuntimeError(
        f"every ROS domain {PRIVATE_DOMAINS.start}-{PRIVATE_DOMAINS.stop - 1} has a process in it "
        "on this machine: stop the ROS processes left running (pgrep -af ccc_)"
    )
