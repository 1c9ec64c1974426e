# SPDX-License-Identifier: Apache-2.0
"""
Every ``ros2 ...`` line of the README, run as typed with the real ros2 command line.

The lines are read from README.md (the "On a full ROS 2 Jazzy install" and "On a real stage"
blocks, and the ``path_file`` line of "Any contour"): :data:`TESTED` lists them, and
:func:`test_every_ros2_line_of_the_readme_is_tested` fails when the README shows one this file
does not run. ``source /opt/ros/jazzy/setup.bash`` is the venv's set-up here and ``colcon build``
runs once per session (``ros2_workspace`` in conftest.py); each test has its own ROS domain and
stops its ros2 daemon at the end. What a line says it does is checked with numbers: contour
errors against the offline run, the command at a gain change, parameter values, lifecycle states.
"""

from __future__ import annotations

import json
from pathlib import Path
import re
import subprocess

from geometry_msgs.msg import PointStamped, Vector3Stamped
import numpy as np
import pytest
from rosgraph_msgs.msg import Clock as ClockMsg
from std_msgs.msg import String
import yaml

from ccc_bringup.cli_testing import launch_problems, released_output
from ccc_bringup.testing import driver_output, DriverResponder, GraphClient, wait_until
from ccc_common.qos import LATCHED, RECORD, STREAM
from ccc_paths.presets import build_preset, PresetParams
from ccc_tools import offline_experiment as experiment

pytestmark = pytest.mark.ros
REPO = Path(__file__).resolve().parents[4]
README = REPO / "README.md"
RATE = 1000.0
NM = 1e9
LAUNCH = "ros2 launch ccc_bringup ccc_suite.launch.py"
SUITE_NODES = ("/ccc_controller", "/stage_driver", "/trajectory_publisher")
SAFE_OUTPUT = (0.0, 0.0)  # V: safe_value_x/_y of config/stage_driver.yaml

# ---- the README's lines ----------------------------------------------------------------------

BAG_RECORD = (
    "ros2 bag record -s mcap -o run1 /ccc/path /ccc/path_description /ccc/reference "
    "/ccc/setpoint /stage/position /stage/true_position /stage/command /ccc/tracking_error "
    "/ccc/contour_error /ccc/controller_config /diagnostics /clock"
)
DRIVER_ON_THE_CARD = (
    "ros2 run ccc_stage_driver stage_driver --ros-args --params-file pcie6363.yaml "
    "-p initial_state:=inactive"
)
#: Every ros2 line of the README, as typed (comments cut, continuation lines joined).
TESTED = (
    LAUNCH,
    f"{LAUNCH} lockstep:=true",
    f"{LAUNCH} composition:=true",
    f"{LAUNCH} lockstep:=true record:=run1",
    "ros2 run ccc_bringup ccc_container --lockstep --record run2",
    "ros2 param set /ccc_controller kp_x 5000.0",
    "ros2 param set /ccc_controller cross_coupling false",
    "ros2 param describe /ccc_controller kci_x",
    "ros2 service call /trajectory_publisher/start std_srvs/srv/Trigger",
    BAG_RECORD,
    "ros2 run ccc_tools ccc_report run1 --out report/",
    "ros2 run ccc_controller ccc_controller --ros-args --params-file "
    "src/ccc_controller/config/controller.yaml",
    DRIVER_ON_THE_CARD,
    "ros2 lifecycle get /stage_driver",
    "ros2 lifecycle set /stage_driver activate",
    "ros2 service call /stage_driver/stop std_srvs/srv/Trigger",
    "ros2 service call /stage_driver/reset std_srvs/srv/Trigger",
    "ros2 lifecycle set /stage_driver deactivate",
    "ros2 lifecycle set /stage_driver cleanup",
    f"{LAUNCH} driver_state:=inactive",
    "ros2 run ccc_paths trajectory_publisher --ros-args -p "
    "path_file:=$PWD/examples/circle_arcs.ngc",
)


def section(title: str) -> str:
    text = README.read_text(encoding="utf-8")
    start = text.index(f"\n## {title}")
    end = text.find("\n## ", start + 1)
    return text[start:end if end > 0 else None]


def command_of(line: str) -> str:
    """The command without its trailing comment (a '#' after two spaces)."""
    return re.split(r"\s{2,}#", line, maxsplit=1)[0].strip()


