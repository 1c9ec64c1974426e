# SPDX-License-Identifier: Apache-2.0
"""
ccc_report.

Every real bag opens, ccc-less bags give one clear line, synthetic runs give the known numbers.
"""

from __future__ import annotations

import csv
import json
import math
import os
from pathlib import Path
import shutil
import time
from typing import Optional

import numpy as np
import pytest
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import get_typestore, Stores

from ccc_paths.path import ArcSegment, ContourPath, DwellSegment, LineSegment, SCORED_LABELS
from ccc_tools.analysis import align_run, segment_metrics
from ccc_tools.report import CSV_COLUMNS, load_run, main, Run, write_report, xy_view

# shared/ lies beside the checkout (here and in CI); CCC_ROSBAG2_FIXTURES overrides it
FIXTURES = Path(
    os.environ.get("CCC_ROSBAG2_FIXTURES")
    or Path(__file__).resolve().parents[4].parent / "shared" / "fixtures" / "rosbag2"
)
FIXTURE_BAGS = sorted(
    {p.parent for p in FIXTURES.rglob("metadata.yaml")}
    | set(FIXTURES.rglob("*.mcap"))
    | set(FIXTURES.rglob("*.db3"))
)
TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
T = TYPESTORE.types
NM = 1e-9
RADIUS = 400 * NM
CENTER = (25e-6, 25e-6)
T0_NS = 100_000_000_000  # path start t0 = 100 s
LINE_START_S, CIRCLE_START_S, END_S = (
    1.5,
    3.5,
    7.5,
)  # since t0: approach 1 s, settle 0.5 s, line 2 s, circle 4 s
LINE_OFFSET = 3 * NM  # measured = P + 3 nm along the line's left normal
RIPPLE, RIPPLE_HZ = 5 * NM, 3.0  # on the circle the radius is R + 5 nm sin(2 pi 3 Hz tau)
NORMAL = np.array([-math.sin(math.pi / 4), math.cos(math.pi / 4)])


def exact_path() -> ContourPath:
    """
    The paper's corner path in miniature.

    Approach, settle, 45 deg line into the circle's bottom, 4 CCW turns.
    """
    line_end = (CENTER[0], CENTER[1] - RADIUS)
    line_start = (
        line_end[0] - RADIUS * math.cos(math.pi / 4),
        line_end[1] - RADIUS * math.sin(math.pi / 4),
    )
    return ContourPath(
        [
            LineSegment((24e-6, 24e-6), line_start, 1.0, "approach", "smooth"),
            DwellSegment(line_start, 0.5, "settle"),
            LineSegment(line_start, line_end, 2.0, "line"),
            ArcSegment(CENTER, RADIUS, -math.pi / 2, 8 * math.pi, 4.0, "circle"),
        ],
        t0=T0_NS / 1e9,
    )


def synthetic_run(
    extra_after_end_s: float = 0.3,
) -> tuple[np.ndarray, np.ndarray, dict[str, dict[str, float]]]:
    """Stamps (ns), measured positions (m) and the known statistics (nm) per scored label."""
    path = exact_path()
    t_ns = (
        T0_NS
        + np.arange(0, int((END_S + extra_after_end_s) * 1000) + 1, dtype=np.int64) * 1_000_000
    )
    since_start = (t_ns - T0_NS) / 1e9
    measured = path.sample(t_ns / 1e9).position.copy()
    on_line = (since_start >= LINE_START_S) & (since_start < CIRCLE_START_S)
    on_circle = (since_start >= CIRCLE_START_S) & (since_start <= END_S)
    measured[on_line] += LINE_OFFSET * NORMAL
    tau = since_start[on_circle] - CIRCLE_START_S
    angle = -math.pi / 2 + 2 * math.pi * tau
    ripple = RIPPLE * np.sin(2 * math.pi * RIPPLE_HZ * tau)
    measured[on_circle] = np.stack(
        [
            CENTER[0] + (RADIUS + ripple) * np.cos(angle),
            CENTER[1] + (RADIUS + ripple) * np.sin(angle),
        ],
        axis=-1,
    )
    measured[since_start > END_S] += 100 * NM  # after the end: never scored

    def stats(contour: np.ndarray, ex: np.ndarray, ey: np.ndarray) -> dict[str, float]:
        values = {"contour": contour, "e_x": ex, "e_y": ey}
        return {
            **{f"max {k}": float(np.max(np.abs(v))) / NM for k, v in values.items()},
            **{f"rms {k}": float(np.sqrt(np.mean(v**2))) / NM for k, v in values.items()},
        }

    line_count = int(np.count_nonzero(on_line))
    line = stats(
        np.full(line_count, LINE_OFFSET),
        np.full(line_count, -LINE_OFFSET * NORMAL[0]),
        np.full(line_count, -LINE_OFFSET * NORMAL[1]),
    )
    circle = stats(np.abs(ripple), -ripple * np.cos(angle), -ripple * np.sin(angle))
    both = stats(
        np.concatenate([np.full(line_count, LINE_OFFSET), np.abs(ripple)]),
        np.concatenate([np.full(line_count, -LINE_OFFSET * NORMAL[0]), -ripple * np.cos(angle)]),
        np.concatenate([np.full(line_count, -LINE_OFFSET * NORMAL[1]), -ripple * np.sin(angle)]),
    )
    return t_ns, measured, {"line": line, "circle": circle, "all": both}


