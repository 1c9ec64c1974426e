"""
Where one lockstep sample's round trip goes across processes, beside the bare pair (issue #18).

    python bench/bench_critical_path.py [--seconds 12]

The suite runs in lockstep as separate processes (trajectory_publisher, ccc_controller,
stage_driver), then the bare pair of bench/bare_pair.py. Every child process imports a hook (a
``sitecustomize`` module in a temporary directory put on their ``PYTHONPATH``) that stamps, with
``time.monotonic_ns`` (one clock for every process), the start and end of each ``Publisher.publish``
on the sample and answer topics and the entry of the driver's and the controller's sample
callbacks, and writes them to a JSON file at exit. A wrapper costs about 0.3 us a call.

Printed (p50 / p90 / mean, us): the hop driver -> controller (publish start to callback entry),
the controller's own part (callback entry to its command's publish), the hop back, the driver's
part, the whole round trip; and the bare pair's two halves and round trip. 2026-12-24, before and
after the controller's step in floats (docs/performance.md): the controller's part 56 -> 33 us,
the round trip 311 -> 277 us, the bare pair's 266-270 us.
"""

from __future__ import annotations

import argparse
import glob
import json
import os
from pathlib import Path
import sys
import tempfile
import time

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bare_pair import run_bare_pair, summary  # noqa: E402
from ccc_bringup.launcher import start_suite, stop_all  # noqa: E402
from ccc_bringup.testing import private_ros_env  # noqa: E402

HOOK = '''
import os, sys
if os.environ.get("CRITICAL_PATH_OUT"):
    import atexit, json, time
    RECORD = []
    mono = time.monotonic_ns
    from rclpy.publisher import Publisher
    publish = Publisher.publish
    def stamped_publish(self, msg):
        start = mono()
        try:
            return publish(self, msg)
        finally:
            topic = self.topic_name
            if topic.endswith(("stage/position", "stage/command", "bare/sample", "bare/answer")):
                RECORD.append(("publish " + topic.rsplit("/", 1)[-1], start, mono()))
    Publisher.publish = stamped_publish
    def stamp_entry(cls, name):
        method = getattr(cls, name)
        def stamped(self, *args, **kwargs):
            RECORD.append((name, mono(), 0))
            return method(self, *args, **kwargs)
        setattr(cls, name, stamped)
    role = " ".join(sys.argv[:2])
    if "stage_driver" in role:
        from ccc_stage_driver.driver_node import StageDriver
        stamp_entry(StageDriver, "_on_command")
        role = "driver"
    elif "ccc_controller" in role:
        from ccc_controller.controller_node import ControllerNode
        stamp_entry(ControllerNode, "_on_position")
        role = "controller"
    elif "bare_pair" in role:
        role = "bare_" + (sys.argv[1] if len(sys.argv) > 1 else "")
    else:
        role = None
    if role:
        def dump():
            path = f"{os.environ['CRITICAL_PATH_OUT']}/{role}_{os.getpid()}.json"
            with open(path, "w") as f:
                json.dump(RECORD, f)
        atexit.register(dump)
'''


def _quantiles(values_ns: np.ndarray) -> str:
    us = values_ns / 1e3
    return (
        f"p50 {np.percentile(us, 50):6.1f}  p90 {np.percentile(us, 90):6.1f}  "
        f"mean {us.mean():6.1f} us"
    )


def _records(out: str, role: str) -> list:
    files = glob.glob(f"{out}/{role}_*.json")
    if not files:
        raise SystemExit(f"no record of {role} in {out}: did the process start and exit cleanly?")
    return json.load(open(files[0]))


def _starts(records: list, name: str) -> np.ndarray:
    return np.array([start for what, start, _ in records if what == name], dtype=np.int64)


def suite_segments(out: str, settle_s: float = 3.0) -> dict[str, np.ndarray]:
    """Per sample of the steady state: its four segments and the round trip (ns)."""
    driver, controller = _records(out, "driver"), _records(out, "controller")
    published = _starts(driver, "publish position")
    driver_in = _starts(driver, "_on_command")
    controller_in = _starts(controller, "_on_position")
    answered = _starts(controller, "publish command")
    rows = []
    for i, start in enumerate(published[:-1]):
        if start < published[0] + settle_s * 1e9:
            continue
        c = np.searchsorted(controller_in, start)
        a = np.searchsorted(answered, start)
        d = np.searchsorted(driver_in, start)
        if max(c, a, d) >= min(len(controller_in), len(answered), len(driver_in)):
            break
        nxt = published[i + 1]
        if not start < controller_in[c] <= answered[a] < driver_in[d] <= nxt:
            continue  # a re-sent sample or a stray answer: not one clean round trip
        rows.append((controller_in[c] - start, answered[a] - controller_in[c],
                     driver_in[d] - answered[a], nxt - driver_in[d], nxt - start))
    columns = np.array(rows, dtype=np.int64).T
    names = ("driver publishes -> controller's callback", "controller: callback -> its publish",
             "controller publishes -> driver's callback", "driver: callback -> next publish",
             "round trip")
    return dict(zip(names, columns))


def bare_segments(out: str) -> dict[str, np.ndarray]:
    sampler = _starts(_records(out, "bare_sampler"), "publish sample")
    echo = _starts(_records(out, "bare_echo"), "publish answer")
    rows = []
    for start, nxt in zip(sampler[:-1], sampler[1:]):
        e = np.searchsorted(echo, start)
        if e < len(echo) and echo[e] < nxt:
            rows.append((echo[e] - start, nxt - echo[e], nxt - start))
    columns = np.array(rows, dtype=np.int64).T
    names = ("bare: sample published -> answer published",
             "bare: answer published -> next sample published", "bare: round trip")
    return dict(zip(names, columns))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=12.0, help="the suite's run (wall s)")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="ccc_critical_path_") as hook_dir, \
            tempfile.TemporaryDirectory(prefix="ccc_critical_path_out_") as out:
        Path(hook_dir, "sitecustomize.py").write_text(HOOK)
        sys.path.insert(0, hook_dir)  # the launcher and the bare pair pass sys.path on
        env = private_ros_env()
        env["CRITICAL_PATH_OUT"] = out
        overrides = {"stage_driver": {"duration": 1000.0, "wait_for_subscribers": 1}}
        processes = start_suite(lockstep=True, overrides=overrides, env=env, echo=False)
        try:
            time.sleep(args.seconds)
        finally:
            stop_all(processes)
        print(summary(run_bare_pair("lockstep", rate=1000.0, seconds=6.0, env=env)))
        segments = {**suite_segments(out), **bare_segments(out)}
    print(f"load average {os.getloadavg()[0]:.2f}")
    for name, values in segments.items():
        print(f"{name:50s} {_quantiles(values)} ({len(values)} samples)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