def bash_commands(block: str) -> list[str]:
    """The commands of a ```bash block: comments cut, continuation lines joined."""
    commands, pending = [], ""
    for raw in block.splitlines():
        line = command_of(raw)
        if not line:
            continue
        if line.endswith("\\"):
            pending += line[:-1].strip() + " "
            continue
        commands.append(pending + line)
        pending = ""
    return commands


def readme_ros2_lines() -> list[str]:
    """The README's ros2 lines of the three places this file covers."""
    lines = []
    for title in ("On a full ROS 2 Jazzy install", "On a real stage"):
        for block in re.findall(r"```bash\n(.*?)```", section(title), re.S):
            lines += [c for c in bash_commands(block) if c.startswith("ros2 ")]
    prose = re.sub(r"```.*?```", "", section("Any contour"), flags=re.S)
    for span in re.findall(r"`([^`]+)`", prose):
        span = " ".join(span.split())
        if span.startswith("ros2 "):
            lines.append(span)
    return lines


def readme(line: str) -> str:
    """``line`` as the README has it (a test runs only lines it shows)."""
    assert line in readme_ros2_lines(), f"the README no longer shows {line!r}"
    return line


def test_every_ros2_line_of_the_readme_is_tested():
    shown = readme_ros2_lines()
    assert shown, "no ros2 lines found in the README"
    untested = [line for line in shown if line not in TESTED]
    assert not untested, f"README ros2 lines no test here runs: {untested}"
    gone = [line for line in TESTED if line not in shown]
    assert not gone, f"tested lines the README no longer shows: {gone}"


# ---- helpers -----------------------------------------------------------------------------------


@pytest.fixture
def graph(cli):
    """An rclpy client in the CLI's domain: watches topics the way ``ros2 topic echo`` would."""
    client = GraphClient(cli.env)
    yield client
    client.close()


def stamp_ns(msg) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def clock_ns(clocks: list) -> int:
    return clocks[-1].clock.sec * 1_000_000_000 + clocks[-1].clock.nanosec if clocks else 0


def wait_for_stage_time(clocks: list, seconds: float, *started, timeout: float = 180.0) -> None:
    """Until a lockstep driver's /clock has reached ``seconds`` of stage time."""

    def reached() -> bool:
        for command in started:  # a launch that failed says why at once
            assert command.popen.poll() is None, f"{command.line!r} ended:\n{command.text()}"
        return clock_ns(clocks) >= seconds * 1e9

    wait_until(reached, timeout, f"/clock at {seconds} s")


def report_row(output: str, label: str) -> tuple[float, float]:
    """(max, RMS) contour error in nm of one run in ``ccc_report``'s table."""
    for line in output.splitlines():
        fields = line.split()
        if fields and line.startswith(label):
            return float(fields[-5]), float(fields[-4])
    raise AssertionError(f"no row for {label!r} in:\n{output}")


def offline_line_circle(cli) -> dict:
    """``python -m ccc_tools.offline_experiment --json``: the paper's first path, PI + CCC."""
    output = cli.run("python -m ccc_tools.offline_experiment --json")
    rows = json.loads(output[output.index("["):])
    return next(r for r in rows if (r["preset"], r["controller"]) == ("line_circle", "pi+ccc"))


def assert_scores_offline(cli, output: str, label: str) -> None:
    """``ccc_report``'s row equals the offline run to 0.01 nm (the table rounds to 0.01)."""
    offline = offline_line_circle(cli)
    measured = report_row(output, label)
    expected = (offline["max_contour_error_nm"], offline["rms_contour_error_nm"])
    for got, want in zip(measured, expected):
        assert abs(got - want) <= 0.01, f"report {measured} nm, offline {expected} nm"


def bag_samples(bag: Path) -> set:
    """The sample indices of the /stage/position messages in a bag."""
    from rosbags.highlevel import AnyReader

    with AnyReader([bag]) as reader:
        connections = [c for c in reader.connections if c.topic == "/stage/position"]
        return {
            round(stamp_ns(reader.deserialize(raw, c.msgtype)) * RATE / 1e9)
            for c, _, raw in reader.messages(connections=connections)
        }


