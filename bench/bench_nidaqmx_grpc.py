# SPDX-License-Identifier: Apache-2.0
"""
The nidaqmx backend over gRPC on the wall-clock fake NI server: call costs and rates that hold.

For each added transport latency (``--call-latency``) it starts the fake NI gRPC Device Server
on wall time, measures the dry round trips as the driver does at configure
(:mod:`ccc_stage_driver.timing_budget`), and runs the driver's real-time schedule for
``--seconds`` at each rate (pipelined calls, wake the measured time before the edge, write,
take the next edge, read), counting late waits (the card saw the wait after its edge), lost
samples (no read took an edge's sample) and edges the loop itself came back too late for. The load average is printed beside each figure:
this VM's call costs change several-fold with the other work on its two cores.

    python bench/bench_nidaqmx_grpc.py --latency 0 0.7ms --rates 100 200 300 500 --seconds 10
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

import numpy as np

from ccc_stage_driver.daqmx_fake_server import _duration
from ccc_stage_driver.nidaqmx_backend import NidaqmxBackend, NidaqmxSettings
from ccc_stage_driver.timing_budget import assess, measure_round_trips, summary, wake_early_ns


def run(latency_s: float, rate: float, seconds: float) -> dict:
    server = subprocess.Popen(
        [sys.executable, "-m", "ccc_stage_driver.daqmx_fake_server", "--port", "0", "--clock",
         "wall", "--call-latency", f"{latency_s}", "--call-jitter", f"{latency_s * 2 / 7}"],
        stdout=subprocess.PIPE,
        text=True,
    )
    address = server.stdout.readline().strip()
    stage = NidaqmxBackend(NidaqmxSettings(grpc_address=address), rate, np.zeros(2))
    try:
        stage.connect()
        trips = measure_round_trips(
            stage.wait_for_sample_clock, stage.sample, lambda: stage.write(np.zeros(2)),
            1.0 / rate,
        )
        budget = assess(trips, rate, pipelined=stage.pipeline_calls(True))
        wake_ns = wake_early_ns(budget, 300_000, 1e9 / rate)
        late = stage.wait_for_sample_clock()
        edge_ns = time.monotonic_ns() - (round(1e9 / rate) if late else 0)
        periods, late_waits, skipped = int(rate * seconds), 0, 0
        for _ in range(periods):
            deadline = edge_ns + round(1e9 / rate) - wake_ns
            while (remaining := deadline - time.monotonic_ns()) > 0:
                if remaining > 200_000:
                    time.sleep((remaining - 150_000) / 1e9)
            stage.write(np.ones(2))
            late = stage.wait_for_sample_clock()
            late_waits += late
            edge_ns = time.monotonic_ns() - (round(1e9 / rate) if late else 0)
            stage.sample()
            skipped += stage.take_skipped_edges()
    finally:
        stage.close(np.zeros(2))
        server.terminate()
        server.wait(10)
    return {
        "latency_ms": latency_s * 1e3,
        "rate_hz": rate,
        "load_average": round(os.getloadavg()[0], 2),
        "read_ms": summary(trips.read_s),
        "write_ms": summary(trips.write_s),
        "budget": budget.describe(),
        "fits": budget.fits,
        "late_waits": late_waits,
        "lost_samples": stage.lost_samples,
        "edges_skipped_by_the_loop": skipped,
        "periods": periods,
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.strip().split("\n\n")[0])
    parser.add_argument("--latency", nargs="+", type=_duration, default=[0.0, 0.0007])
    parser.add_argument("--rates", nargs="+", type=float, default=[100.0, 200.0, 300.0, 500.0])
    parser.add_argument("--seconds", type=float, default=10.0)
    args = parser.parse_args()
    for latency_s in args.latency:
        for rate in args.rates:
            print(json.dumps(run(latency_s, rate, args.seconds)), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