def _time(ns: int) -> object:
    return T["builtin_interfaces/msg/Time"](ns // 1_000_000_000, ns % 1_000_000_000)


def _header(ns: int) -> object:
    return T["std_msgs/msg/Header"](_time(ns), "stage")


def write_synthetic_bag(
    folder: Path,
    *,
    description: bool = True,
    polyline: bool = False,
    cross_coupling: Optional[bool] = True,
    positions: bool = True,
    storage: StoragePlugin = StoragePlugin.MCAP,
    namespace: str = "",
    also: str = "",
    path: Optional[ContourPath] = None,
    samples: Optional[tuple[np.ndarray, np.ndarray]] = None,
    preset: str = "line_circle",
) -> None:
    """
    Write a bag with rosbags (not with the code under test) holding the synthetic run.

    Its topics are under ``namespace`` (``/stage2``: as a suite started with ``__ns:=/stage2``
    names them); ``also``: a second namespace with the same topics but no messages, as in a bag
    recorded from two suites. ``path`` and ``samples`` (stamps ns, measured m) replace the
    paper's path and its synthetic run; ``preset`` "" leaves the description without one.
    """
    t_ns, measured = samples if samples is not None else synthetic_run()[:2]
    path = path or exact_path()
    with Writer(folder, version=9, storage_plugin=storage) as writer:

        def topic(name: str, msgtype: str) -> tuple[object, str]:
            if also:
                writer.add_connection(also + name, msgtype, typestore=TYPESTORE)
            return writer.add_connection(namespace + name, msgtype, typestore=TYPESTORE), msgtype

        def put(connection: tuple[object, str], log_ns: int, message: object) -> None:
            writer.write(connection[0], log_ns, TYPESTORE.serialize_cdr(message, connection[1]))

        string = "std_msgs/msg/String"
        if description:
            document = {
                **path.to_dict(),
                **({"preset": preset, "preset_params": {"diameter": 8e-7}} if preset else {}),
            }
            put(topic("/ccc/path_description", string), T0_NS, T[string](json.dumps(document)))
        if polyline:
            poses = [
                T["geometry_msgs/msg/PoseStamped"](
                    _header(int(ns)),
                    T["geometry_msgs/msg/Pose"](
                        T["geometry_msgs/msg/Point"](float(p[0]), float(p[1]), 0.0),
                        T["geometry_msgs/msg/Quaternion"](0.0, 0.0, 0.0, 1.0),
                    ),
                )
                for ns, p in zip(
                    t_ns[t_ns <= T0_NS + END_S * 1e9], path.sample(t_ns / 1e9).position
                )
            ]
            put(
                topic("/ccc/path", "nav_msgs/msg/Path"),
                T0_NS,
                T["nav_msgs/msg/Path"](_header(T0_NS), poses),
            )
        if cross_coupling is not None:
            put(
                topic("/ccc/controller_config", string),
                T0_NS,
                T[string](json.dumps({"cross_coupling": cross_coupling})),
            )
        vector = "geometry_msgs/msg/Vector3Stamped"
        position = (
            topic("/stage/position", "geometry_msgs/msg/PointStamped") if positions else None
        )
        command, contour = topic("/stage/command", vector), topic("/ccc/contour_error", vector)
        for k, (ns, (x, y)) in enumerate(zip(t_ns.tolist(), measured)):
            if position:
                put(
                    position,
                    ns + 5000,
                    T[position[1]](_header(ns), T["geometry_msgs/msg/Point"](x, y, 0.0)),
                )
            put(
                command,
                ns + 9000,
                T[vector](_header(ns), T["geometry_msgs/msg/Vector3"](k * 1e-3, -k * 1e-3, 0.0)),
            )
            eps_n = 2 * NM * math.cos(k)
            put(
                contour,
                ns + 9000,
                T[vector](_header(ns), T["geometry_msgs/msg/Vector3"](0.0, 0.0, eps_n)),
            )


@pytest.fixture(scope="module")
def synthetic_bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("bags") / "pi_ccc_run"
    write_synthetic_bag(folder)
    return folder


def one_error_line(capsys: pytest.CaptureFixture[str]) -> str:
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1
    return lines[0]


@pytest.mark.skipif(not FIXTURES.exists(), reason="shared rosbag2 fixtures not present")
@pytest.mark.parametrize("bag", FIXTURE_BAGS, ids=lambda p: str(p.relative_to(FIXTURES)))
def test_fixture_bags_open_and_say_they_hold_no_ccc_topics(
    bag: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main([str(bag), "--out", str(tmp_path / "out")]) == 1
    line = one_error_line(capsys)
    assert line.startswith(f"{bag}: no ccc topics (found: ")
    assert line.endswith("); record /stage/position and /ccc/path_description")
    assert not (tmp_path / "out").exists()


@pytest.mark.skipif(not FIXTURES.exists(), reason="shared rosbag2 fixtures not present")
def test_talker_line_lists_the_topics_that_hold_messages(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    talker = FIXTURES / "rosbag2_py/test/resources/mcap/talker"
    assert main([str(talker), "--out", str(tmp_path)]) == 1
    assert one_error_line(capsys) == (
        f"{talker}: no ccc topics (found: /rosout, /topic); "
        "record /stage/position and /ccc/path_description"
    )


def test_synthetic_run_statistics_equal_the_known_answer(synthetic_bag: Path) -> None:
    _, _, known = synthetic_run()
    run = load_run(synthetic_bag)
    assert run.label == "line_circle pi+ccc"
    assert run.geometry_source == "/ccc/path_description"
    assert [m.label for m in run.metrics] == ["line", "circle", "all"]
    assert [m.samples for m in run.metrics] == [2000, 4001, 6001]
    for m in run.metrics:
        expected = known[m.label]
        got = {
            "max contour": m.contour_max,
            "rms contour": m.contour_rms,
            "max e_x": m.axial_x_max,
            "rms e_x": m.axial_x_rms,
            "max e_y": m.axial_y_max,
            "rms e_y": m.axial_y_rms,
        }
        for key, value in got.items():
            assert value / NM == pytest.approx(expected[key], abs=0.01), (m.label, key)
    # The controller's own estimate (2 nm cos k) is reported beside the exact error, on the same
    # samples.
    assert run.overall.controller_samples == 6001
    assert run.overall.controller_max / NM == pytest.approx(2.0, abs=0.01)
    assert run.overall.controller_rms / NM == pytest.approx(math.sqrt(2.0), abs=0.01)


def test_report_files_table_and_csv_hold_the_known_numbers(
    synthetic_bag: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    _, measured, known = synthetic_run()
    assert main([str(synthetic_bag), "--out", str(tmp_path), "--csv"]) == 0
    report = (tmp_path / "report.md").read_text()
    row = next(
        line
        for line in report.splitlines()
        if line.startswith("| line_circle pi+ccc | `pi_ccc_run`")
    )
    cells = [cell.strip() for cell in row.strip("|").split("|")]
    all_known = known["all"]
    expected = [
        all_known["max contour"],
        all_known["rms contour"],
        all_known["max e_x"],
        all_known["rms e_x"],
        all_known["max e_y"],
        all_known["rms e_y"],
    ]
    assert cells[3] == "6001"
    np.testing.assert_allclose([float(c) for c in cells[4:10]], expected, atol=0.01)
    for link in [part.split(")")[0] for part in report.split("](")[1:]]:
        assert (tmp_path / link).stat().st_size > 0, link
    with (tmp_path / "line_circle_pi_plus_ccc.csv").open() as handle:
        rows = list(csv.DictReader(handle))
    assert tuple(rows[0]) == CSV_COLUMNS
    assert len(rows) == measured.shape[0]
    circle = [r for r in rows if r["segment"] == "circle"]
    assert max(float(r["contour_error"]) for r in circle) / NM == pytest.approx(
        known["circle"]["max contour"], abs=0.01
    )
    k = 4321
    assert float(rows[k]["t"]) == pytest.approx(k * 1e-3, abs=1e-12)
    assert float(rows[k]["meas_x"]) == measured[k, 0]
    assert float(rows[k]["e_x"]) == pytest.approx(
        float(rows[k]["ref_x"]) - measured[k, 0], abs=1e-18
    )
    assert (float(rows[k]["u_x"]), float(rows[k]["u_y"])) == (
        pytest.approx(k * 1e-3),
        pytest.approx(-k * 1e-3),
    )
    assert float(rows[k]["controller_eps_n"]) == pytest.approx(2 * NM * math.cos(k))
    run_row = capsys.readouterr().out.splitlines()[3]  # header, units, rule, then the run
    assert run_row.split()[-5] == "5.00"  # max contour error (nm) in the printed summary table


def test_polyline_fallback_without_the_description_scores_the_sampled_path(tmp_path: Path) -> None:
    folder = tmp_path / "fallback"
    write_synthetic_bag(
        folder,
        description=False,
        polyline=True,
        cross_coupling=False,
        storage=StoragePlugin.SQLITE3,
    )
    run = load_run(folder)
    assert run.label == "pi" and run.geometry_source == "/ccc/path"
    _, _, known = synthetic_run()
    path_only = run.metrics[0]
    assert path_only.label == "path"
    # The fallback has no segment labels: approach and settle (measured on the path: zero error)
    # count too.
    assert path_only.samples == 7501
    assert path_only.contour_max / NM == pytest.approx(known["circle"]["max contour"], abs=0.01)
    line_and_circle = np.array([LINE_OFFSET / NM] * 2000)
    assert np.max(
        run.series.contour_error[(run.series.t >= 1.5) & (run.series.t < 3.5)]
    ) / NM == pytest.approx(line_and_circle.max(), abs=0.01)


def test_several_bags_are_compared_and_labelled_by_controller(
    synthetic_bag: Path, tmp_path: Path
) -> None:
    plain = tmp_path / "bags" / "pi_run"
    write_synthetic_bag(plain, cross_coupling=False)
    unlabelled = tmp_path / "bags" / "anonymous"
    write_synthetic_bag(unlabelled, description=False, polyline=True, cross_coupling=None)
    assert (
        main([str(synthetic_bag), str(plain), str(unlabelled), "--out", str(tmp_path / "out")])
        == 0
    )
    report = (tmp_path / "out" / "report.md").read_text()
    for label in ("| line_circle pi+ccc |", "| line_circle pi |", "| anonymous |"):
        assert label in report
    assert (tmp_path / "out" / "compare_contour_error.png").stat().st_size > 0
    assert (tmp_path / "out" / "compare_bars.png").stat().st_size > 0


def test_bags_with_the_same_folder_name_link_their_own_figures(tmp_path: Path) -> None:
    write_synthetic_bag(tmp_path / "a" / "run")
    write_synthetic_bag(tmp_path / "b" / "run", cross_coupling=False)
    assert (
        main(
            [
                str(tmp_path / "a" / "run"),
                str(tmp_path / "b" / "run"),
                "--out",
                str(tmp_path / "out"),
                "--csv",
            ]
        )
        == 0
    )
    report = (tmp_path / "out" / "report.md").read_text()
    first, second = report.split("\nBag: ")[1:]
    assert "(line_circle_pi_plus_ccc_xy.png)" in first and "(line_circle_pi_plus_ccc.csv)" in first
    assert (
        "(line_circle_pi_xy.png)" in second.split("## Comparison")[0]
        and "(line_circle_pi.csv)" in second
    )


def test_bags_that_cannot_be_scored_give_one_line_and_exit_1(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    no_positions = tmp_path / "no_positions"
    write_synthetic_bag(no_positions, positions=False)
    assert main([str(no_positions), "--out", str(tmp_path / "out")]) == 1
    assert one_error_line(capsys) == (
        f"{no_positions}: no /stage/position messages (found: /ccc/contour_error, "
        "/ccc/controller_config, "
        "/ccc/path_description, /stage/command); record /stage/position and /ccc/path_description"
    )
    no_path = tmp_path / "no_path"
    write_synthetic_bag(no_path, description=False)
    assert main([str(no_path)]) == 1
    assert one_error_line(capsys).startswith(
        f"{no_path}: no /ccc/path_description or /ccc/path message"
    )
    corrupt = tmp_path / "corrupt.mcap"
    corrupt.write_bytes(b"\x89MCAP0\r\n" + bytes(100))
    assert main([str(corrupt)]) == 1
    assert "record it again" in one_error_line(capsys)
    assert not (tmp_path / "out").exists()
    shutil.rmtree(no_positions)


def test_a_bag_recorded_under_a_namespace_gives_the_same_numbers(
    synthetic_bag: Path, tmp_path: Path
) -> None:
    """A suite run with ``__ns:=/stage2`` records /stage2/stage/position etc.: read alike."""
    folder = tmp_path / "stage2_run"
    write_synthetic_bag(folder, namespace="/stage2")
    root, namespaced = load_run(synthetic_bag), load_run(folder)
    assert namespaced.label == root.label == "line_circle pi+ccc"
    assert namespaced.geometry_source == "/stage2/ccc/path_description"
    assert [m.samples for m in namespaced.metrics] == [2000, 4001, 6001]
    for a, b in zip(namespaced.metrics, root.metrics):
        assert (a.label, a.samples, a.contour_max, a.contour_rms, a.controller_max) == (
            b.label,
            b.samples,
            b.contour_max,
            b.contour_rms,
            b.controller_max,
        )
    assert load_run(folder, "stage2").overall.samples == 6001
    assert load_run(folder, "/stage2/").overall.samples == 6001


def test_a_bag_of_two_suites_needs_namespace_and_a_missing_one_is_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    both = tmp_path / "two_suites"
    write_synthetic_bag(both, namespace="/stage2", also="/stage1")  # /stage1 topics: no messages
    assert main([str(both), "--out", str(tmp_path / "out")]) == 1
    assert one_error_line(capsys) == (
        f"{both}: ccc topics of several suites (/stage1, /stage2); choose one with --namespace"
    )
    assert main([str(both), "--namespace", "stage2", "--out", str(tmp_path / "out")]) == 0
    assert "| line_circle pi+ccc |" in (tmp_path / "out" / "report.md").read_text()
    assert main([str(both), "--namespace", "stage1", "--out", str(tmp_path / "out1")]) == 1
    line = one_error_line(capsys)
    assert line.startswith(f"{both}: no /stage1/stage/position messages (found: ")
    assert main([str(both), "--namespace", "/", "--out", str(tmp_path / "out1")]) == 1
    assert one_error_line(capsys) == (
        f"{both}: no ccc topics under namespace / (ccc namespaces in the bag: /stage1, /stage2)"
    )


def test_xy_figure_states_its_filter_and_magnification(
    synthetic_bag: Path, tmp_path: Path
) -> None:
    run = load_run(synthetic_bag)
    view = xy_view(run)
    # Filtered error max ~5 nm (the 3 Hz ripple barely averaged in 9 ms); the scored line and
    # circle span 400 nm (2 + cos 45 deg) = 1083 nm, the circle (2/3 of the length) 800 nm: the
    # size is 800 nm, 0.25 * 800 / 5 = 40, the 1-2-5 step below is x20.
    assert view.extent / NM == pytest.approx(800.0, abs=1e-6)
    assert view.magnification == 20.0 and view.window_samples == 9
    assert view.legend == (
        "contour error x20 of the filtered position (9 ms centred moving average, 9 samples)"
    )
    assert view.unscored_labels == ("approach",)
    assert np.max(view.filtered_error) / NM == pytest.approx(5.0, abs=0.1)
    # The trace is the nearest path point plus M times the filtered offset from it.
    gaps = view.filtered_trace - view.filtered
    offsets = np.hypot(gaps[:, 0], gaps[:, 1])
    np.testing.assert_allclose(offsets, 19.0 * view.filtered_error, rtol=1e-6, atol=1e-15)
    assert main([str(synthetic_bag), "--out", str(tmp_path / "out")]) == 0
    report = (tmp_path / "out" / "report.md").read_text()
    figures = [part.split(")")[0] for part in report.split("](")[1:]]
    # Constant speed on the scored segments: no speed figure.
    assert figures == [
        "line_circle_pi_plus_ccc_xy.png",
        "line_circle_pi_plus_ccc_contour_error.png",
        "line_circle_pi_plus_ccc_axial_error.png",
    ]
    assert (
        "XY figure: contour error magnified x20 (path size 0.8 µm); filtered position: "
        "9-sample (9 ms) centred moving average of the axial error" in report
    )
    assert main([str(synthetic_bag), "--out", str(tmp_path / "x5"), "--magnify", "5"]) == 0
    assert "contour error magnified x5 " in (tmp_path / "x5" / "report.md").read_text()


def program_path(per_edge: int, profile: str = "constant", speed: float = 2e-6) -> ContourPath:
    """
    A program as the planner publishes one: approach, a rounded square, a rapid, a dwell, a circle.

    The square (20 um, corners of 1 um radius, at (15, 15) um) has ``per_edge`` lines per edge
    and four corner arcs, the circle (2 um radius about (25, 25) um) is two CW half arcs (G2); all
    feed moves are "contour" at ``speed`` m/s with ``profile``.
    """
    corner, straight = 1e-6, 18e-6
    start = (16e-6, 15e-6)
    parts: list[LineSegment | ArcSegment | DwellSegment] = [
        LineSegment((12e-6, 12e-6), start, 1.0, "approach", "smooth")
    ]
    point = start
    for dx, dy in ((1, 0), (0, 1), (-1, 0), (0, -1)):
        for i in range(per_edge):
            a = (point[0] + dx * straight * i / per_edge, point[1] + dy * straight * i / per_edge)
            b = (
                point[0] + dx * straight * (i + 1) / per_edge,
                point[1] + dy * straight * (i + 1) / per_edge,
            )
            parts.append(LineSegment(a, b, straight / per_edge / speed, "contour", profile))
        end = parts[-1].end_point
        center = (end[0] - dy * corner, end[1] + dx * corner)
        angle = math.atan2(end[1] - center[1], end[0] - center[0])
        arc = ArcSegment(
            center, corner, angle, math.pi / 2, corner * math.pi / 2 / speed, "contour", profile
        )
        parts.append(arc)
        point = arc.end_point
    top = (25e-6, 27e-6)
    parts.append(LineSegment(point, top, 0.5, "rapid", "smooth"))
    parts.append(DwellSegment(top, 0.2, "dwell"))
    for start_angle in (math.pi / 2, -math.pi / 2):
        parts.append(
            ArcSegment(
                (25e-6, 25e-6), 2e-6, start_angle, -math.pi, 2e-6 * math.pi / speed, "contour",
                profile,
            )
        )
    return ContourPath(parts, t0=T0_NS / 1e9)


def program_run(path: ContourPath, rate: float = 1000.0) -> tuple[np.ndarray, np.ndarray]:
    """Stamps (ns) and positions (m): P(t) + 4 nm sin(pi t) along the left normal, 0.3 s more."""
    t_ns = T0_NS + np.arange(int((path.duration + 0.3) * rate), dtype=np.int64) * round(1e9 / rate)
    sample = path.sample(t_ns / 1e9)
    normal = np.stack((-sample.tangent[:, 1], sample.tangent[:, 0]), axis=-1)
    offset = 4 * NM * np.sin(math.pi * (t_ns - T0_NS) / 1e9)
    return t_ns, sample.position + offset[:, None] * normal


def test_a_program_in_a_bag_is_scored_against_its_exact_segments(tmp_path: Path) -> None:
    path = program_path(per_edge=25, profile="smooth", speed=10e-6)
    assert path.duration == pytest.approx(1.0 + (36.0 + math.pi + 2 * math.pi) / 5 + 0.7)
    t_ns, measured = program_run(path)
    folder = tmp_path / "square_program"
    # With path_file the trajectory publisher names the program's file as the preset.
    write_synthetic_bag(folder, path=path, samples=(t_ns, measured), preset="square.ngc")
    assert main([str(folder), "--out", str(tmp_path / "out")]) == 0
    run = load_run(folder)
    assert run.label == "square.ngc pi+ccc"
    assert run.geometry_source == "/ccc/path_description"
    assert [m.label for m in run.metrics] == ["contour", "all"]
    # Independently: on a feed move the offset d along the normal is the contour error |d| (the
    # radii, 1 and 2 um, are far above 4 nm), except where the rapid or the approach passes
    # nearer (feed moves are scored against the whole path, analysis.WHOLE_PATH_LABELS);
    # approach, rapid and dwell are not scored.
    since = (t_ns - T0_NS) / 1e9
    on_feed = (path.label_at(t_ns / 1e9) == "contour") & (since <= path.duration)
    offset = np.abs(4 * NM * np.sin(math.pi * since[on_feed]))
    expected = np.minimum(offset, path.distance(measured[on_feed]))
    assert np.count_nonzero(expected < offset - 1e-15) < 0.05 * len(offset)
    contour = run.metrics[0]
    assert contour.samples == int(np.count_nonzero(on_feed))
    assert contour.contour_max == pytest.approx(np.max(expected), abs=1e-12)
    assert contour.contour_rms == pytest.approx(np.sqrt(np.mean(expected**2)), abs=1e-12)
    report = (tmp_path / "out" / "report.md").read_text()
    row = next(line for line in report.splitlines() if line.startswith("| square.ngc pi+ccc |"))
    cells = [cell.strip() for cell in row.strip("|").split("|")]
    assert float(cells[4]) == pytest.approx(np.max(expected) / NM, abs=5e-4)
    view = xy_view(run)
    assert view.unscored_labels == ("approach", "rapid")
    assert len(view.scored_outlines) == 4 * 25 + 4 + 2
    # Smooth feed moves: the speed changes within segments, so the speed figure is drawn.
    assert "square_ngc_pi_plus_ccc_speed.png" in report
    assert (tmp_path / "out" / "square_ngc_pi_plus_ccc_speed.png").stat().st_size > 0


def test_the_report_of_a_2000_segment_program_is_written_in_seconds(tmp_path: Path) -> None:
    path = program_path(per_edge=498)
    assert len(path.segments) == 2001
    t_ns, measured = program_run(path)
    measured = measured + np.random.default_rng(2).normal(0.0, 0.7 * NM, measured.shape)
    started = time.perf_counter()
    series = align_run(path, t_ns, measured)
    run = Run(
        tmp_path / "bag",
        "bag",
        "program",
        "/ccc/path_description",
        path,
        series,
        segment_metrics(series, SCORED_LABELS),
        (),
    )
    report = write_report([run], tmp_path / "out")
    elapsed = time.perf_counter() - started
    assert len(series) > 45_000
    for name in ("program_xy.png", "program_contour_error.png", "program_axial_error.png"):
        assert (tmp_path / "out" / name).stat().st_size > 0
    assert "program_speed.png" not in report.read_text()  # constant feed
    # Measured 2.7 s (scoring 0.4 s) on an idle development machine; the bound leaves room for a
    # loaded CI runner.
    assert elapsed < 30.0, f"the report took {elapsed:.1f} s"