def parameter_value(output: str):
    """The value ``ros2 param get`` printed (``Double value is: 5000.0`` -> 5000.0)."""
    match = re.search(r"(\w+) value is: (.*)", output)
    assert match, output
    kind, text = match.groups()
    return {"Double": float, "Integer": int, "Boolean": lambda t: t == "True"}.get(
        kind, str
    )(text.strip())


# ---- ros2 launch --------------------------------------------------------------------------------


def test_lockstep_launch_records_a_bag_ccc_report_scores_as_the_offline_run(cli, graph):
    clocks = graph.collect(ClockMsg, "/clock", STREAM)
    path = build_preset("line_circle", PresetParams())
    launch = cli.start(readme(f"{LAUNCH} lockstep:=true record:=run1"))
    wait_for_stage_time(clocks, path.duration + 0.1, launch)
    assert launch.interrupt() == 0, launch.text()
    assert not launch_problems(launch.text(), ("bag_recorder", "stage_driver", "ccc_controller"))
    assert (cli.workspace.ccc_ws / "run1" / "metadata.yaml").is_file(), launch.text()
    n = experiment.sample_count(path, RATE)
    recorded = bag_samples(cli.workspace.ccc_ws / "run1")
    missing = sorted(set(range(n)) - recorded)
    assert not missing, f"the bag misses {len(missing)} samples, from {missing[:5]}"
    output = cli.run(readme("ros2 run ccc_tools ccc_report run1 --out report/"))
    assert (cli.workspace.ccc_ws / "report" / "report.md").is_file(), output
    assert_scores_offline(cli, output, "line_circle")


def test_lockstep_launch_tracks_sample_for_sample_as_the_offline_run(cli, graph):
    """
    ``lockstep:=true`` as typed: every sample equals the offline core's to 0.01 nm.

    Every sample this test's subscriber received (it may match after the first few, and miss a
    few on a loaded machine: the driver keeps a finite history for a slow reader; the recorder's
    bag is checked whole above).
    """
    positions = graph.collect(PointStamped, "/stage/position", RECORD)
    path = build_preset("line_circle", PresetParams())
    n = experiment.sample_count(path, RATE)
    launch = cli.start(readme(f"{LAUNCH} lockstep:=true"))
    wait_until(lambda: len(positions) >= n, 180.0, f"{n} samples on /stage/position")
    assert launch.interrupt() == 0, launch.text()
    by_k = {}
    for msg in positions:  # a retransmitted sample appears twice: identical
        xy = (msg.point.x, msg.point.y)
        assert by_k.setdefault(round(stamp_ns(msg) * RATE / 1e9), xy) == xy
    # from the first after this test's subscription matched: lockstep starts once the suite's
    # own subscribers have, and a loaded machine may take a discovery period (3 s) more for this
    # one (measured on a fresh clone: from sample 5147 of 9001); the circle is the last 4000
    received = [k for k in sorted(by_k) if k < n]
    assert len(received) >= 3000 and len(received) >= 0.99 * (n - received[0]), (
        f"received {len(received)} of {n} samples, from sample {received[0]}"
    )
    measured = np.array([by_k[k] for k in received])
    offline = experiment.run("line_circle", "pi+ccc", RATE, seed=0)
    worst_nm = np.max(np.abs(measured - offline.measured[received])) * NM
    assert worst_nm < 0.01, f"lockstep launch differs from the offline run by {worst_nm:.4f} nm"


def by_sample(messages: list) -> dict:
    """Stamped vectors by sample index (x, y): a retransmitted sample's answer is identical."""
    return {round(stamp_ns(m) * RATE / 1e9): (m.vector.x, m.vector.y) for m in messages}


