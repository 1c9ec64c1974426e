# SPDX-License-Identifier: Apache-2.0
"""ccc_paths.repetition (trials on one time base) and the planner's feed-cap line."""

import math

import numpy as np
import pytest

from ccc_common.parameter_table import defaults
from ccc_paths.parameters import TABLE, validate_parameters
from ccc_paths.presets import build_path, PresetParams
from ccc_paths.program_path import feed_cap_note, source_from_parameters
from ccc_paths.reference import reference_from_path, sample_count, sample_times_ns
from ccc_paths.repetition import repeat_path, repeat_reference, TrialPlan

RATE = 1000.0


def test_trials_are_whole_samples_and_bit_identical() -> None:
    single = build_path("line_circle", PresetParams(frequency=10.0))
    path, plan = repeat_path(single, 4, RATE)
    samples = plan.samples_per_trial(RATE)
    assert plan.repetitions == 4 and plan.trial_start == 2.0
    assert math.isclose(plan.trial_duration * RATE, samples, abs_tol=1e-9)
    # body 3.4 s, return 0.1 s, dwell 0.1 s
    assert samples == 3600
    assert math.isclose(path.duration, 2.0 + 4 * 3.6, rel_tol=1e-12)
    ref = repeat_reference(
        reference_from_path(path, sample_times_ns(0, RATE, sample_count(path.duration, RATE))),
        plan,
        RATE,
    )
    first = plan.first_sample(RATE)
    trial0 = ref.velocity[first: first + samples]
    for j in range(1, 4):
        rows = slice(first + j * samples, first + (j + 1) * samples)
        assert np.array_equal(ref.velocity[rows], trial0)
        assert np.array_equal(ref.position[rows], ref.position[first: first + samples])
    # every trial starts and ends where the body starts, at rest: 50 ms before the body (longer
    # than the learning's 40 ms taper) and 50 ms after the return
    start = single.segments[1].start_point
    assert np.allclose(ref.position[first], start) and np.allclose(ref.position[-1], start)
    assert np.all(ref.velocity[first + samples - 50: first + samples] == 0.0)
    assert np.all(ref.velocity[first: first + 50] == 0.0)


def test_too_many_repetitions_are_refused_with_the_numbers() -> None:
    single = build_path("line_circle")  # 9 s: trials of 7 s body, 0.1 s return, 0.1 s dwell
    expected = r"repetitions 600 of a 7\.200 s trial make 4322000 samples"
    with pytest.raises(ValueError, match=expected):
        repeat_path(single, 600, RATE)
    # a live change is refused with the same line (ros2 param set), not accepted and failed later
    values = {**defaults(TABLE), "repetitions": 600}
    assert validate_parameters(values).startswith("repetitions 600 of a 7.200 s trial")
    assert validate_parameters({**values, "repetitions": 499}) is None


def test_one_repetition_leaves_the_path_alone() -> None:
    single = build_path("line_circle")
    path, plan = repeat_path(single, 1, RATE)
    assert path is single
    assert plan == TrialPlan(1, 2.0, single.duration - 2.0)
    assert TrialPlan.from_dict(plan.to_dict()) == plan


def test_a_capped_feed_is_said_in_one_line_with_its_ratio(tmp_path) -> None:
    program = tmp_path / "fast_circle.ngc"
    # an 800 nm circle at 10 Hz: 25.1 um/s (F1508 program mm/min = 25.13 um/s at 1e-6 m/mm)
    program.write_text("G17 G21 G90\nG0 X0.4 Y0\nG2 I-0.4 J0 F1508\nM2\n")
    values = {**defaults(TABLE), "path_file": str(program)}
    values.update(path_offset_x=25e-6, path_offset_y=25e-6)
    note = feed_cap_note(source_from_parameters(values))
    # v <= sqrt(a R) = sqrt(1e-4 m/s^2 * 0.4 um) = 6.325 um/s
    assert note is not None and "\n" not in note
    assert "6.325 um/s" in note and "25.13 um/s" in note and "25.2%" in note
    assert "max_acceleration" in note and ":3:" in note
    values["max_acceleration"] = 1e-2
    values["max_speed"] = 1e-4
    note = feed_cap_note(source_from_parameters(values))
    assert note is not None and "by max_jerk 0.01 m/s^3" in note  # cbrt(j R^2) = 11.7 um/s
    values["max_jerk"] = 10.0
    assert feed_cap_note(source_from_parameters(values)) is None


@pytest.mark.parametrize("turnaround", ["arc", "smooth"])
def test_a_scans_lead_in_is_run_by_every_trial(turnaround: str) -> None:
    """Only the approach from rest is run once: each trial leaves rest along its own lead-in."""
    from ccc_paths.scan import build_scan, RasterParams

    single = build_scan("raster", RasterParams(lines=3, turnaround=turnaround))
    path, plan = repeat_path(single, 3, RATE)
    assert plan.trial_start == single.segments[0].duration  # the 2 s approach alone
    lead_in = single.segments[1]
    assert lead_in.label == "approach"
    trial = path.segments[1: 1 + (len(path.segments) - 1) // 3]
    assert trial[0].label == "settle" and trial[1] == lead_in
    assert path.segments.count(lead_in) == 3
