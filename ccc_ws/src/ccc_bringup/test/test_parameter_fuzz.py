# SPDX-License-Identifier: Apache-2.0
"""
Fuzz every node's parameter services (issue #10).

The real suite (trajectory_publisher, ccc_controller, stage_driver; real time) gets a few hundred
seeded random SetParameters and SetParametersAtomically requests: existing names with wrong
types, integers for doubles, out-of-range, just-past-the-edge, NaN/inf and huge/tiny numbers,
empty and odd strings, choices not in the list, read-only parameters, unknown names, unset values,
batches mixing valid and invalid, and valid in-range changes that keep the loop out of its safety
faults. After every request: a rejected parameter gives a reason and changes nothing (no other
parameter of the node either), an accepted one reads back exactly and is valid by the node's
table. Every ``CHECK_EVERY`` requests and at the end: every process is running and the driver's and
the controller's ``samples`` diagnostics counters still climb.

``CCC_FUZZ_SEED`` and ``CCC_FUZZ_REQUESTS`` change the seed and the number of requests.
"""

from __future__ import annotations

from collections import Counter
import math
import os
import random
import threading
import time
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray
import pytest
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterType, ParameterValue
from rcl_interfaces.srv import (
    GetParameters,
    ListParameters,
    SetParameters,
    SetParametersAtomically,
)

from ccc_bringup.testing import GraphClient, private_ros_env, start_suite, stop_all, wait_until
from ccc_common.parameter_table import ParameterSpec
from ccc_controller.parameters import TABLE as CONTROLLER_TABLE
from ccc_paths.parameters import TABLE as PATHS_TABLE
from ccc_stage_driver.parameters import TABLE as DRIVER_TABLE

pytestmark = pytest.mark.ros

SEED = int(os.environ.get("CCC_FUZZ_SEED", "10"))
REQUESTS = int(os.environ.get("CCC_FUZZ_REQUESTS", "300"))
CHECK_EVERY = 60
TABLES = {
    "trajectory_publisher": PATHS_TABLE,
    "ccc_controller": CONTROLLER_TABLE,
    "stage_driver": DRIVER_TABLE,
}
DIAGNOSTICS = {"stage_driver": "/stage_driver: stage", "ccc_controller": "/ccc_controller: law"}

# valid in-range changes that keep the loop clear of its safety faults (the divergence watchdog,
# the soft position limits inside the travel, refused commands); anything not listed is only ever
# "changed" to its current value
SAFE_RANGES: dict[str, dict[str, tuple]] = {
    "ccc_controller": {
        "kp_": (0.0, 4.0e3),
        "ki_": (4.0e6, 6.0e6),
        "kd_": (1000.0, 2500.0),
        "kci_": (4.0e6, 6.0e6),
        "tracking_time_constant": (0.002, 0.05),
    },
    "stage_driver": {
        "refuse_margin": (0.5, 3.0),
        "command_timeout": (0.05, 1.0),
        "ramp_rate": (1.0, 1000.0),
        "slew_rate": (100.0, 1.0e4),
        "position_min_": (-1.0, -1.0e-6),
        "position_max_": (51e-6, 1.0),
        "max_speed": (0.02, 100.0),
        "stuck_samples": (200, 100000),
        "stuck_output_change": (0.5, 20.0),
    },
}
ODD_STRINGS = (
    "", " ", "\n", "\t\x00", "LINEAR", "linear ", " back_calculation", "none;rm -rf /",
    "\u00fc\u221e\U0001f600", "x" * 10000, "true", "1.0", "nan", "${HOME}",
)
UNKNOWN_NAMES = (
    "kp_z", "kp_x ", " kp_x", "KP_X", "/kp_x", "kp_x.", "a.b.c", "qos_overrides./x.depth",
    "stage_driver.u_max_x", "u_max", "estimator2", "_", "x" * 300, "\u00fc",
)