def test_kp_x_set_takes_effect_at_the_next_sample_bumplessly(cli, graph):
    """
    ``ros2 param set /ccc_controller kp_x 5000.0`` in a lockstep launch.

    Up to the configuration's stamp (the last sample answered before the set) the commands equal
    the offline core's run without the set (the lockstep launch is deterministic). After it the
    new gain acts on the change of error only (law.set_gains): sample k's x command differs by
    ``dkp (e_k - e_k0)``, k0 the stamp's sample, y not at all. The first command that differs is
    the first after k0 whose x error moved (the 16-bit sensor reads an axis at rest the same
    for a few samples).
    """
    commands = graph.collect(Vector3Stamped, "/stage/command", RECORD)
    errors = graph.collect(Vector3Stamped, "/ccc/tracking_error", RECORD)
    configs = graph.collect(String, "/ccc/controller_config", LATCHED)
    cli.run("ros2 daemon start")  # up before the nodes: it knows them as soon as they are there
    offline = experiment.run("line_circle", "pi+ccc", RATE, seed=0)
    for attempt in range(3):
        launch = cli.start(readme(f"{LAUNCH} lockstep:=true"))
        cli.wait_for_nodes(SUITE_NODES)
        # lockstep starts once the suite's subscribers matched; this test's may take a discovery
        # period (3 s) more, and the set must come after they see the run
        wait_until(lambda: commands and errors, 120.0, "this test's subscriptions to match")
        output = cli.run(readme("ros2 param set /ccc_controller kp_x 5000.0"))
        assert "Set parameter successful" in output, output
        assert parameter_value(cli.run("ros2 param get /ccc_controller kp_x")) == 5000.0
        new = [json.loads(c.data) for c in configs if json.loads(c.data)["kp_x"] == 5000.0]
        assert new, "no /ccc/controller_config with kp_x 5000.0"
        k0 = round(new[0]["stamp_ns"] * RATE / 1e9)
        until_k = k0 + 200  # the x error moves within a few samples (298 of 9000 do not)
        if until_k < len(offline.command):
            break
        # the lockstep run (9 s of stage time in about 3 s) was nearly over before this test's
        # subscriptions matched: nothing after the set to compare; run it again
        assert launch.interrupt() == 0, launch.text()
        for collected in (commands, errors, configs):
            collected.clear()
    else:
        raise AssertionError(f"3 launches ended before the set could act (last at sample {k0})")
    wait_until(lambda: round(stamp_ns(commands[-1]) * RATE / 1e9) > until_k, 120.0, "samples")
    assert launch.interrupt() == 0, launch.text()
    tuned, tuned_errors = by_sample(list(commands)), by_sample(list(errors))
    span = range(min(tuned), until_k)
    assert k0 - 100 in span, f"commands seen from sample {span.start} only, the set at {k0}"
    ks = [k for k in span if k in tuned]
    assert len(ks) >= 0.99 * len(span), f"{len(ks)} samples of {len(span)}"
    differs = [k for k in ks if np.max(np.abs(np.subtract(tuned[k], offline.command[k]))) > 1e-9]
    assert differs and differs[0] > k0, (
        f"the commands differ from the run without the set from sample {differs[:1]}; the "
        f"configuration applies after sample {k0}"
    )
    k = differs[0]
    assert all(j in tuned_errors for j in range(k0, k + 1)), f"errors {k0}..{k} not all seen"
    moved = [j for j in range(k0 + 1, k + 1) if tuned_errors[j][0] != tuned_errors[k0][0]]
    assert moved and moved[0] == k, (
        f"first changed command at sample {k}, the x error first moved at {moved[:1]} after the "
        f"set (sample {k0})"
    )
    step = np.subtract(tuned[k], offline.command[k])
    expected_x = 5000.0 * (tuned_errors[k][0] - tuned_errors[k0][0])
    assert abs(step[0] - expected_x) < 1e-9 and abs(step[1]) < 1e-12, (
        f"command changed by {step} V at the switch, bumpless transfer leaves ({expected_x}, 0)"
    )


def test_two_suites_side_by_side_each_track_their_own_path(cli, graph):
    """
    ``namespace:=stage2`` beside a root suite, both lockstep: each bag scores as the offline run.

    The second suite is composed (its recorder in the container too), the first one is not.
    """
    clocks = graph.collect(ClockMsg, "/clock", STREAM)
    clocks2 = graph.collect(ClockMsg, "/stage2/clock", STREAM)
    path = build_preset("line_circle", PresetParams())
    root = cli.start(f"{LAUNCH} lockstep:=true record:=root_bag")
    other = cli.start(
        f"{LAUNCH} lockstep:=true namespace:=stage2 composition:=true record:=stage2_bag"
    )
    wait_for_stage_time(clocks, path.duration + 0.1, root, other)
    wait_for_stage_time(clocks2, path.duration + 0.1, root, other)
    started = {root: ("bag_recorder", "stage_driver"), other: ("ccc_container",)}
    for launch, processes in started.items():
        assert launch.interrupt() == 0, launch.text()
        assert not launch_problems(launch.text(), processes), launch.text()
    output = cli.run("ros2 run ccc_tools ccc_report root_bag stage2_bag --out report2/")
    rows = [line for line in output.splitlines() if line.startswith("line_circle")]
    assert len(rows) == 2, output
    for row in rows:
        assert_scores_offline(cli, row, "line_circle")


