# SPDX-License-Identifier: Apache-2.0
"""
The QoS profiles of docs/interfaces.md.

Chosen per topic on measurements (docs/performance.md).
"""

from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

#: Published once, received by late joiners (RViz, recorders, a controller started later).
LATCHED = QoSProfile(
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
    history=HistoryPolicy.KEEP_LAST,
)
#: The reference trajectory: every chunk must arrive, including at a controller that joins late.
REFERENCE = QoSProfile(
    depth=256,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
    history=HistoryPolicy.KEEP_LAST,
)
#: Sample streams a recorder must not lose, and lockstep traffic where one loss stalls the run. The
#: depth (1 s at 1 kHz) lets a subscriber that falls behind for a moment (a recorder flushing a
#: chunk, a busy core) catch up instead of losing samples.
STREAM = QoSProfile(
    depth=1000,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
    history=HistoryPolicy.KEEP_LAST,
)
#: Observers that must see every sample (recorders, tests): keep-all, so a reader that takes late
#: loses nothing from its own history; a lockstep driver waits for every reader's acknowledgement
#: every :data:`LOCKSTEP_ACK_INTERVAL` samples, so the writer's history (STREAM's depth) never
#: overwrites a sample a reader has not received. In real time nothing waits for observers.
RECORD = QoSProfile(
    depth=1000,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
    history=HistoryPolicy.KEEP_ALL,
)
LOCKSTEP_ACK_INTERVAL = 200
#: Real-time consumers that only want the newest sample.
LATEST = QoSProfile(
    depth=1,
    reliability=ReliabilityPolicy.BEST_EFFORT,
    durability=DurabilityPolicy.VOLATILE,
    history=HistoryPolicy.KEEP_LAST,
)