class Fuzzer:
    """The request generator and the client's persistent parameter-service clients."""

    def __init__(self, client: GraphClient, rng: random.Random) -> None:
        self.client = client
        self.rng = rng
        self.clients: dict[tuple[str, Any], Any] = {}
        self.specs = {node: {s.name: s for s in table} for node, table in TABLES.items()}

    # services ------------------------------------------------------------------------------
    def _call(self, node: str, srv: Any, suffix: str, request: Any, timeout: float = 10.0) -> Any:
        key = (node, srv)
        if key not in self.clients:
            self.clients[key] = self.client.node.create_client(srv, f"/{node}/{suffix}")
            assert self.clients[key].wait_for_service(timeout_sec=timeout), f"/{node}/{suffix}"
        future = self.clients[key].call_async(request)
        deadline = time.monotonic() + timeout
        while not future.done():
            assert time.monotonic() < deadline, f"/{node}/{suffix}: no answer in {timeout} s"
            time.sleep(0.002)
        return future.result()

    def get(self, node: str, names: list[str]) -> dict[str, Any]:
        response = self._call(node, GetParameters, "get_parameters", GetParameters.Request(
            names=names))
        assert len(response.values) == len(names), (node, names, response)
        return {name: python_value(v) for name, v in zip(names, response.values)}

    def declared(self, node: str) -> list[str]:
        response = self._call(node, ListParameters, "list_parameters", ListParameters.Request())
        return list(response.result.names)

    def undeclared(self, node: str, name: str) -> bool:
        """Whether ``name`` is not declared (rclpy answers a get of one with no values)."""
        response = self._call(node, GetParameters, "get_parameters", GetParameters.Request(
            names=[name]))
        return not response.values

    def set_values(
        self, node: str, items: list[tuple[str, Any]], atomic: bool
    ) -> list[tuple[bool, str]]:
        params = [ParameterMsg(name=n, value=value_msg(v)) for n, v in items]
        if atomic:
            result = self._call(node, SetParametersAtomically, "set_parameters_atomically",
                                SetParametersAtomically.Request(parameters=params)).result
            return [(result.successful, result.reason)] * len(items)
        results = self._call(node, SetParameters, "set_parameters",
                             SetParameters.Request(parameters=params)).results
        assert len(results) == len(items), (node, items, results)
        return [(r.successful, r.reason) for r in results]

    # requests ------------------------------------------------------------------------------
    def valid_value(self, node: str, spec: ParameterSpec, current: Any) -> Any:
        rng = self.rng
        if node == "trajectory_publisher":  # applied only at start-up: anything in range
            if spec.choices:
                return rng.choice(spec.choices)
            if isinstance(spec.default, bool):
                return rng.random() < 0.5
            if isinstance(spec.default, int) and spec.low is not None:
                return rng.randint(int(spec.low), int(spec.high))
            if isinstance(spec.default, float) and spec.low is not None:
                return rng.choice([spec.low, spec.high, rng.uniform(spec.low, spec.high)])
            return current
        for prefix, (low, high) in SAFE_RANGES[node].items():
            if spec.name.startswith(prefix):
                return rng.randint(low, high) if isinstance(low, int) else rng.uniform(low, high)
        if spec.choices:
            return rng.choice(spec.choices)
        if isinstance(spec.default, bool):
            return rng.random() < 0.5
        return current

    def invalid_value(self, spec: ParameterSpec, edges: bool) -> tuple[str, Any]:
        """
        A value ``spec`` must refuse, with what kind it is.

        ``edges``: also doubles just past a range end inside rclpy's tolerance (the controller and
        the driver take those, test_values_just_past_a_range_end_are_rejected; a gain of 1e12
        taken would trip the divergence watchdog).
        """
        rng = self.rng
        d = spec.default
        kinds = ["wrong_type", "not_set"]
        if isinstance(d, float):
            kinds += ["int_for_double", "nonfinite"]
            kinds += ["out_of_range"] * 3 * (spec.low is not None)
        if isinstance(d, int) and not isinstance(d, bool) and spec.low is not None:
            kinds += ["out_of_range"] * 3
        if spec.choices:
            kinds += ["bad_choice"] * 3
        kind = rng.choice(kinds)
        if kind == "wrong_type":
            candidates: list[Any] = [
                True, False, 0, 7, -3, 2**62, 1.5, 0.0, "", "fast", [1.0, 2.0], [1, 2], [True],
                ["a", "b"], [], b"\x00\xff",
            ]
            return kind, rng.choice([c for c in candidates if not _typed_like(d, c)])
        if kind == "not_set":
            return kind, None
        if kind == "int_for_double":
            return kind, rng.choice([0, 1, -1, int(d) if math.isfinite(d) else 1, 10**6])
        if kind == "nonfinite":
            return kind, rng.choice([math.nan, math.inf, -math.inf, -math.nan])
        if kind == "bad_choice":
            return kind, rng.choice([s for s in ODD_STRINGS if s not in spec.choices])
        low, high = spec.low, spec.high
        if isinstance(d, int):
            return kind, rng.choice([
                int(low) - 1, int(high) + 1, int(low) - 1000, int(high) + 10**9, -2**63,
                2**63 - 1,
            ])
        span = high - low
        return kind, rng.choice([v for v in [  # (high + 5e-10 is high itself when high is big)
            low - span * 1e-3, high + span * 1e-3, low - 1.0, high + 1.0, -1e308, 1e308,
            low - span * 1e-6, high + span * 1e-6,  # just past an end
            math.nextafter(low, -math.inf), math.nextafter(high, math.inf),
            low - 5e-10, high + 5e-10,
        ] if spec.problem(v) is not None and (edges or not at_range_edge(spec, v))])

    def item(self, node: str, current: dict[str, Any]) -> tuple[str, Any, str]:
        """One (name, value, kind); kind "valid" for a change the node should take."""
        rng = self.rng
        specs = self.specs[node]
        roll = rng.random()
        if roll < 0.08:
            return rng.choice(UNKNOWN_NAMES), rng.choice([1.0, 1, "x", True]), "unknown"
        if roll < 0.18:
            read_only = [s for s in specs.values() if s.read_only]
            spec = rng.choice(read_only)
            return spec.name, current[spec.name], "read_only"
        writable = [s for s in specs.values() if not s.read_only]
        spec = rng.choice(writable)
        if roll < 0.55:
            return spec.name, self.valid_value(node, spec, current[spec.name]), "valid"
        kind, value = self.invalid_value(spec, edges=True)
        return spec.name, value, kind