def test_composed_launch_keeps_names_and_parameters(cli):
    launch = cli.start(readme(f"{LAUNCH} composition:=true"))
    cli.wait_for_nodes(SUITE_NODES)
    output = cli.run("ros2 param set /ccc_controller kp_x 5000.0")
    assert "Set parameter successful" in output, output
    assert parameter_value(cli.run("ros2 param get /ccc_controller kp_x")) == 5000.0
    assert launch.interrupt() == 0
    assert not launch_problems(launch.text(), ("ccc_container",)), launch.text()
    assert launch.text().count("process started with pid") == 1, launch.text()


def test_realtime_launch_tracks_and_the_path_restarts_over_its_service(cli, graph):
    """
    ``ros2 launch`` (real time), then ``start_mode: service`` and the ``~/start`` call.

    Counts, not timing: samples flow, the controller answers; the call (re)publishes the path.
    """
    positions = graph.collect(PointStamped, "/stage/position", STREAM)
    commands = graph.collect(Vector3Stamped, "/stage/command", STREAM)
    paths = graph.collect(String, "/ccc/path_description", LATCHED)
    launch = cli.start(readme(LAUNCH))
    cli.wait_for_nodes(SUITE_NODES)
    # best effort, depth 1 (latest sample only): a loaded machine may drop some for this reader
    wait_until(lambda: min(len(commands), len(positions)) > 500, 60.0, "500 samples and commands")
    output = cli.run("ros2 param set /trajectory_publisher start_mode service")
    assert "Set parameter successful" in output, output
    before = len(paths)
    output = cli.run(readme("ros2 service call /trajectory_publisher/start std_srvs/srv/Trigger"))
    assert "success=True" in output and "line_circle: 9001 samples" in output, output
    wait_until(lambda: len(paths) > before, 10.0, "the path published again")
    assert launch.text().count("published path line_circle") == 2, launch.text()
    assert launch.interrupt() == 0
    assert not launch_problems(launch.text(), ("stage_driver", "ccc_controller"))


def test_driver_state_inactive_launch_waits_for_activate(cli, graph):
    positions = graph.collect(PointStamped, "/stage/position", STREAM)
    launch = cli.start(readme(f"{LAUNCH} driver_state:=inactive"))
    cli.wait_for_nodes(SUITE_NODES)
    assert "inactive [2]" in cli.run(readme("ros2 lifecycle get /stage_driver"))
    assert not positions, "an inactive driver published samples"
    refused = cli.fails("ros2 lifecycle set /stage_driver configure")
    assert "Unknown transition requested" in refused, refused
    output = cli.run(readme("ros2 lifecycle set /stage_driver activate"))
    assert "Transitioning successful" in output, output
    assert "active [3]" in cli.run("ros2 lifecycle get /stage_driver")
    wait_until(lambda: len(positions) > 200, 30.0, "samples after activate")
    assert launch.interrupt() == 0
    assert not launch_problems(launch.text(), ("stage_driver",)), launch.text()


# ---- ros2 run ----------------------------------------------------------------------------------


def test_ccc_container_by_hand_records_a_bag_that_scores_as_the_offline_run(cli, graph):
    clocks = graph.collect(ClockMsg, "/clock", STREAM)
    path = build_preset("line_circle", PresetParams())
    run = cli.start(readme("ros2 run ccc_bringup ccc_container --lockstep --record run2"))
    wait_for_stage_time(clocks, path.duration + 0.1, run)
    assert run.interrupt(group=True) == 0, run.text()
    assert "Traceback" not in run.text() and "FATAL" not in run.text(), run.text()
    output = cli.run("ros2 run ccc_tools ccc_report run2 --out report2/")
    assert_scores_offline(cli, output, "line_circle")


#: every shipped parameter file and the node that takes it
PARAMETER_FILES = (
    ("ccc_controller", "ccc_controller", "src/ccc_controller/config/controller.yaml"),
    ("ccc_controller", "ccc_controller", "src/ccc_commission/config/designed_controller.yaml"),
    ("ccc_paths", "trajectory_publisher", "src/ccc_paths/config/trajectory_publisher.yaml"),
    ("ccc_stage_driver", "stage_driver", "src/ccc_stage_driver/config/stage_driver.yaml"),
)


