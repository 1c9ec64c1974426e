# SPDX-License-Identifier: Apache-2.0
"""
Test and benchmark harness.

The real nodes as separate processes on a private ROS domain, and an in-process rclpy client that
talks to them the way the ``ros2`` CLI does (topics, parameter services).
"""

from __future__ import annotations

import os
from pathlib import Path
import subprocess
import sys
import threading
import time
from typing import Any, Callable, Mapping, Optional, Sequence

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped, Vector3Stamped

from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterType, ParameterValue
from rcl_interfaces.srv import (
    DescribeParameters,
    GetParameters,
    SetParameters,
    SetParametersAtomically,
)
import rclpy
from rclpy.node import Node

from ccc_bringup.launcher import NodeProcess, start_process, start_suite, stop_all
from ccc_bringup.ros_processes import free_domain
from ccc_common.qos import STREAM


def private_ros_env() -> dict[str, str]:
    """A ROS domain of our own (:func:`free_domain`), localhost only: nothing else joins it."""
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = free_domain()
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env["PYTHONUNBUFFERED"] = "1"
    return env


def parameter_value(value: Any) -> ParameterValue:
    """A Python value as the ParameterValue ``ros2 param set`` sends (types as YAML reads them)."""
    v = ParameterValue()
    if isinstance(value, bool):
        v.type, v.bool_value = ParameterType.PARAMETER_BOOL, value
    elif isinstance(value, int):
        v.type, v.integer_value = ParameterType.PARAMETER_INTEGER, value
    elif isinstance(value, float):
        v.type, v.double_value = ParameterType.PARAMETER_DOUBLE, value
    elif isinstance(value, str):
        v.type, v.string_value = ParameterType.PARAMETER_STRING, value
    else:
        raise TypeError(f"unsupported parameter value {value!r}")
    return v


def python_value(v: ParameterValue) -> Any:
    return {
        ParameterType.PARAMETER_BOOL: v.bool_value,
        ParameterType.PARAMETER_INTEGER: v.integer_value,
        ParameterType.PARAMETER_DOUBLE: v.double_value,
        ParameterType.PARAMETER_STRING: v.string_value,
        ParameterType.PARAMETER_NOT_SET: None,
    }.get(v.type)


IDEMPOTENT_RESEND_AFTER = 3.0  # s; a parameter service answers in ms, even on a loaded machine


class GraphClient:
    """An rclpy node in the test process, spun in a background thread."""

    def __init__(self, env: Mapping[str, str], name: str = "ccc_test_client") -> None:
        os.environ["ROS_DOMAIN_ID"] = env["ROS_DOMAIN_ID"]
        os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = env["ROS_AUTOMATIC_DISCOVERY_RANGE"]
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = Node(name, context=self.context)
        from rclpy.experimental import (
            EventsExecutor,
        )  # keeps up with 1 kHz streams; the default one does not

        self._executor = EventsExecutor(context=self.context)
        self._executor.add_node(self.node)
        self._lock = threading.Lock()
        self._clients: dict[tuple[Any, str], Any] = {}
        self._running = True
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        while self._running and self.context.ok():
            self._executor.spin_once(timeout_sec=0.05)

    def close(self) -> None:
        self._running = False
        self._thread.join(timeout=2.0)
        self._executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)

    # topics -------------------------------------------------------------------------------------
    def collect(self, msg_type: Any, topic: str, qos: Any) -> list:
        received: list = []
        self.node.create_subscription(msg_type, topic, received.append, qos)
        return received

    # parameter services (what `ros2 param get/set/describe` call) ------------------------------
    def call(
        self,
        srv_type: Any,
        service: str,
        request: Any,
        timeout: float = 10.0,
        resend_after: Optional[float] = None,
    ) -> Any:
        """
        One service call, its answer within ``timeout`` s.

        The client is kept for later calls: Fast DDS drops a service's answer when the server has
        not yet matched the client's response reader (it waits 100 ms for it, ros2/rmw_fastrtps
        #390), which a loaded machine can exceed. A fresh client per call meets that race every
        time; a kept one only once. ``resend_after``: for idempotent requests (parameters, state
        queries), send the request again after that many seconds without an answer.
        """
        key = (srv_type, service)
        with self._lock:
            client = self._clients.get(key)
            if client is None:
                client = self._clients[key] = self.node.create_client(srv_type, service)
        if not client.wait_for_service(timeout_sec=timeout):
            raise TimeoutError(f"service {service} not available after {timeout} s")
        start = sent = time.monotonic()
        futures = [client.call_async(request)]
        while not any(future.done() for future in futures):
            now = time.monotonic()
            if now > start + timeout:
                raise TimeoutError(f"no answer from {service} in {timeout} s")
            if resend_after is not None and now > sent + resend_after:
                futures.append(client.call_async(request))  # the first answer that comes wins
                sent = now
            time.sleep(0.01)
        return next(future for future in futures if future.done()).result()

    def call_idempotent(self, srv_type: Any, service: str, request: Any) -> Any:
        """:meth:`call` for a request that may safely be sent twice (a parameter set, a query)."""
        return self.call(srv_type, service, request, resend_after=IDEMPOTENT_RESEND_AFTER)

    # ``node``: a node name in the root namespace (``ccc_controller``) or fully qualified
    # (``/stage2/ccc_controller``), as ``ros2 param`` takes it
    def set_parameters(self, node: str, values: Mapping[str, Any]) -> list:
        request = SetParameters.Request(
            parameters=[ParameterMsg(name=k, value=parameter_value(v)) for k, v in values.items()]
        )
        service = f"{node_path(node)}/set_parameters"
        return list(self.call_idempotent(SetParameters, service, request).results)

    def set_parameters_atomically(self, node: str, values: Mapping[str, Any]) -> Any:
        request = SetParametersAtomically.Request(
            parameters=[ParameterMsg(name=k, value=parameter_value(v)) for k, v in values.items()]
        )
        service = f"{node_path(node)}/set_parameters_atomically"
        return self.call_idempotent(SetParametersAtomically, service, request).result

    def get_parameters(self, node: str, names: Sequence[str]) -> dict[str, Any]:
        response = self.call_idempotent(
            GetParameters,
            f"{node_path(node)}/get_parameters",
            GetParameters.Request(names=list(names)),
        )
        return {name: python_value(v) for name, v in zip(names, response.values)}

    def describe_parameters(self, node: str, names: Sequence[str]) -> list:
        return list(
            self.call_idempotent(
                DescribeParameters,
                f"{node_path(node)}/describe_parameters",
                DescribeParameters.Request(names=list(names)),
            ).descriptors
        )