def _typed_like(default: Any, value: Any) -> bool:
    if isinstance(default, tuple):  # a string or a double array
        element = type(default[0]) if default else str
        return isinstance(value, list) and bool(value) and all(
            type(v) is element for v in value
        )
    return type(default) is type(value)


def value_msg(value: Any) -> ParameterValue:
    v = ParameterValue()
    if value is None:
        v.type = ParameterType.PARAMETER_NOT_SET
    elif isinstance(value, bool):
        v.type, v.bool_value = ParameterType.PARAMETER_BOOL, value
    elif isinstance(value, int):
        v.type, v.integer_value = ParameterType.PARAMETER_INTEGER, value
    elif isinstance(value, float):
        v.type, v.double_value = ParameterType.PARAMETER_DOUBLE, value
    elif isinstance(value, str):
        v.type, v.string_value = ParameterType.PARAMETER_STRING, value
    elif isinstance(value, bytes):
        v.type = ParameterType.PARAMETER_BYTE_ARRAY
        v.byte_array_value = [bytes([b]) for b in value]
    elif all(isinstance(x, bool) for x in value):
        v.type, v.bool_array_value = ParameterType.PARAMETER_BOOL_ARRAY, list(value)
    elif all(isinstance(x, int) for x in value):
        v.type, v.integer_array_value = ParameterType.PARAMETER_INTEGER_ARRAY, list(value)
    elif all(isinstance(x, float) for x in value):
        v.type, v.double_array_value = ParameterType.PARAMETER_DOUBLE_ARRAY, list(value)
    else:
        v.type, v.string_array_value = ParameterType.PARAMETER_STRING_ARRAY, list(value)
    return v


def python_value(v: ParameterValue) -> Any:
    t = v.type
    return {
        ParameterType.PARAMETER_NOT_SET: lambda: None,
        ParameterType.PARAMETER_BOOL: lambda: v.bool_value,
        ParameterType.PARAMETER_INTEGER: lambda: v.integer_value,
        ParameterType.PARAMETER_DOUBLE: lambda: v.double_value,
        ParameterType.PARAMETER_STRING: lambda: v.string_value,
        ParameterType.PARAMETER_BYTE_ARRAY: lambda: bytes(b[0] for b in v.byte_array_value),
        ParameterType.PARAMETER_BOOL_ARRAY: lambda: list(v.bool_array_value),
        ParameterType.PARAMETER_INTEGER_ARRAY: lambda: list(v.integer_array_value),
        ParameterType.PARAMETER_DOUBLE_ARRAY: lambda: list(v.double_array_value),
        ParameterType.PARAMETER_STRING_ARRAY: lambda: list(v.string_array_value),
    }[t]()