def dumped(output: str, node: str) -> dict:
    return yaml.safe_load(output)[f"/{node}"]["ros__parameters"]


@pytest.mark.parametrize("package, node, file", PARAMETER_FILES, ids=lambda v: Path(v).name)
def test_each_shipped_parameter_file_starts_its_node_with_its_values(cli, package, node, file):
    line = f"ros2 run {package} {node} --ros-args --params-file {file}"
    run = cli.start(readme(line) if line in TESTED else line)
    cli.wait_for_nodes([f"/{node}"])
    values = dumped(cli.run(f"ros2 param dump /{node}"), node)
    shipped = yaml.safe_load((cli.workspace.ccc_ws / file).read_text())[node]["ros__parameters"]
    for name, value in shipped.items():
        got = values[name]
        if isinstance(value, float) or (
            isinstance(value, list) and value and isinstance(value[0], float)
        ):
            same = np.allclose(got, value, rtol=1e-12, atol=0)
        elif value == []:
            # rcl cannot type an empty list: the node's dynamically typed array is then unset
            same = got in (None, [])
        else:
            same = got == value
        assert same, f"{name}: the node has {got!r}, {file} says {value!r}"
    assert run.interrupt(group=True) == 0, run.text()
    assert "Traceback" not in run.text(), run.text()


def test_ros2_param_on_the_controller(cli):
    """get/set/describe/dump/load, and refusals seen in the output (the CLI exits 0 either way)."""
    run = cli.start(
        readme(
            "ros2 run ccc_controller ccc_controller --ros-args --params-file "
            "src/ccc_controller/config/controller.yaml"
        )
    )
    cli.wait_for_nodes(["/ccc_controller"])
    described = cli.run(readme("ros2 param describe /ccc_controller kci_x"))
    assert "Type: double" in described and "x (V/(m s))" in described, described
    assert "Min value: 0.0" in described and "Max value: " in described, described

    output = cli.run(readme("ros2 param set /ccc_controller cross_coupling false"))
    assert "Set parameter successful" in output, output
    assert parameter_value(cli.run("ros2 param get /ccc_controller cross_coupling")) is False

    # refused: wrong types as YAML reads them (docs/interfaces.md), a value out of its range
    wrong_type = "Wrong parameter type"
    for value, reason in (("5000", wrong_type), ("1e12", wrong_type), ("-1.0", "kp_x"),
                          ("1.0e+12", "kp_x")):
        output = cli.run(f"ros2 param set /ccc_controller kp_x {value}")
        assert "Setting parameter failed: " in output and reason in output, f"{value}: {output}"
        assert parameter_value(cli.run("ros2 param get /ccc_controller kp_x")) == 0.0

    dump = cli.workspace.ccc_ws / "controller_dump.yaml"
    dump.write_text(cli.run("ros2 param dump /ccc_controller"))
    values = dumped(dump.read_text(), "ccc_controller")
    assert values["cross_coupling"] is False and values["kp_x"] == 0.0
    # a dumped file loads back: every writable parameter set, each read-only one refused
    described = cli.run("ros2 param describe /ccc_controller " + " ".join(sorted(values)))
    read_only = {
        block.split()[0]
        for block in described.split("Parameter name: ")[1:]
        if "Read only: true" in block
    }
    assert read_only, described
    document = yaml.safe_load(dump.read_text())
    document["/ccc_controller"]["ros__parameters"]["kp_x"] = 2500.0
    dump.write_text(yaml.safe_dump(document))
    output = cli.run(f"ros2 param load /ccc_controller {dump}")
    refused = set(re.findall(r"Set parameter (\w+) failed", output))
    # rclpy's parameter_dict_from_yaml_file re-reads every value as YAML from str(value), so
    # a double that Python prints with an exponent and no point (1e-06) reaches the node as
    # the string '1e-06', refused for its type (docs/interfaces.md): upstream, not the node's
    mistyped = {
        name for name, value in values.items()
        if isinstance(value, float) and isinstance(yaml.safe_load(str(value)), str)
    }
    for name in mistyped - read_only:
        assert (
            f"Set parameter {name} failed: Wrong parameter type, expected 'Type.DOUBLE' got "
            "'Type.STRING'" in output
        ), output
    assert refused == read_only | mistyped, output
    assert output.count("Set parameter ") == len(values), output  # one line per parameter
    assert parameter_value(cli.run("ros2 param get /ccc_controller kp_x")) == 2500.0
    assert values == {
        **dumped(cli.run("ros2 param dump /ccc_controller"), "ccc_controller"),
        "kp_x": 0.0,
    }
    assert run.interrupt(group=True) == 0, run.text()


