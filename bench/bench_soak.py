# SPDX-License-Identifier: Apache-2.0
"""
Soak: the suite in real time at 1 kHz with the recorder for ``--minutes`` (issue #10).

Separate processes (trajectory_publisher, ccc_controller, stage_driver, bag_recorder). Every
minute: resident memory (VmRSS) of each process and the driver's late fraction over that minute
(from its /diagnostics counters). At the end: samples the driver published against
``stage/position`` messages in the bag. Target: memory growth under 5 % from minute 1 to the end,
no message lost. Results go into docs/performance.md.

    python bench/bench_soak.py [--minutes 10] [--json bench/soak.json]
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import sys
import tempfile
import time
from typing import Optional, Sequence

from ccc_bringup.testing import GraphClient, private_ros_env, start_suite, stop_all, wait_until


def rss_kib(pid: int) -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
    return 0


def main(argv: Optional[Sequence[str]] = None) -> int:
    from diagnostic_msgs.msg import DiagnosticArray

    from ccc_tools.bagio import BagReader

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--minutes", type=float, default=10.0)
    parser.add_argument("--json", type=Path)
    args = parser.parse_args(argv)
    env = private_ros_env()
    client = GraphClient(env, name="ccc_soak")
    arrays = client.collect(DiagnosticArray, "/diagnostics", 50)
    bag = Path(tempfile.mkdtemp(prefix="ccc_soak_")) / "bag"

    def status_of(name: str) -> dict:
        for array in reversed(list(arrays)):
            for status in array.status:
                if status.name == name:
                    return dict({kv.key: kv.value for kv in status.values}, message=status.message)
        return {}

    def driver() -> dict:
        return status_of("/stage_driver: stage")

    processes = start_suite(env=env, echo=False, record=str(bag))
    rows = []
    try:
        wait_until(lambda: int(driver().get("samples", 0)) > 0, 60.0, "the first sample")
        last = driver()
        for minute in range(1, int(args.minutes) + 1):
            time.sleep(60.0)
            now = driver()
            samples = int(now["samples"]) - int(last["samples"])
            late = int(now["late_commands"]) - int(last["late_commands"])
            row = {
                "minute": minute,
                "samples": samples,
                "late_fraction": late / max(samples, 1),
                "skipped_ticks": int(now["skipped_ticks"]) - int(last["skipped_ticks"]),
                "rss_kib": {p.name: rss_kib(p.popen.pid) for p in processes},
                "driver": now.get("message"),
                "controller": status_of("/ccc_controller: law").get("message"),
                "loadavg": [round(x, 2) for x in os.getloadavg()],
            }
            rows.append(row)
            print(json.dumps(row), flush=True)
            last = now
        published = int(driver()["samples"])
    finally:
        stop_all(processes)
        client.close()
    reader = BagReader(bag)
    from geometry_msgs.msg import PointStamped
    from rclpy.serialization import deserialize_message

    raw = list(reader.raw_messages(["/stage/position"]))
    recorded = len(raw)
    # the driver stamps sample k at t_first + k / rate (skipped ticks leave no gap in k), so the
    # stamps of the first and last recorded sample say how many lie between them
    first, last = (deserialize_message(raw[i].data, PointStamped).header.stamp for i in (0, -1))
    span_s = (last.sec - first.sec) + (last.nanosec - first.nanosec) * 1e-9
    expected_between = round(span_s * 1000.0) + 1
    growth = {
        name: rows[-1]["rss_kib"][name] / max(rows[0]["rss_kib"][name], 1) - 1.0
        for name in rows[0]["rss_kib"]
    }
    result = {
        "minutes": rows,
        "rss_growth_from_minute_1": growth,
        "positions_published_at_last_report": published,
        "positions_recorded": recorded,
        "positions_between_first_and_last_recorded": expected_between,
        "positions_lost_after_the_recorder_subscribed": expected_between - recorded,
    }
    print(json.dumps({k: v for k, v in result.items() if k != "minutes"}, indent=1))
    if args.json:
        args.json.write_text(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
