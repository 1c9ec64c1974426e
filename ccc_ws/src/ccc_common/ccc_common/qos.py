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
#: writer's depth is its retransmission window: 10 s at 1 kHz, 1 s of a composed lockstep run
#: (10,000 samples/s), so a reader in another process that falls behind for a moment (a recorder
#: flushing a chunk, a busy core) is served again instead of losing samples. A few hundred kB per
#: topic.
STREAM = QoSProfile(
    depth=10000,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
    history=HistoryPolicy.KEEP_LAST,
)
#: Observers that must see every sample (recorders, tests): keep-all, so a reader that takes late
#: loses nothing from its own history (the writer's STREAM depth bounds what it can re-send).
RECORD = QoSProfile(
    depth=1000,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
    history=HistoryPolicy.KEEP_ALL,
)
#: Real-time consumers that only want the newest sample.
LATEST = QoSProfile(
    depth=1,
    reliability=ReliabilityPolicy.BEST_EFFORT,
    durability=DurabilityPolicy.VOLATILE,
    history=HistoryPolicy.KEEP_LAST,
)