CONSOLE_SCRIPTS = (
    ("ccc_tools", "ccc_report"),
    ("ccc_tools", "ccc_experiment"),
    ("ccc_tools", "ccc_tuning"),
    ("ccc_tools", "ccc_reindex"),
    ("ccc_commission", "ccc_identify"),
    ("ccc_commission", "ccc_design"),
    ("ccc_bringup", "ccc_bringup"),
    ("ccc_bringup", "ccc_container"),
    ("ccc_bringup", "ccc_demo"),
)


def test_every_console_script_the_readme_names_runs_with_ros2_run(cli):
    readme_text = README.read_text(encoding="utf-8")
    for package, script in CONSOLE_SCRIPTS:
        assert f"`{script}`" in readme_text, script
        output = cli.run(f"ros2 run {package} {script} --help")
        assert "usage:" in output, f"ros2 run {package} {script} --help:\n{output}"
    recorder = cli.start("ros2 run ccc_tools bag_recorder --ros-args -p output:=recorded")
    recorder.wait_for(r"recording to ")
    assert recorder.interrupt(group=True) == 0, recorder.text()
    assert (cli.workspace.ccc_ws / "recorded" / "metadata.yaml").is_file(), recorder.text()
    listed = cli.run("ros2 pkg executables")
    for package, script in (*CONSOLE_SCRIPTS, ("ccc_tools", "bag_recorder")):
        assert f"{package} {script}" in listed, listed


def test_a_program_runs_through_the_trajectory_publisher_from_the_repository_root(cli, graph):
    paths = graph.collect(String, "/ccc/path_description", LATCHED)
    line = readme(
        "ros2 run ccc_paths trajectory_publisher --ros-args -p "
        "path_file:=$PWD/examples/circle_arcs.ngc"
    )
    run = cli.start(line, cwd=cli.workspace.root)
    run.wait_for(r"published path circle_arcs\.ngc: \d+ samples")
    wait_until(lambda: paths, 10.0, "/ccc/path_description")
    assert json.loads(paths[-1].data)["preset"] == "circle_arcs.ngc"
    assert run.interrupt(group=True) == 0, run.text()


def test_a_csv_in_metres_runs_with_path_scale_one(cli, graph):
    """SI programs: ``path_scale:=1.0``, the stage range check being what limits a placement."""
    paths = graph.collect(String, "/ccc/path_description", LATCHED)
    program = cli.workspace.root / "square_m.csv"
    program.write_text("x,y\n0,0\n2.0e-6,0\n2.0e-6,2.0e-6\n0,2.0e-6\n0,0\n")
    run = cli.start(
        f"ros2 run ccc_paths trajectory_publisher --ros-args -p path_file:={program} "
        "-p path_scale:=1.0"
    )
    run.wait_for(r"published path square_m\.csv: \d+ samples")
    wait_until(lambda: paths, 10.0, "/ccc/path_description")
    corners = [s["end"] for s in json.loads(paths[-1].data)["segments"] if s["label"] == "contour"]
    np.testing.assert_allclose(
        corners, [[27e-6, 25e-6], [27e-6, 27e-6], [25e-6, 27e-6], [25e-6, 25e-6]], atol=1e-15
    )
    assert run.interrupt(group=True) == 0, run.text()


def test_ros2_bag_record_line_records_what_ccc_report_scores(cli):
    line = readme(BAG_RECORD)
    has_bag = subprocess.run(
        ["bash", "-c", f"{cli.workspace.setup} && ros2 bag --help"],
        env=cli.env,
        capture_output=True,
    ).returncode == 0
    if not has_bag:
        pytest.skip("`ros2 bag` is not installed (rosbag2 is not on PyPI); the project's recorder "
                    "(record:=DIR) is tested instead")
    launch = cli.start(f"{LAUNCH} lockstep:=true")
    cli.wait_for_nodes(SUITE_NODES)
    record = cli.start(line)
    record.wait_for(r"Subscribed to topic '/stage/position'", timeout=60.0)
    launch.wait_for(r"published path", timeout=60.0)
    assert record.interrupt(group=True) == 0, record.text()
    assert launch.interrupt() == 0
    output = cli.run(readme("ros2 run ccc_tools ccc_report run1 --out report/"))
    assert re.search(r"line_circle\S*\s+\d+", output), output


