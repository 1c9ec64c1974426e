# SPDX-License-Identifier: Apache-2.0
"""
A path repeated N times on one time base: the trials of iterative learning control (ROS-free).

A path is ``lead + body``: the lead is its leading ``approach`` segments that end at rest (from
the rest point towards the work; run once), the body everything after, a lead-in too. Repeated,
the path is

    lead, (settle, body, return, settle) x N

``return`` is a smooth line from the body's end back to its start (only when they differ), at
:data:`RETURN_SPEED` on average and at least :data:`MIN_RETURN_DURATION` long; the two
``settle`` dwells hold the start for :data:`TRIAL_GAP` s together (:data:`SETTLE_BEFORE` of it
before the body) plus what makes one trial a whole number of samples at the sample rate. Every
trial so has the same length ``M = trial_duration * f_s`` samples and the same reference at the
same sample within it: the learned feed-forward is indexed by ``(k - k0) mod M`` with
``k0 = trial_start * f_s``. With N = 1 the path is unchanged and its body is the one trial (so
a path run once gets the model-inverse feed-forward over its body).
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Any, Mapping

import numpy as np

from ccc_paths.path import ContourPath, DwellSegment, LineSegment, Segment
from ccc_paths.reference import Reference

#: m/s: mean speed of the return move between trials
RETURN_SPEED = 20e-6
#: s: shortest return move (a few 100 nm would otherwise be a jerk)
MIN_RETURN_DURATION = 0.1
#: s: dwell at the start point between trials (the loop settles before the next trial)
TRIAL_GAP = 0.1
#: s: the part of TRIAL_GAP that opens each trial, longer than the learning's taper (40 ms), so
#: the taper never falls on the work (a lead-in, the first scan line)
SETTLE_BEFORE = 0.05
#: the trial is one sample more than covers it when the duration is within this of a whole count
_WHOLE = 1e-9
MAX_REPETITIONS = 1000
#: samples a repeated path may have (the reference is sent whole, 88 bytes a sample in memory):
#: 1 h at 1 kHz
MAX_REPEATED_SAMPLES = 3_600_000
LEAD_LABEL = "approach"


@dataclass(frozen=True)
class TrialPlan:
    """``repetitions`` trials of ``trial_duration`` s, the first ``trial_start`` s after t0."""

    repetitions: int
    trial_start: float
    trial_duration: float

    def samples_per_trial(self, sample_rate: float) -> int:
        """M: samples in one trial at ``sample_rate`` Hz (the last trial may hold one more)."""
        return max(1, int(math.floor(self.trial_duration * sample_rate + _WHOLE)))

    def first_sample(self, sample_rate: float) -> int:
        """k0 = round(trial_start * f_s): the index of the trials' first sample."""
        return int(round(self.trial_start * sample_rate))

    def to_dict(self) -> dict[str, Any]:
        return {
            "repetitions": self.repetitions,
            "trial_start": self.trial_start,
            "trial_duration": self.trial_duration,
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> "TrialPlan":
        """Inverse of ``to_dict``; ValueError naming the field that is wrong."""
        try:
            repetitions = data["repetitions"]
            start, duration = float(data["trial_start"]), float(data["trial_duration"])
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"trials: needs repetitions, trial_start, trial_duration ({exc})")
        if isinstance(repetitions, bool) or not isinstance(repetitions, int):
            raise ValueError(f"trials: repetitions must be an integer, got {repetitions!r}")
        if not 1 <= repetitions <= MAX_REPETITIONS:
            raise ValueError(f"trials: repetitions must be 1..{MAX_REPETITIONS}")
        if not (math.isfinite(start) and start >= 0.0 and math.isfinite(duration)
                and duration > 0.0):
            raise ValueError("trials: trial_start must be >= 0 s and trial_duration > 0 s")
        return cls(repetitions, start, duration)


