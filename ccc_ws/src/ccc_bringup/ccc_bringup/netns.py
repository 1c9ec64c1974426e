# SPDX-License-Identifier: Apache-2.0
"""
Two Linux network namespaces joined by a veth pair: two "hosts" on one machine (ROS-free).

Each namespace holds only ``lo`` and its end of the veth pair, so a process started in it with
``ip netns exec <namespace>`` (:meth:`NamespacePair.exec_prefix`) sees one network interface and
talks to the other namespace over UDP, as between two computers on a cable. docs/two_machines.md
explains the set-up and what it measures.

Addresses: 10.213.0.1/30 (side a) and 10.213.0.2/30 (side b), private (RFC 1918). They exist only
inside the two new namespaces: the machine's own namespace never routes them and the namespaces
have no route anywhere else, so they cannot collide with a network the machine is on (even one
that uses 10.213.0.0/16), and two pairs at the same time (each in its own namespaces) do not
collide with each other either.

DDS discovery between the namespaces (:func:`ros_env`): ``ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET``
(Fast DDS's multicast discovery; the veth carries multicast and each namespace gets a multicast
route), optionally ``ROS_STATIC_PEERS=<the other side's address>`` (unicast discovery), and
``FASTDDS_BUILTIN_TRANSPORTS=UDPv4``: both namespaces share /dev/shm, and Fast DDS's shared-memory
transport would otherwise carry the data between them, which two real hosts cannot do.

Creating namespaces needs root (CAP_SYS_ADMIN and CAP_NET_ADMIN) and the ``ip`` tool;
:func:`unavailable_reason` says why they cannot be used here (a test's skip reason).
"""

from __future__ import annotations

from contextlib import contextmanager
from dataclasses import dataclass
import functools
import os
from pathlib import Path
import secrets
import shutil
import signal
import subprocess
import sys
import time
from typing import Iterator, Mapping, Optional, Sequence

ADDRESS_A = "10.213.0.1"
ADDRESS_B = "10.213.0.2"
PREFIX_LENGTH = 30
MULTICAST_ROUTE = "224.0.0.0/4"  # Fast DDS's discovery group 239.255.0.1 is in it


class NamespaceError(RuntimeError):
    """An ``ip`` command failed (its stderr is the message)."""


@dataclass(frozen=True)
class NamespacePair:
    """Two network namespaces ``a`` and ``b`` and the veth pair between them."""

    a: str
    b: str
    veth_a: str
    veth_b: str
    address_a: str = ADDRESS_A
    address_b: str = ADDRESS_B

    def namespace(self, side: str) -> str:
        return {"a": self.a, "b": self.b}[side]

    def address(self, side: str) -> str:
        return {"a": self.address_a, "b": self.address_b}[side]

    def peer_address(self, side: str) -> str:
        return self.address("b" if side == "a" else "a")

    def exec_prefix(self, side: str) -> list[str]:
        """``ip netns exec <namespace>``: prepend to a command line to run it on that side."""
        return ["ip", "netns", "exec", self.namespace(side)]

    def link_statistics(self, side: str = "a") -> dict[str, int]:
        """
        Packets and bytes through one side's veth end (from /sys, read inside the namespace).

        What crossed the "cable": a run whose counters did not grow did not talk over UDP.
        """
        interface = self.veth_a if side == "a" else self.veth_b
        names = ("rx_packets", "tx_packets", "rx_bytes", "tx_bytes")
        script = "; ".join(
            f"cat /sys/class/net/{interface}/statistics/{name}" for name in names
        )
        out = _ip(["netns", "exec", self.namespace(side), "sh", "-c", script])
        return dict(zip(names, (int(v) for v in out.split())))


def _ip(args: Sequence[str], check: bool = True) -> str:
    done = subprocess.run(["ip", *args], capture_output=True, text=True, timeout=20.0)
    if check and done.returncode != 0:
        raise NamespaceError(
            f"`ip {' '.join(args)}` failed ({done.returncode}): "
            f"{(done.stderr or done.stdout).strip()}"
        )
    return done.stdout