def at_range_edge(spec: ParameterSpec, value: Any) -> bool:
    """
    Whether ``value`` is a double just outside ``spec``'s range, inside rclpy's edge tolerance.

    rclpy takes a double within a relative ``Node.PARAM_REL_TOL`` (1e-6) of either end of a
    FloatingPointRange as in range, so only the node's own validation can refuse it.
    """
    if not isinstance(value, float) or spec.low is None or spec.low <= value <= spec.high:
        return False
    return any(math.isclose(value, end, rel_tol=1e-6) for end in (spec.low, spec.high))


def same(a: Any, b: Any) -> bool:
    """Equal value and type (NaN equals NaN; doubles compare exactly)."""
    if type(a) is not type(b):
        return False
    if isinstance(a, float) and math.isnan(a):
        return math.isnan(b)
    return a == b


def short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


class Diagnostics:
    """The newest ``samples`` counter of the driver's and the controller's status."""

    def __init__(self, client: GraphClient) -> None:
        self.lock = threading.Lock()
        self.latest: dict[str, dict] = {}
        client.node.create_subscription(DiagnosticArray, "/diagnostics", self._on, 10)

    def _on(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            for node, name in DIAGNOSTICS.items():
                if status.name == name:
                    values = {kv.key: kv.value for kv in status.values}
                    with self.lock:
                        self.latest[node] = dict(values, level=status.level,
                                                 message=status.message)

    def samples(self, node: str) -> int:
        with self.lock:
            return int(self.latest.get(node, {}).get("samples", -1))

    def status(self, node: str) -> dict:
        with self.lock:
            return dict(self.latest.get(node, {}))


@pytest.fixture(scope="module")
def suite():
    env = private_ros_env()
    client = GraphClient(env, name="ccc_parameter_fuzz")
    diagnostics = Diagnostics(client)
    processes = start_suite(env=env, echo=False)
    try:
        wait_until(
            lambda: all(diagnostics.samples(node) > 0 for node in DIAGNOSTICS), 30.0,
            "the driver's and the controller's first diagnostics with samples",
        )
        yield client, diagnostics, processes
    finally:
        stop_all(processes)
        client.close()


def assert_alive(processes, diagnostics: Diagnostics, since: dict[str, int], when: str) -> None:
    for process in processes:
        assert process.popen.poll() is None, (
            f"{process.name} exited ({process.popen.returncode}) {when}; last output:\n"
            + "\n".join(process.output)
        )
    for node, before in since.items():
        wait_until(lambda: diagnostics.samples(node) > before, 5.0,
                   f"{node}'s diagnostics samples to climb past {before} {when}")
        since[node] = diagnostics.samples(node)


def test_parameter_services_survive_a_fuzz(suite):
    client, diagnostics, processes = suite
    rng = random.Random(SEED)
    fuzzer = Fuzzer(client, rng)
    nodes = list(TABLES)
    # the table's names the running node declares (a build older than the sources may lack some)
    all_names = {}
    for node in nodes:
        declared = set(fuzzer.declared(node))
        all_names[node] = [s.name for s in TABLES[node] if s.name in declared]
        missing = [s.name for s in TABLES[node] if s.name not in declared]
        if missing:
            print(f"\n/{node} does not declare {missing} (an older build?): not fuzzed")
        fuzzer.specs[node] = {n: fuzzer.specs[node][n] for n in all_names[node]}
    counts: Counter = Counter()
    findings: list[str] = []
    known: list[str] = []
    since = {node: diagnostics.samples(node) for node in DIAGNOSTICS}
    started = time.monotonic()

    for k in range(REQUESTS):
        node = nodes[k % len(nodes)] if k < len(nodes) else rng.choice(nodes)
        current = fuzzer.get(node, all_names[node])
        size = 1 if rng.random() < 0.6 else rng.randint(2, 5)
        items: list[tuple[str, Any, str]] = []
        for _ in range(size * 3):  # distinct names only: the expected outcome stays well-defined
            name, value, kind = fuzzer.item(node, current)
            if name not in {n for n, _, _ in items}:
                items.append((name, value, kind))
            if len(items) == size:
                break
        atomic = rng.random() < 0.5
        names = all_names[node]
        unknown = [n for n, _, _ in items if n not in current]
        before = fuzzer.get(node, names)
        results = fuzzer.set_values(node, [(n, v) for n, v, _ in items], atomic)
        after = fuzzer.get(node, names)
        for name in unknown:
            if not fuzzer.undeclared(node, name):
                findings.append(f"request {k} to /{node}: {name!r} got declared")

        request = (
            f"request {k} to /{node} ({'atomic' if atomic else 'set_parameters'}): "
            + ", ".join(f"{n}={short(v)} [{kind}]" for n, v, kind in items)
        )
        expected = dict(before)
        restore: list[tuple[str, Any]] = []
        for (name, value, kind), (ok, reason) in zip(items, results):
            spec = fuzzer.specs[node].get(name)
            if ok:
                if name in expected:
                    expected[name] = value
                problem = None
                if spec is None or spec.read_only or kind != "valid":
                    problem = f"accepted {name}={short(value)} ({kind})"
                elif spec.problem(value) is not None or not _typed_like(spec.default, value):
                    problem = f"accepted an invalid value: {spec.problem(value)}"
                if problem:
                    findings.append(f"{request}: {problem}")
            else:
                if not reason.strip():
                    findings.append(f"{request}: {name} rejected without a reason")
        accepted = all(ok for ok, _ in results)
        counts[node, "requests"] += 1
        counts[node, "accepted" if accepted else "rejected" if not any(
            ok for ok, _ in results) else "partly accepted"] += 1
        counts[node, "valid items"] += sum(kind == "valid" for _, _, kind in items)
        changed = [n for n in names if not same(after[n], expected[n])]
        if changed:
            findings.append(
                f"{request}: results {[ok for ok, _ in results]}, yet "
                + ", ".join(f"{n}: {short(before[n])} -> {short(after[n])} (expected "
                            f"{short(expected[n])})" for n in changed)
            )
        if atomic and not accepted:
            reason = results[0][1]
            if all(kind == "valid" for _, _, kind in items) and node != "trajectory_publisher":
                findings.append(f"{request}: a safe valid change rejected: {reason}")
        if not atomic:
            for (name, value, kind), (ok, reason) in zip(items, results):
                if kind == "valid" and not ok and node != "trajectory_publisher":
                    findings.append(f"{request}: safe valid {name}={short(value)} rejected: "
                                    f"{reason}")
        if restore:
            assert all(ok for ok, _ in fuzzer.set_values(node, restore, atomic=True)), restore
        if (k + 1) % CHECK_EVERY == 0:
            assert_alive(processes, diagnostics, since, f"after request {k}")

    assert_alive(processes, diagnostics, since, "after the last request")
    elapsed = time.monotonic() - started
    print(f"\nparameter fuzz: seed {SEED}, {REQUESTS} requests in {elapsed:.1f} s")
    for node in nodes:
        print(
            f"  /{node}: {counts[node, 'requests']} requests, {counts[node, 'accepted']} "
            f"accepted, {counts[node, 'rejected']} rejected, {counts[node, 'partly accepted']} "
            f"partly accepted (set_parameters), {counts[node, 'valid items']} valid items"
        )
    for node in DIAGNOSTICS:
        status = diagnostics.status(node)
        print(f"  {DIAGNOSTICS[node]}: level {status.get('level')!r}, samples "
              f"{status.get('samples')}, {status.get('message')!r}")
    for finding in known:
        print("  KNOWN (range-edge tolerance)", finding)
    for finding in findings:
        print("  FINDING", finding)
    assert not findings, f"{len(findings)} findings, the first: {findings[0]}"


# rclpy takes a double within a relative 1e-6 of a FloatingPointRange end (Node.PARAM_REL_TOL);
# ccc_common.ros_parameters re-checks every value against its table entry exactly
@pytest.mark.parametrize(
    "node, name, value",
    [
        ("ccc_controller", "kp_x", 1.0e12 * (1 + 5e-7)),
        ("ccc_controller", "ff_velocity_gain_y", 1.0e12 * (1 + 1e-6)),
        ("ccc_controller", "tracking_time_constant", 100.0 * (1 + 5e-7)),
        ("stage_driver", "position_min_x", -1.0 * (1 + 5e-7)),
        ("stage_driver", "ramp_rate", 1.0e6 * (1 + 5e-7)),
        ("stage_driver", "u_max_x", math.nextafter(10.0, math.inf)),
    ],
)
def test_values_just_past_a_range_end_are_rejected(suite, node, name, value):
    client, _, _ = suite
    fuzzer = Fuzzer(client, random.Random(SEED))
    before = fuzzer.get(node, [name])
    ok, reason = fuzzer.set_values(node, [(name, value)], atomic=True)[0]
    if ok:  # put it back before asserting: the module's other tests share the suite
        fuzzer.set_values(node, list(before.items()), atomic=True)
    assert not ok and reason, f"/{node} accepted {name}={value!r}, outside its range"