def _lead_count(segments: tuple[Segment, ...]) -> int:
    """
    The leading ``approach`` segments up to the last that ends at rest.

    A lead-in that leaves rest for the work's speed (a scan's, at a step or along an S-curve)
    belongs to the body: every trial then starts at rest after its dwell and runs its lead-in,
    instead of stepping from rest straight into the work.
    """
    count = 0
    while count < len(segments) - 1 and segments[count].label == LEAD_LABEL:
        count += 1
    while count > 0 and not _ends_at_rest(segments[count - 1]):
        count -= 1
    return count


def _ends_at_rest(segment: Segment) -> bool:
    if isinstance(segment, DwellSegment) or segment.profile == "smooth":
        return True
    plan = getattr(segment, "plan", None)
    return plan is not None and plan.exit_speed == 0.0


def repeat_path(
    path: ContourPath, repetitions: int, sample_rate: float
) -> tuple[ContourPath, TrialPlan]:
    """``path`` as ``repetitions`` trials on one time base (module docstring) and its plan."""
    if isinstance(repetitions, bool) or not 1 <= int(repetitions) <= MAX_REPETITIONS:
        raise ValueError(f"repetitions must be 1..{MAX_REPETITIONS}, got {repetitions!r}")
    repetitions = int(repetitions)
    segments = path.segments
    lead = segments[: _lead_count(segments)]
    body = segments[len(lead):]
    lead_duration = float(sum(s.duration for s in lead))
    if repetitions == 1:
        return path, TrialPlan(1, lead_duration, path.duration - lead_duration)
    start, end = body[0].start_point, body[-1].end_point
    # the learned signal is tapered to 0 over the trial's first and last 40 ms: at rest here
    trial: list[Segment] = [DwellSegment(point=start, duration=SETTLE_BEFORE, label="settle")]
    trial += body
    distance = math.dist(start, end)
    if distance > 0.0:
        trial.append(
            LineSegment(
                start=end,
                end=start,
                duration=max(MIN_RETURN_DURATION, distance / RETURN_SPEED),
                label="return",
                profile="smooth",
            )
        )
    duration = sum(s.duration for s in trial) + TRIAL_GAP - SETTLE_BEFORE
    samples = math.ceil(duration * sample_rate - _WHOLE)
    gap = TRIAL_GAP - SETTLE_BEFORE + samples / sample_rate - duration
    trial.append(DwellSegment(point=start, duration=gap, label="settle"))
    trial_duration = samples / sample_rate
    total = (lead_duration + repetitions * trial_duration) * sample_rate
    if total > MAX_REPEATED_SAMPLES:
        raise ValueError(
            f"repetitions {repetitions} of a {trial_duration:.3f} s trial make {total:.0f} "
            f"samples at {sample_rate:g} Hz, more than {MAX_REPEATED_SAMPLES}: run fewer "
            "repetitions (or a shorter path)"
        )
    repeated = ContourPath([*lead, *(trial * repetitions)], path.t0)
    return repeated, TrialPlan(repetitions, lead_duration, trial_duration)


def repeat_reference(reference: Reference, plan: TrialPlan, sample_rate: float) -> Reference:
    """
    ``reference`` (sampled from the repeated path) with every trial a copy of the first.

    The segment boundaries of trial j are sums of floats, so a sample on a boundary (a corner)
    could fall on the other side of it in another trial, with another velocity: copying the first
    trial's samples makes the reference at sample m of every trial bit-identical.
    """
    samples = plan.samples_per_trial(sample_rate)
    first = plan.first_sample(sample_rate)
    if plan.repetitions == 1 or first + samples * plan.repetitions > len(reference):
        return reference
    arrays = {}
    for name in ("position", "velocity", "acceleration", "tangent", "curvature"):
        values = np.array(getattr(reference, name))
        trial = values[first: first + samples]
        for index in range(1, plan.repetitions):
            start = first + index * samples
            values[start: start + samples] = trial
        arrays[name] = values
    return Reference(reference.t_ns, **arrays)
