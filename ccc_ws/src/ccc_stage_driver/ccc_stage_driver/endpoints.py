# SPDX-License-Identifier: Apache-2.0
"""
Who publishes on the driver's topics, by DDS endpoint (ROS-free).

The stage driver must be the only publisher of ``stage/position`` and its controller the only
publisher of ``stage/command``. Node names cannot tell: a second driver started with the same
name (the same parameter file) has the same fully qualified name, and the graph names a node
``_NODE_NAMESPACE_UNKNOWN_/...`` until its discovery data arrives. Each publisher endpoint has its
own GID, so the publishers are counted by GID: this driver owns exactly one on ``stage/position``.

A process killed with SIGKILL leaves its endpoints in the other processes' graph until its DDS
participant lease ends (Fast DDS: 20 s). A controller restarted within that time would be "a
second commander" beside its own corpse. What tells them apart is that the dead endpoint sends
nothing: a publisher that appears after no command has arrived for :data:`LEFTOVER_QUIET_S`
while the driver samples is taken as the successor of the silent ones, and those as leftovers,
until they leave the graph. A leftover that turns out to be alive (a second answer to samples
already answered) is a second commander after all.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import Any, Optional, Sequence

#: Commands must have stopped this long (s) before a new publisher appears for the publishers
#: already there to be taken as a dead process's leftovers (the driver's command timeout is
#: 0.05 s; the graph is looked at every 0.2 s).
LEFTOVER_QUIET_S = 0.5


@dataclass(frozen=True)
class Endpoint:
    """One publisher endpoint: its DDS GID and the node the graph names for it."""

    gid: bytes
    node: str


def node_names(endpoints: Sequence[Endpoint]) -> str:
    return ", ".join(sorted(e.node for e in endpoints))


def second_drivers(topic: str, endpoints: Sequence[Endpoint], own: int = 1) -> Optional[str]:
    """
    The fault when more endpoints publish ``topic`` than this driver owns (``own``), else None.

    Counted by GID, so a second driver with this driver's own node name is caught too.
    """
    distinct = {e.gid: e for e in endpoints}
    if len(distinct) <= own:
        return None
    return (
        f"a second stage driver publishes {topic}: {len(distinct)} publishers, this driver owns "
        f"{own} ({node_names(list(distinct.values()))}); stop the other one"
    )


class CommandActivity:
    """
    When commands arrived, as seen at each graph check (no per-command cost).

    ``observe`` takes a counter that grows with every command the driver receives (answered,
    refused, unmatched, foreign). :meth:`quiet` is the longest stretch without a command over
    the last :data:`LOOKBACK_S`: a newcomer's first commands, seen in the graph a check or two
    after they arrive, do not hide the silence of the endpoint before it; a commander that
    answers every period never leaves a stretch longer than two checks.
    """

    LOOKBACK_S = 3.0

    def __init__(self) -> None:
        self._count: Optional[int] = None
        self._changes: deque[float] = deque()
        self._anchor: Optional[float] = None  # the newest change older than the look-back

    def observe(self, now: float, count: int) -> None:
        """Take the command counter at a graph check at ``now`` (s, monotonic)."""
        if self._count is not None and count != self._count:
            self._changes.append(now)
        self._count = count
        while self._changes and self._changes[0] < now - self.LOOKBACK_S:
            self._anchor = self._changes.popleft()

    def quiet(self, now: float) -> float:
        """The longest time without a command in the look-back (s; inf: never a command)."""
        times = ([] if self._anchor is None else [self._anchor]) + list(self._changes)
        if not times:
            return float("inf")
        times.append(now)
        return max(later - earlier for earlier, later in zip(times, times[1:]))


class CommanderWatch:
    """One commander on ``stage/command``, a dead one's leftover endpoint tolerated (see above)."""

    def __init__(self, topic: str) -> None:
        self.topic = topic
        self.known: dict[bytes, Endpoint] = {}
        self.leftovers: dict[bytes, Endpoint] = {}
        self._unasked_at_marking = 0

    def update(
        self, endpoints: Sequence[Endpoint], quiet_s: float, unasked_commands: int
    ) -> tuple[Optional[str], list[str]]:
        """
        Return (the fault, else None; what changed, one line each, to log).

        ``quiet_s``: the longest stretch without a command lately (:meth:`CommandActivity.quiet`;
        0 while the driver does not sample, so no command is expected); ``unasked_commands``: how
        many commands so far answered a sample that was answered already (real time: the driver
        asks once per sample).
        """
        notes: list[str] = []
        current = {e.gid: e for e in endpoints}
        for gid in [g for g in self.leftovers if g not in current]:
            gone = self.leftovers.pop(gid)
            notes.append(
                f"the leftover endpoint of {gone.node} on {self.topic} left the graph (its "
                "process is gone)"
            )
        self.known = {gid: e for gid, e in self.known.items() if gid in current}
        new = [e for gid, e in current.items() if gid not in self.known]
        silent = [e for gid, e in self.known.items() if gid not in self.leftovers]
        if new and silent and quiet_s >= LEFTOVER_QUIET_S:
            for e in silent:
                self.leftovers[e.gid] = e
            self._unasked_at_marking = unasked_commands
            notes.append(
                f"{node_names(silent)} on {self.topic} sent nothing for {quiet_s:.1f} s before "
                f"{node_names(new)} appeared: taken for a dead process's leftover endpoint "
                "(DDS drops it when its lease ends, about 20 s), not a second commander; "
                "following the new one"
            )
        self.known.update((e.gid, e) for e in new)
        live = [e for gid, e in current.items() if gid not in self.leftovers]
        if len(live) > 1:
            return (
                f"{len(live)} publishers on {self.topic} ({node_names(live)}): one commander only",
                notes,
            )
        if self.leftovers and unasked_commands > self._unasked_at_marking:
            return (
                f"{node_names(list(self.leftovers.values()))} on {self.topic}, taken for a dead "
                "process's leftover endpoint, sends commands: two commanders; one commander "
                "only",
                notes,
            )
        return None, notes


def graph_endpoints(infos: Sequence[Any]) -> list[Endpoint]:
    """Return rclpy's ``TopicEndpointInfo`` list as :class:`Endpoint` (GID bytes, node name)."""
    return [
        Endpoint(bytes(info.endpoint_gid), f"{info.node_namespace.rstrip('/')}/{info.node_name}")
        for info in infos
    ]