# ---- on a real stage: the nidaqmx backend on the fake NI gRPC device server --------------------


def pcie6363_file(address: str) -> str:
    """The README's pcie6363.yaml, pointed at the fake server instead of a card."""
    block = re.search(r"```yaml\n(.*?)```", section("On a real stage"), re.S).group(1)
    text, count = re.subn(r'daq_grpc_address: ""', f'daq_grpc_address: "{address}"', block)
    assert count == 1, block
    return text


def test_the_real_stage_lines_on_the_fake_card(cli, graph):
    """
    The block as typed, the card being the fake NI gRPC device server.

    A stand-in controller commands 1 V: ``~/stop`` ramps the output to the safe value and
    latches, ``~/reset`` lets it follow again; cleanup releases the card at the safe value.
    """
    responder = DriverResponder(graph)
    server = cli.start("python -m ccc_stage_driver.daqmx_fake_server --port 0")
    server.wait_for(r"127\.0\.0\.1:\d+")
    address = re.search(r"127\.0\.0\.1:\d+", server.text()).group(0)
    (cli.workspace.ccc_ws / "pcie6363.yaml").write_text(pcie6363_file(address))
    driver = cli.start(readme(DRIVER_ON_THE_CARD))
    cli.wait_for_nodes(["/stage_driver"])
    get = readme("ros2 lifecycle get /stage_driver")
    assert "inactive [2]" in cli.run(get)
    listed = cli.run("ros2 lifecycle list /stage_driver")
    assert "activate [3]" in listed and "cleanup [2]" in listed, listed
    refused = cli.fails("ros2 lifecycle set /stage_driver configure")
    assert "Unknown transition requested" in refused, refused
    assert "inactive [2]" in cli.run(get)

    out = cli.run(readme("ros2 lifecycle set /stage_driver activate"))
    assert "Transitioning successful" in out, out
    assert "active [3]" in cli.run(get)
    following = lambda d: np.allclose(driver_output(d), responder.command, atol=1e-3)  # noqa
    responder.wait_for(following, 20.0, "the output at the stand-in's 1 V")
    stop = cli.run(readme("ros2 service call /stage_driver/stop std_srvs/srv/Trigger"))
    assert "success=True" in stop, stop
    responder.wait_for(
        lambda d: d["message"].startswith("FAULT") and driver_output(d) == SAFE_OUTPUT,
        20.0,
        "the stop latched, the output at the safe value",
    )
    reset = cli.run(readme("ros2 service call /stage_driver/reset std_srvs/srv/Trigger"))
    assert "success=True" in reset, reset
    responder.wait_for(following, 20.0, "the output following again after the reset")
    out = cli.run(readme("ros2 lifecycle set /stage_driver deactivate"))
    assert "Transitioning successful" in out, out
    assert "inactive [2]" in cli.run(get)
    out = cli.run(readme("ros2 lifecycle set /stage_driver cleanup"))
    assert "Transitioning successful" in out, out
    assert "unconfigured [1]" in cli.run(get)
    driver.wait_for(r"released the nidaqmx backend")
    assert released_output(driver.text()) == [SAFE_OUTPUT], driver.text()
    assert driver.interrupt(group=True) == 0, driver.text()
    assert "Traceback" not in driver.text(), driver.text()


def test_without_a_ros2_cli_the_tests_skip_saying_how_to_get_it(monkeypatch, tmp_path):
    from ccc_bringup import cli_testing

    monkeypatch.setattr(cli_testing.sys, "prefix", str(tmp_path))  # a venv without bin/ros2
    monkeypatch.setattr(cli_testing, "JAZZY_SETUP", tmp_path / "opt_ros_jazzy_setup.bash")
    assert cli_testing.ros_setup() is None
    assert "../shared/ros2cli/install.sh .venv" in cli_testing.NO_CLI
