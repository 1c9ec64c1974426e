# SPDX-License-Identifier: Apache-2.0
"""Time stamps as integer nanoseconds (ROS-free): a float of epoch seconds cannot hold ns."""

from __future__ import annotations

from typing import Final

NS_PER_S: Final[int] = 1_000_000_000
