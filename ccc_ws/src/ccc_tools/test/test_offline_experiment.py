"""The offline experiment (cores only) and the main job through the nodes, recorded and reported."""
import csv
import json

import numpy as np
import pytest

from ccc_tools import offline_experiment as experiment

KEYS = {"preset", "controller", "max_contour_error_nm", "rms_contour_error_nm", "true_max_contour_error_nm",
        "true_rms_contour_error_nm"}


def test_offline_cli_json_and_csv(tmp_path, capsys):
    assert experiment.main(["--json", "--out", str(tmp_path)]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert {(r["preset"], r["controller"]) for r in rows} == {
        (p, c) for p in ("line_circle", "tangent_circle") for c in ("pi", "pi+ccc")}
    assert all(KEYS <= set(r) for r in rows)
    by = {(r["preset"], r["controller"]): r for r in rows}
    for preset in ("line_circle", "tangent_circle"):
        pi, ccc = by[preset, "pi"], by[preset, "pi+ccc"]
        # PI + cross-coupling clearly beats PI alone and reaches the paper's ~25 nm or better
        assert ccc["max_contour_error_nm"] < 0.7 * pi["max_contour_error_nm"]
        assert ccc["rms_contour_error_nm"] < 0.4 * pi["rms_contour_error_nm"]
        assert ccc["max_contour_error_nm"] < 25.0 and ccc["true_max_contour_error_nm"] < 25.0
    with (tmp_path / "line_circle_pi_ccc.csv").open() as handle:
        table = list(csv.reader(handle))
    assert tuple(table[0]) == experiment.CSV_COLUMNS
    assert len(table) - 1 == 9001  # one row per control sample of the 9 s path at 1 kHz
    assert {row[1] for row in table[1:]} == {"approach", "settle", "line", "circle"}


def test_bad_arguments_are_refused_with_a_reason(capsys):
    with pytest.raises(SystemExit):
        experiment.main(["--rate", "100"])
    assert "500..20000 Hz" in capsys.readouterr().err


@pytest.mark.ros
def test_a_recorded_run_through_the_nodes_reports_the_offline_figures(tmp_path):
    pytest.importorskip("rclpy")
    from rosbags.highlevel import AnyReader

    from ccc_bringup import demo as run_experiment
    from ccc_tools import report

    assert run_experiment.main(["--out", str(tmp_path), "--preset", "tangent_circle", "--controller", "pi+ccc"]) == 0
    bag = tmp_path / "tangent_circle_pi_ccc"
    assert (tmp_path / "report.md").is_file()
    with AnyReader([bag]) as reader:  # rosbags on its own opens the bag
        counts = {c.topic: c.msgcount for c in reader.connections}
    assert counts["/stage/position"] >= 9001 and counts["/ccc/path_description"] == 1
    recorded = report.load_run(bag).overall
    offline = experiment.score(experiment.run("tangent_circle", "pi+ccc"))
    assert recorded.samples == offline["samples_scored"]
    np.testing.assert_allclose(recorded.contour_max * 1e9, offline["max_contour_error_nm"], atol=0.01)
    np.testing.assert_allclose(recorded.contour_rms * 1e9, offline["rms_contour_error_nm"], atol=0.01)
    np.testing.assert_allclose(recorded.axial_x_max * 1e9, offline["max_axial_error_x_nm"], atol=0.01)