def create_pair(tag: Optional[str] = None) -> NamespacePair:
    """
    Create the namespaces ``ccc-<tag>-a`` and ``ccc-<tag>-b`` and the veth pair between them.

    ``tag`` defaults to a fresh random one (unique per call: parallel runs do not meet). On
    failure whatever was created is deleted again before the error propagates.
    """
    tag = tag or secrets.token_hex(3)
    pair = NamespacePair(
        a=f"ccc-{tag}-a", b=f"ccc-{tag}-b", veth_a=f"cccv{tag}a", veth_b=f"cccv{tag}b"
    )
    try:
        for ns in (pair.a, pair.b):
            _ip(["netns", "add", ns])
        # created in namespace a, its peer end moved to b: nothing lands in the caller's namespace
        _ip(["-n", pair.a, "link", "add", pair.veth_a, "type", "veth", "peer", "name",
             pair.veth_b, "netns", pair.b])
        for side in ("a", "b"):
            ns, dev = pair.namespace(side), (pair.veth_a if side == "a" else pair.veth_b)
            _ip(["-n", ns, "link", "set", "lo", "up"])
            _ip(["-n", ns, "addr", "add", f"{pair.address(side)}/{PREFIX_LENGTH}", "dev", dev])
            _ip(["-n", ns, "link", "set", dev, "multicast", "on"])
            _ip(["-n", ns, "link", "set", dev, "up"])
            _ip(["-n", ns, "route", "add", MULTICAST_ROUTE, "dev", dev])
    except BaseException:
        delete_pair(pair)
        raise
    return pair


def namespace_pids(namespace: str) -> list[int]:
    out = _ip(["netns", "pids", namespace], check=False)
    return [int(p) for p in out.split() if p.isdigit()]


def delete_pair(pair: NamespacePair, grace: float = 3.0) -> None:
    """
    Delete both namespaces (the veth pair goes with them); never raises.

    A process still running inside one (started by the caller; the namespaces are this run's
    own) is sent SIGTERM, then SIGKILL after ``grace`` s, by its process id, first.
    """
    for ns in (pair.a, pair.b):
        if not Path("/run/netns", ns).exists():
            continue
        pids = namespace_pids(ns)
        for pid in pids:
            _signal(pid, signal.SIGTERM)
        end = time.monotonic() + grace
        while pids and time.monotonic() < end:
            pids = [pid for pid in pids if _alive(pid)]
            time.sleep(0.05)
        for pid in pids:
            _signal(pid, signal.SIGKILL)
        _ip(["netns", "delete", ns], check=False)


def _signal(pid: int, sig: int) -> None:
    try:
        os.kill(pid, sig)
    except (ProcessLookupError, PermissionError):
        pass


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


@contextmanager
def namespace_pair(tag: Optional[str] = None) -> Iterator[NamespacePair]:
    """:func:`create_pair`, yielded; :func:`delete_pair` whatever happens."""
    pair = create_pair(tag)
    try:
        yield pair
    finally:
        delete_pair(pair)


@functools.lru_cache(maxsize=1)
def unavailable_reason() -> Optional[str]:
    """
    Why two namespaces joined by a veth pair cannot be made here, or None when they can.

    Checked in order: Linux, root, the ``ip`` tool, then an actual pair is created and deleted
    (a container without CAP_SYS_ADMIN, or a kernel without network namespaces or veth, refuses
    here; the reason then quotes ``ip``).
    """
    if not sys.platform.startswith("linux"):
        return f"network namespaces are Linux only (this is {sys.platform})"
    if os.geteuid() != 0:
        return "not root: creating network namespaces and veth pairs needs root (CAP_SYS_ADMIN)"
    if shutil.which("ip") is None:
        return "the `ip` tool (iproute2) is not installed"
    try:
        with namespace_pair():
            pass
    except (NamespaceError, OSError, subprocess.SubprocessError) as error:
        return f"the kernel refused a network namespace pair: {error}"
    return None


def ros_env(
    base: Mapping[str, str],
    pair: NamespacePair,
    side: str,
    static_peers: bool = True,
    udp_only: bool = True,
) -> dict[str, str]:
    """
    Return the environment of a ROS process on ``side`` ("a" or "b") of ``pair``.

    ``base`` gives ROS_DOMAIN_ID and the rest; this sets SUBNET discovery (multicast on the
    veth), with ``static_peers`` the other side's address in ROS_STATIC_PEERS as well, and with
    ``udp_only`` FASTDDS_BUILTIN_TRANSPORTS=UDPv4 (no shared memory between the namespaces).
    """
    env = dict(base)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "SUBNET"
    if static_peers:
        env["ROS_STATIC_PEERS"] = pair.peer_address(side)
    else:
        env.pop("ROS_STATIC_PEERS", None)
    if udp_only:
        env["FASTDDS_BUILTIN_TRANSPORTS"] = "UDPv4"
    return env


__all__ = [
    "ADDRESS_A",
    "ADDRESS_B",
    "create_pair",
    "delete_pair",
    "namespace_pair",
    "NamespaceError",
    "NamespacePair",
    "ros_env",
    "unavailable_reason",
]