class DriverResponder:
    """A stand-in controller: answers every sample with ``self.command`` while ``answering``."""

    def __init__(self, client: GraphClient) -> None:
        self.command = (1.0, 1.0)
        self.answering = True
        self.frame_id: Optional[str] = None  # None: the sample's own frame (the driver's)
        self.lock = threading.Lock()
        self.pub = client.node.create_publisher(Vector3Stamped, "/stage/command", STREAM)
        client.node.create_subscription(PointStamped, "/stage/position", self._on_position, STREAM)
        self.diagnostics: list[dict] = []
        client.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diagnostics, 10)

    def _on_position(self, msg: PointStamped) -> None:
        if self.answering:
            out = Vector3Stamped()
            out.header.stamp = msg.header.stamp
            out.header.frame_id = self.frame_id or msg.header.frame_id
            out.vector.x, out.vector.y = self.command
            self.pub.publish(out)

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            if status.name == "/stage_driver: stage":  # the node's fully qualified name
                values = {kv.key: kv.value for kv in status.values}
                self.diagnostics.append(dict(values, level=status.level, message=status.message))

    def latest(self) -> dict:
        return self.diagnostics[-1] if self.diagnostics else {}

    def wait_for(self, predicate, timeout: float, what: str) -> dict:
        start = len(self.diagnostics)
        try:
            wait_until(lambda: any(predicate(d) for d in self.diagnostics[start:]), timeout, what)
        except TimeoutError as error:
            seen = [
                {key: d.get(key) for key in ("state", "fault", "output_x", "output_y", "message")}
                for d in self.diagnostics[start:][-3:]
            ]
            raise TimeoutError(f"{error}; the driver's last reports: {seen}") from None
        return next(d for d in self.diagnostics[start:] if predicate(d))


def driver_output(d: dict) -> tuple[float, float]:
    return float(d["output_x"]), float(d["output_y"])


def diagnostic_status(arrays: Sequence[Any], name: str) -> dict[str, Any]:
    """
    Return the newest status ``name`` (``/stage_driver: stage``) of collected DiagnosticArrays.

    Its key/values, plus ``level`` and ``message``; {} when none has come yet.
    """
    for array in reversed(list(arrays)):
        for status in array.status:
            if status.name == name:
                values = {kv.key: kv.value for kv in status.values}
                return dict(values, level=status.level, message=status.message)
    return {}


def node_path(node: str) -> str:
    """
    Return the fully qualified name a node's parameter services hang under.

    ``ccc_controller`` -> ``/ccc_controller``; ``/stage2/ccc_controller`` and
    ``stage2/ccc_controller`` -> ``/stage2/ccc_controller`` (as ``ros2 param`` takes either).
    """
    return "/" + node.strip().strip("/")


def wait_until(
    condition: Callable[[], bool], timeout: float, what: str, poll: float = 0.02
) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            raise TimeoutError(f"timed out after {timeout} s waiting for {what}")
        time.sleep(poll)


__all__ = [
    "diagnostic_status",
    "DriverResponder",
    "driver_output",
    "GraphClient",
    "NodeProcess",
    "node_path",
    "private_ros_env",
    "start_process",
    "start_suite",
    "stop_all",
    "wait_until",
]


def fifo_prefix(priority: int = 20) -> list[str]:
    """
    ``chrt -f PRIORITY`` where the OS grants SCHED_FIFO, else nothing (every thread inherits it).

    For the fake card's server on wall time (:func:`start_fake_daq`): its clock stands for a
    card's hardware, which load on this machine's cores must not move.
    """
    prefix = ["chrt", "-f", str(priority)]
    try:
        granted = subprocess.run([*prefix, "true"], capture_output=True).returncode == 0
    except OSError:  # no chrt
        granted = False
    return prefix if granted else []


def start_fake_daq(
    writes: Path, *options: str, prefix: Sequence[str] = ()
) -> tuple[subprocess.Popen, str]:
    """
    The fake NI gRPC Device Server (seed 0, AO writes recorded to ``writes``): (process, address).

    ``options``: the server's own (``--clock wall``, ``--call-latency``, ``--kill-after``, ...);
    ``prefix``: a command to run it under (``chrt -f 20``).
    """
    server = subprocess.Popen(
        [*prefix, sys.executable, "-m", "ccc_stage_driver.daqmx_fake_server", "--port", "0",
         "--seed", "0", "--record-writes", str(writes), *options],
        stdout=subprocess.PIPE,
        text=True,
    )
    address = server.stdout.readline().strip()
    assert ":" in address, f"the fake server printed {address!r} instead of its address"
    return server, address
