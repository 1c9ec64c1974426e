# SPDX-License-Identifier: Apache-2.0
"""The offline experiment (cores only): CLI, JSON and CSV, refused arguments."""

import csv
import json

import pytest

from ccc_tools import offline_experiment as experiment

KEYS = {
    "preset",
    "controller",
    "max_contour_error_nm",
    "rms_contour_error_nm",
    "true_max_contour_error_nm",
    "true_rms_contour_error_nm",
}


def test_offline_cli_json_and_csv(tmp_path, capsys):
    assert experiment.main(["--json", "--out", str(tmp_path)]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert {(r["preset"], r["controller"]) for r in rows} == {
        (p, c) for p in ("line_circle", "tangent_circle") for c in ("pi", "pi+ccc")
    }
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
