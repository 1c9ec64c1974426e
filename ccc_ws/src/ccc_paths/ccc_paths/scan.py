# SPDX-License-Identifier: Apache-2.0
"""
Scan patterns of scanning-probe microscopy as exact line/arc paths: raster, spiral, Lissajous.

Every scan is, in order: ``approach`` (smooth line from the rest point, starts and ends at rest),
``approach`` (the lead-in: a straight line of ``lead_length`` tangent to the scan's start, run at
the scan's start speed), the scan (``scan`` segments, scored; the raster's turnarounds are
``turnaround``, not scored) and ``approach`` (the lead-out, tangent at the scan's end, at its end
speed). The lead-in takes the one velocity step (0 -> v; a smooth raster's lead-in rises along an
S-curve instead) and the flexure's ring-down (time constant 1 / (zeta omega_n) = 13 ms at 400 Hz,
zeta 0.03) happens there, ``lead_length / v`` before the first scored sample; the lead-out keeps
the final stop off the scored part too.

raster:    ``lines`` scan lines of ``line_length`` at ``speed``, ``line_spacing`` apart, centred at
           ``center``, fast axis at ``angle``; serpentine, the slow axis is the fast axis turned
           +90 deg. Turnarounds run at the scan speed (speed continuous in magnitude and
           direction): a semicircle of diameter d = line_spacing when its acceleration
           2 v^2 / d <= max_acceleration, else an "omega" of three tangent arcs of radius
           R = v^2 / max_acceleration (away by beta, back by pi + 2 beta, away by beta, with
           cos beta = (d + 2 R) / (4 R)), so v^2 / R never exceeds max_acceleration
           (``turnaround="arc"``). ``turnaround="smooth"``: one turn of continuous curvature
           (two raised-cosine harmonics; it turns away first, as the omega, when the bound asks
           for a longer turn), so the acceleration rises from 0 instead of stepping to v^2 / R,
           fitted with biarcs (:func:`smooth_turnaround`); the lead-in and lead-out then are
           S-curves from and to rest (:func:`_with_leads`). Each line
           runs ``overscan`` further straight at both ends (labelled "turnaround"): the tracking
           lag (~43 ms with the shipped PI gains) cuts the curve at each turn, and the overscan
           lets that transient settle before the scored part, as an SPM overscans its lines.
spiral:    Archimedean r = a theta (a = pitch / (2 pi)) from inner_radius to outer_radius at the
           constant linear speed ``speed``.
lissajous: x = cx + Ax sin(2 pi fx t + phase), y = cy + Ay sin(2 pi fy t) for ``periods`` periods
           of the pattern (period 1 / gcd(fx, fy)).

The spiral and the Lissajous figure are not lines or arcs, so they are replaced by tangent-
continuous biarcs fitted within ``tolerance`` (m, the largest distance of the true curve from the
arcs): the commanded path is those arcs, and the report scores against them exactly. The spiral's
arcs run at the constant speed (duration = arc length / speed); each Lissajous arc runs at its
length over the true time it spans, so the speed follows the Lissajous speed within
``speed_tolerance`` (relative) and the arcs stay in step with the true time law.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, fields, replace
from fractions import Fraction
from functools import lru_cache
import math
from typing import Any, Union

import numpy as np
import numpy.typing as npt

from ccc_paths.path import (
    ArcSegment,
    ContourPath,
    finite_number,
    FloatArray,
    LineSegment,
    Point,
    point_pair,
    positive_number,
    Segment,
    SpeedPlan,
)

SCANS = ("raster", "spiral", "lissajous")
TURNAROUNDS = ("arc", "smooth")
DEFAULT_CENTER: Point = (25e-6, 25e-6)
DEFAULT_TOLERANCE = 0.05e-9  # m: the arcs' largest distance from the true spiral/Lissajous
DEFAULT_MAX_ACCELERATION = 1e-3  # m/s^2: v^2 / R at 20 um/s on a 1 um raster is 8e-4
MAX_ARCS = 200_000  # a path beyond this is a parameter mistake (and a multi-MB description)
_LINE_RADIUS = 1.0  # m: an arc flatter than this is built as a line (sagitta < 1e-11 m)
_CHECK_SAMPLES = 17  # true-curve samples per fitted piece when checking its error
_CHECK_MARGIN = 0.8  # accept a piece at 80 % of the tolerance: the samples may miss the peak
_MAX_LEVELS = 40


def _whole(value: Any, what: str, low: int) -> int:
    number = finite_number(value, what)
    if number != int(number) or number < low:
        raise ValueError(f"{what} must be a whole number >= {low}, got {value!r}")
    return int(number)


def _non_negative(value: Any, what: str) -> float:
    number = finite_number(value, what)
    if number < 0.0:
        raise ValueError(f"{what} must be >= 0, got {number!r}")
    return number


def _direction(value: Any, what: str) -> int:
    if isinstance(value, bool) or value not in (1, -1):
        raise ValueError(f"{what} must be +1 (counter-clockwise) or -1 (clockwise), got {value!r}")
    return int(value)


def _check_common(params: Any, positives: tuple[str, ...]) -> None:
    """Validate and normalise the fields every scan shares plus the named positive numbers."""
    for name in positives + ("max_acceleration", "approach_duration", "sensor_range"):
        object.__setattr__(params, name, positive_number(getattr(params, name), name))
    object.__setattr__(params, "lead_length", _non_negative(params.lead_length, "lead_length"))
    object.__setattr__(params, "center", point_pair(params.center, "center"))
    object.__setattr__(params, "rest", point_pair(params.rest, "rest"))
    for axis, coordinate in zip("xy", params.rest):
        if not 0.0 <= coordinate <= params.sensor_range:
            raise ValueError(
                f"rest {axis} = {coordinate * 1e6:g} um is outside the sensor range "
                f"0..{params.sensor_range * 1e6:g} um"
            )


def _check_box(name: str, low: FloatArray, high: FloatArray, sensor_range: float) -> None:
    """Raise if the box [low, high] (m) leaves 0..sensor_range on an axis, saying by how much."""
    for axis in range(2):
        below, above = -low[axis], high[axis] - sensor_range
        if below > 0.0 or above > 0.0:
            side = "below 0" if below > 0.0 else f"above {sensor_range * 1e6:g} um"
            raise ValueError(
                f"{name}: the path reaches {'xy'[axis]} = {low[axis] * 1e6:.6g}..."
                f"{high[axis] * 1e6:.6g} um, {max(below, above) * 1e9:.6g} nm {side} (sensor "
                f"range 0..{sensor_range * 1e6:g} um); move center or shrink the pattern"
            )


@dataclass(frozen=True)
class RasterParams:
    """
    Numbers of a raster scan (SI: m, m/s, m/s^2, rad, s).

    lines: number of scan lines; line_length (m); line_spacing: distance between lines (m);
    speed: scan speed on lines and turnarounds (m/s); angle: fast-axis direction from +x (rad);
    max_acceleration: bound on the turnarounds' centripetal acceleration v^2 / R (m/s^2);
    turnaround: "arc" (semicircle or omega of arcs: the acceleration steps to v^2 / R) or
    "smooth" (raised-cosine curvature: the acceleration rises from 0 and back, peak
    max_acceleration, see :func:`smooth_turnaround`);
    overscan: each line runs this much further straight at both ends, unscored, so the tracking
    transient of the turn settles before the scored part (m, 0: none);
    lead_length: lead-in and lead-out lines at the scan speed (smooth: S-curves from and to rest)
    (m, 0: none); center: pattern centre
    (m); rest: where the approach starts (m); approach_duration (s); sensor_range: 0..sensor_range
    per axis (m), every path point must lie in it.
    """

    lines: int = 21
    line_length: float = 20e-6
    line_spacing: float = 1e-6
    speed: float = 20e-6
    angle: float = 0.0
    max_acceleration: float = DEFAULT_MAX_ACCELERATION
    turnaround: str = "arc"
    overscan: float = 1e-6
    lead_length: float = 2e-6
    center: Point = DEFAULT_CENTER
    rest: Point = (0.0, 0.0)
    approach_duration: float = 2.0
    sensor_range: float = 50e-6

    def __post_init__(self) -> None:
        object.__setattr__(self, "lines", _whole(self.lines, "lines", 1))
        if self.turnaround not in TURNAROUNDS:
            raise ValueError(
                f"turnaround must be one of {TURNAROUNDS}, got {self.turnaround!r}"
            )
        object.__setattr__(self, "angle", finite_number(self.angle, "angle"))
        object.__setattr__(self, "overscan", _non_negative(self.overscan, "overscan"))
        _check_common(self, ("line_length", "line_spacing", "speed"))
        _check_box("raster", *_extent(_raster_scan(self, ends_only=True)), self.sensor_range)

    @property
    def turnaround_radius(self) -> float:
        """Turnaround arc radius (m): d / 2 if 2 v^2 / d <= max_acceleration, else v^2 / a_max."""
        return max(0.5 * self.line_spacing, self.speed**2 / self.max_acceleration)


@dataclass(frozen=True)
class SpiralParams:
    """
    Numbers of a constant-linear-velocity Archimedean spiral (SI: m, m/s, m/s^2, s).

    outer_radius, inner_radius (m): the spiral runs outward from r = inner_radius (its curvature is
    infinite at r = 0) to outer_radius; pitch: radial distance between turns, 2 pi a (m); speed
    (m/s); direction: +1 counter-clockwise, -1 clockwise; tolerance: largest distance of the true
    spiral from the fitted arcs (m); max_acceleration: bound on v^2 kappa at inner_radius (m/s^2);
    lead_length, center, rest, approach_duration, sensor_range as RasterParams.
    """

    outer_radius: float = 10e-6
    inner_radius: float = 1e-6
    pitch: float = 1e-6
    speed: float = 20e-6
    direction: int = +1
    tolerance: float = DEFAULT_TOLERANCE
    max_acceleration: float = DEFAULT_MAX_ACCELERATION
    lead_length: float = 2e-6
    center: Point = DEFAULT_CENTER
    rest: Point = (0.0, 0.0)
    approach_duration: float = 2.0
    sensor_range: float = 50e-6

    def __post_init__(self) -> None:
        _check_common(self, ("outer_radius", "inner_radius", "pitch", "speed", "tolerance"))
        object.__setattr__(self, "direction", _direction(self.direction, "direction"))
        if self.inner_radius >= self.outer_radius:
            raise ValueError(
                f"inner_radius ({self.inner_radius * 1e6:g} um) must be below outer_radius "
                f"({self.outer_radius * 1e6:g} um)"
            )
        if self.tolerance >= 0.1 * self.pitch:
            raise ValueError(
                f"tolerance ({self.tolerance * 1e9:g} nm) must be below a tenth of the pitch "
                f"({self.pitch * 1e9:g} nm), or the arcs could merge neighbouring turns"
            )
        acceleration = self.speed**2 * self.curvature(self.inner_radius / self.a)
        if acceleration > self.max_acceleration:
            raise ValueError(
                "the spiral's acceleration v^2 kappa at inner_radius is "
                f"{acceleration:.4g} m/s^2, above max_acceleration {self.max_acceleration:g} "
                "m/s^2; raise inner_radius to about "
                f"{self.speed**2 / self.max_acceleration * 1e6:.3g} um or lower speed"
            )
        start, end = _spiral_lead_points(self)
        reach = self.outer_radius + self.tolerance
        corners = np.array([np.subtract(self.center, reach), np.add(self.center, reach)])
        points = np.vstack((corners, start, end))
        _check_box("spiral", points.min(axis=0), points.max(axis=0), self.sensor_range)

    @property
    def a(self) -> float:
        """Pitch / (2 pi) (m/rad): r = a theta."""
        return self.pitch / (2.0 * math.pi)

    def curvature(self, theta: float) -> float:
        """Unsigned curvature kappa = (theta^2 + 2) / (a (theta^2 + 1)^(3/2)) (1/m)."""
        return (theta**2 + 2.0) / (self.a * (theta**2 + 1.0) ** 1.5)


@dataclass(frozen=True)
class LissajousParams:
    """
    Numbers of a Lissajous scan (SI: m, Hz, rad, s, m/s^2).

    x = cx + amplitude_x sin(2 pi frequency_x t + phase), y = cy + amplitude_y sin(2 pi
    frequency_y t); frequency_x / frequency_y must be a ratio p : q of whole numbers <= 100, the
    pattern's period is p / frequency_x = 1 / gcd; periods: whole periods run; tolerance: largest
    distance of the true curve from the fitted arcs (m); speed_tolerance: largest relative
    deviation of the arcs' piecewise-constant speed from the Lissajous speed (1);
    max_acceleration: bound on the figure's peak acceleration (m/s^2); lead_length, center, rest,
    approach_duration, sensor_range as RasterParams.
    """

    amplitude_x: float = 10e-6
    amplitude_y: float = 10e-6
    frequency_x: float = 0.25
    frequency_y: float = 0.3
    phase: float = 0.0
    periods: int = 1
    tolerance: float = DEFAULT_TOLERANCE
    speed_tolerance: float = 1e-3
    max_acceleration: float = DEFAULT_MAX_ACCELERATION
    lead_length: float = 2e-6
    center: Point = DEFAULT_CENTER
    rest: Point = (0.0, 0.0)
    approach_duration: float = 2.0
    sensor_range: float = 50e-6

    def __post_init__(self) -> None:
        _check_common(
            self,
            (
                "amplitude_x",
                "amplitude_y",
                "frequency_x",
                "frequency_y",
                "tolerance",
                "speed_tolerance",
            ),
        )
        object.__setattr__(self, "phase", finite_number(self.phase, "phase"))
        object.__setattr__(self, "periods", _whole(self.periods, "periods", 1))
        if self.speed_tolerance >= 0.1:
            raise ValueError(f"speed_tolerance must be < 0.1 (10 %), got {self.speed_tolerance!r}")
        p, q = self.ratio  # raises unless fx / fy is a ratio of whole numbers
        acceleration = math.hypot(
            self.amplitude_x * (2.0 * math.pi * self.frequency_x) ** 2,
            self.amplitude_y * (2.0 * math.pi * self.frequency_y) ** 2,
        )
        if acceleration > self.max_acceleration:
            raise ValueError(
                "the Lissajous figure's peak acceleration is up to "
                f"{acceleration:.4g} m/s^2, above max_acceleration {self.max_acceleration:g} "
                "m/s^2; lower the frequencies or amplitudes"
            )
        times = np.linspace(0.0, self.period, 200 * (p + q) + 1)
        speed = np.hypot(*self.velocity(times).T)
        slowest = int(np.argmin(speed))
        if speed[slowest] < 1e-2 * speed.max():
            raise ValueError(
                f"the Lissajous figure almost stops at t = {times[slowest]:.6g} s (speed "
                f"{speed[slowest] / speed.max() * 100:.3g} % of its peak): it reverses along "
                "itself there, so it has no tangent; change phase (e.g. by pi / (2 p q))"
            )
        reach = np.array([self.amplitude_x, self.amplitude_y]) + self.tolerance
        start, end = _lead_points(self.position(0.0)[0], self.tangent(0.0)[0], self.lead_length)
        box = (np.subtract(self.center, reach), np.add(self.center, reach))
        points = np.vstack((*box, start, end))
        _check_box("lissajous", points.min(axis=0), points.max(axis=0), self.sensor_range)

    @property
    def ratio(self) -> tuple[int, int]:
        """(p, q) whole numbers with frequency_x / frequency_y = p / q, gcd(p, q) = 1."""
        quotient = self.frequency_x / self.frequency_y
        fraction = Fraction(quotient).limit_denominator(100)
        if fraction.numerator > 100 or abs(float(fraction) - quotient) > 1e-9 * quotient:
            raise ValueError(
                f"frequency_x / frequency_y = {quotient:.12g} is not a ratio p : q of whole "
                "numbers <= 100, so the figure never closes; choose e.g. 0.25 and 0.3 Hz (5 : 6)"
            )
        return fraction.numerator, fraction.denominator

    @property
    def period(self) -> float:
        """Pattern period p / frequency_x = 1 / gcd(frequency_x, frequency_y) (s)."""
        return self.ratio[0] / self.frequency_x

    def position(self, t: Any) -> FloatArray:
        """(cx + Ax sin(2 pi fx t + phase), cy + Ay sin(2 pi fy t)) (m), shape (N, 2)."""
        times = np.atleast_1d(np.asarray(t, dtype=float))
        return np.stack(
            (
                self.center[0]
                + self.amplitude_x * np.sin(2.0 * math.pi * self.frequency_x * times + self.phase),
                self.center[1]
                + self.amplitude_y * np.sin(2.0 * math.pi * self.frequency_y * times),
            ),
            axis=-1,
        )

    def velocity(self, t: Any) -> FloatArray:
        """(2 pi fx Ax cos(2 pi fx t + phase), 2 pi fy Ay cos(2 pi fy t)) (m/s), shape (N, 2)."""
        times = np.atleast_1d(np.asarray(t, dtype=float))
        wx, wy = 2.0 * math.pi * self.frequency_x, 2.0 * math.pi * self.frequency_y
        return np.stack(
            (
                wx * self.amplitude_x * np.cos(wx * times + self.phase),
                wy * self.amplitude_y * np.cos(wy * times),
            ),
            axis=-1,
        )

    def tangent(self, t: Any) -> FloatArray:
        """Velocity / |velocity| (1), shape (N, 2)."""
        velocity = self.velocity(t)
        return velocity / np.hypot(velocity[:, 0], velocity[:, 1])[:, None]


ScanParams = Union[RasterParams, SpiralParams, LissajousParams]
SCAN_PARAMS: dict[str, type] = {
    "raster": RasterParams,
    "spiral": SpiralParams,
    "lissajous": LissajousParams,
}


def scan_params_from_dict(name: str, data: Mapping[str, Any]) -> ScanParams:
    """Build the params of scan ``name`` from field names; missing keep defaults, unknown raise."""
    if name not in SCAN_PARAMS:
        raise ValueError(f"unknown scan {name!r}; valid names are {SCANS}")
    if not isinstance(data, Mapping):
        raise ValueError(f"{name} parameters must be a mapping, got {type(data).__name__}")
    known = [field.name for field in fields(SCAN_PARAMS[name])]
    unknown = sorted(set(data) - set(known))
    if unknown:
        raise ValueError(f"unknown {name} parameter(s) {unknown}; valid names are {known}")
    return SCAN_PARAMS[name](**data)  # type: ignore[no-any-return]


# --- geometry helpers -------------------------------------------------------------------------


def _left(vector: FloatArray) -> FloatArray:
    """The vector turned by +90 deg: (-v_y, v_x)."""
    return np.stack((-vector[..., 1], vector[..., 0]), axis=-1)


def _lead_points(point: FloatArray, tangent: FloatArray, length: float) -> tuple[FloatArray, ...]:
    """(lead-in start, lead-out end): point -/+ length tangent (m)."""
    return point - length * tangent, point + length * tangent


def _extent(segments: list[Segment]) -> tuple[FloatArray, FloatArray]:
    """
    Exact bounding box (low, high) of line/arc segments (m), arcs with their extreme points.

    An arc C, R over the angles [lo, hi] reaches x = cx + R (x = cx - R, y = cy + R, y = cy - R)
    when an angle 0 (pi, pi / 2, 3 pi / 2) + 2 pi m lies in [lo, hi].
    """
    lines = [s for s in segments if isinstance(s, LineSegment)]
    arcs = [s for s in segments if isinstance(s, ArcSegment)]
    points = [np.array([p for s in lines for p in (s.start, s.end)]).reshape(-1, 2)]
    if arcs:
        centre = np.array([s.center for s in arcs])
        radius = np.array([s.radius for s in arcs])
        start = np.array([s.start_angle for s in arcs])
        stop = start + np.array([s.sweep for s in arcs])
        low, high = np.minimum(start, stop), np.maximum(start, stop)
        for angle in (start, stop):
            points.append(centre + radius[:, None] * np.stack((np.cos(angle), np.sin(angle)), -1))
        for quarter in range(4):
            direction = quarter * 0.5 * math.pi
            first = direction + 2.0 * math.pi * np.ceil((low - direction) / (2.0 * math.pi))
            reached = first <= high
            unit = np.array([math.cos(direction), math.sin(direction)]).round()
            points.append(centre[reached] + radius[reached, None] * unit)
    array = np.vstack(points)
    return array.min(axis=0), array.max(axis=0)


def _arc_chain(
    point: FloatArray,
    heading: float,
    turns: list[tuple[float, float]],
    speed: float,
    label: str,
) -> tuple[list[ArcSegment], FloatArray, float]:
    """
    Tangent arcs from ``point`` heading ``heading`` (rad), each (signed radius rho, |sweep|).

    rho > 0 turns left (centre point + rho n), rho < 0 right; each arc's duration is
    |rho| |sweep| / speed. Returns the arcs, the end point and the end heading.
    """
    arcs = []
    for rho, sweep in turns:
        normal = np.array([-math.sin(heading), math.cos(heading)])
        centre = point + rho * normal
        start_angle = math.atan2(point[1] - centre[1], point[0] - centre[0])
        signed = math.copysign(sweep, rho)
        arc = ArcSegment(
            center=(float(centre[0]), float(centre[1])),
            radius=abs(rho),
            start_angle=start_angle,
            sweep=signed,
            duration=abs(rho) * sweep / speed,
            label=label,
        )
        arcs.append(arc)
        point = np.array(arc.end_point)
        heading += signed
    return arcs, point, heading


def _raster_scan(params: RasterParams, ends_only: bool = False) -> list[Segment]:
    """
    Lead-in, the serpentine lines and turnarounds, lead-out of a raster (see module doc).

    ``ends_only``: only lines 0, 1, N-3, N-2, N-1 and their turnarounds (not a continuous path):
    every other turnaround is a translate of one of these along the slow axis, so they span the
    whole raster's extent at a cost independent of the number of lines.
    """
    u = np.array([math.cos(params.angle), math.sin(params.angle)])
    n = _left(u)
    centre = np.asarray(params.center)
    half, spacing, speed = 0.5 * params.line_length, params.line_spacing, params.speed
    if params.turnaround == "smooth":
        smooth_turn = _fitted_turn(smooth_turnaround(spacing, speed, params.max_acceleration))
    else:
        radius = params.turnaround_radius
        if radius == 0.5 * spacing:
            turn_pattern = [(radius, math.pi)]
        else:
            beta = math.acos((spacing + 2.0 * radius) / (4.0 * radius))
            turn_pattern = [(-radius, beta), (radius, math.pi + 2.0 * beta), (-radius, beta)]
    scan: list[Segment] = []
    offset0 = -0.5 * (params.lines - 1) * spacing
    overscan = params.overscan
    count = params.lines
    indices = sorted({0, 1, count - 3, count - 2, count - 1}) if ends_only else range(count)
    for index in indices:
        if index < 0 or index >= count:
            continue
        sign = 1.0 if index % 2 == 0 else -1.0
        lateral = centre + (offset0 + index * spacing) * n
        start, end = lateral - sign * half * u, lateral + sign * half * u
        before, after = start - sign * overscan * u, end + sign * overscan * u
        pieces = [(before, start, "turnaround"), (start, end, "scan"), (end, after, "turnaround")]
        for first_point, second_point, label in pieces:
            length = float(np.hypot(*(second_point - first_point)))
            if length > 0.0:
                scan.append(
                    LineSegment(
                        start=(float(first_point[0]), float(first_point[1])),
                        end=(float(second_point[0]), float(second_point[1])),
                        duration=length / speed,
                        label=label,
                    )
                )
        if index + 1 < params.lines:
            # Even lines run along +u and turn left towards +n, odd lines along -u turn right.
            heading = params.angle if sign > 0 else params.angle + math.pi
            if params.turnaround == "smooth":
                scan.extend(_placed(smooth_turn, after, heading, left=sign > 0))
            else:
                pattern = [(sign * rho, sweep) for rho, sweep in turn_pattern]
                arcs, _, _ = _arc_chain(after, heading, pattern, speed, "turnaround")
                scan.extend(arcs)
    first, last = scan[0], scan[-1]
    return _with_leads(
        scan,
        np.array(first.start_point),
        u,
        speed,
        np.array(last.end_point),
        np.subtract(last.end, last.start) / last.length,  # type: ignore[union-attr]
        speed,
        params.lead_length,
        ramped=params.turnaround == "smooth",
    )


def _with_leads(
    scan: list[Segment],
    start: FloatArray,
    start_tangent: FloatArray,
    start_speed: float,
    end: FloatArray,
    end_tangent: FloatArray,
    end_speed: float,
    lead_length: float,
    ramped: bool = False,
) -> list[Segment]:
    """
    Put a lead-in before and a lead-out after the scan, straight, tangent to its ends.

    Unramped, they run at the scan's speeds, so the velocity steps from rest at the lead-in's
    start (and to rest at the lead-out's end). ``ramped``: they speed up from rest to the scan's
    speed v (and down to rest) along an S-curve of two constant-jerk pieces (a SpeedPlan): over a
    lead of length L, each piece lasts T = L / v with jerk +-J, J = v / T^2 = v^3 / L^2 (m/s^3),
    so the speed is v at L after 2 T with the acceleration continuous (peak J T = v^2 / L).
    """
    if lead_length == 0.0:
        return scan
    lead_in_start, _ = _lead_points(start, start_tangent, lead_length)
    _, lead_out_end = _lead_points(end, end_tangent, lead_length)
    first, last = scan[0].start_point, scan[-1].end_point
    return [
        _lead(tuple(float(c) for c in lead_in_start), first, start_speed, lead_length, ramped,
              entering=True),
        *scan,
        _lead(last, tuple(float(c) for c in lead_out_end), end_speed, lead_length, ramped,
              entering=False),
    ]


def _lead(
    start: Any, end: Any, speed: float, length: float, ramped: bool, entering: bool
) -> LineSegment:
    if not ramped:
        return LineSegment(start=start, end=end, duration=length / speed, label="approach")
    piece = length / speed
    jerk = speed / piece**2
    pieces = ((piece, jerk), (piece, -jerk)) if entering else ((piece, -jerk), (piece, jerk))
    plan = SpeedPlan(0.0 if entering else speed, pieces)
    return LineSegment(
        start=start, end=end, duration=plan.duration, label="approach", profile="planned",
        plan=plan,
    )


# --- biarc fit of a smooth curve --------------------------------------------------------------


@dataclass(frozen=True)
class _Primitives:
    """N lines or arcs as arrays: arcs use center/radius/start_angle/sweep, lines start/end."""

    start: FloatArray  # (N, 2) m
    end: FloatArray  # (N, 2) m
    center: FloatArray  # (N, 2) m
    radius: FloatArray  # (N,) m
    start_angle: FloatArray  # (N,) rad
    sweep: FloatArray  # (N,) rad
    is_line: npt.NDArray[np.bool_]  # (N,) True: a line

    @property
    def length(self) -> FloatArray:
        """Radius |sweep| for arcs, |end - start| for lines (m)."""
        chord = np.hypot(*(self.end - self.start).T)
        return np.where(self.is_line, chord, self.radius * np.abs(self.sweep))

    def distance(self, points: FloatArray) -> FloatArray:
        """Distance of points (N, M, 2) to primitive i of row i (m), shape (N, M)."""
        delta = self.end - self.start
        along = np.einsum("nmk,nk->nm", points - self.start[:, None], delta)
        along = np.clip(along / np.maximum(np.einsum("nk,nk->n", delta, delta), 1e-300)[:, None],
                        0.0, 1.0)
        foot = self.start[:, None] + along[..., None] * delta[:, None]
        line_distance = np.hypot(*(points - foot).transpose(2, 0, 1))
        relative = points - self.center[:, None]
        radial = np.abs(np.hypot(*relative.transpose(2, 0, 1)) - self.radius[:, None])
        polar = np.arctan2(relative[..., 1], relative[..., 0])
        direction = np.sign(self.sweep)[:, None]
        travelled = np.mod(direction * (polar - self.start_angle[:, None]), 2.0 * math.pi)
        ends = np.minimum(
            np.hypot(*(points - self.start[:, None]).transpose(2, 0, 1)),
            np.hypot(*(points - self.end[:, None]).transpose(2, 0, 1)),
        )
        arc_distance = np.where(travelled <= np.abs(self.sweep)[:, None], radial, ends)
        return np.where(self.is_line[:, None], line_distance, arc_distance)


def _arcs_from(point: FloatArray, tangent: FloatArray, target: FloatArray) -> _Primitives:
    """
    The circle arcs leaving ``point`` along ``tangent`` (unit) that reach ``target`` (all (N, 2)).

    Centre C = P + k n with n = tangent turned +90 deg and k = |Q - P|^2 / (2 n.(Q - P)) (m,
    signed: k > 0 turns left); the sweep runs from P to Q in the direction sign(k). An arc with
    |k| > 1 m (or n.(Q - P) = 0) is a line P -> Q.
    """
    chord = target - point
    normal = _left(tangent)
    height = np.einsum("nk,nk->n", normal, chord)
    chord_squared = np.einsum("nk,nk->n", chord, chord)
    is_line = np.abs(height) * 2.0 * _LINE_RADIUS <= chord_squared
    k = np.where(is_line, 1.0, chord_squared / np.where(is_line, 1.0, 2.0 * height))
    centre = point + k[:, None] * normal
    start_angle = np.arctan2(point[:, 1] - centre[:, 1], point[:, 0] - centre[:, 0])
    end_angle = np.arctan2(target[:, 1] - centre[:, 1], target[:, 0] - centre[:, 0])
    direction = np.sign(k)
    sweep = direction * np.mod(direction * (end_angle - start_angle), 2.0 * math.pi)
    return _Primitives(point, target, centre, np.abs(k), start_angle, sweep, is_line)


def _reversed(primitives: _Primitives) -> _Primitives:
    """The same arcs and lines run backwards."""
    return _Primitives(
        primitives.end,
        primitives.start,
        primitives.center,
        primitives.radius,
        primitives.start_angle + primitives.sweep,
        -primitives.sweep,
        primitives.is_line,
    )


def _biarcs(
    p0: FloatArray, t0: FloatArray, p1: FloatArray, t1: FloatArray
) -> tuple[_Primitives, _Primitives]:
    """
    Two tangent-continuous arcs P0 -> Pm -> P1 leaving P0 along t0 and reaching P1 along t1.

    Equal tangent lengths (v = P1 - P0, t = t0 + t1): d = |v|^2 / (v.t + sqrt((v.t)^2 + 2 (1 -
    t0.t1) |v|^2)) (m, the root of |v|^2 + 2 d v.t - 2 d^2 (1 - t0.t1) = 0 that is finite for
    parallel tangents), Pm = (P0 + d t0 + P1 - d t1) / 2. The second arc is built backwards from
    P1 along -t1 so that it ends exactly along t1: the chain is tangent-continuous at P1 too.
    """
    chord = p1 - p0
    both = t0 + t1
    vt = np.einsum("nk,nk->n", chord, both)
    vv = np.einsum("nk,nk->n", chord, chord)
    gap = 2.0 * (1.0 - np.einsum("nk,nk->n", t0, t1))
    d = vv / (vt + np.sqrt(vt**2 + gap * vv))
    joint = 0.5 * (p0 + d[:, None] * t0 + p1 - d[:, None] * t1)
    return _arcs_from(p0, t0, joint), _reversed(_arcs_from(p1, -t1, joint))


def _fit(
    curve: Callable[[FloatArray], tuple[FloatArray, FloatArray]],
    knots: FloatArray,
    tolerance: float,
    timing: Callable[[FloatArray, FloatArray, _Primitives, _Primitives], Any] | None,
    name: str,
) -> tuple[FloatArray, _Primitives, _Primitives, Any]:
    """
    Biarcs within ``tolerance`` of ``curve`` over the parameter intervals between ``knots``.

    ``curve(u)`` gives (points (N, 2) m, unit tangents (N, 2)). A piece [a, b] is accepted when
    the distance of the curve at _CHECK_SAMPLES parameters from its two arcs is <= _CHECK_MARGIN
    tolerance (and ``timing``, if given, accepts it: it returns (ok (N,) bool, data)); otherwise it
    is halved. Returns the piece starts (sorted), the first and second arcs, and the timing data.
    """
    low, high = knots[:-1], knots[1:]
    accepted: list[tuple[FloatArray, _Primitives, _Primitives, Any]] = []
    for _ in range(_MAX_LEVELS):
        p0, t0 = curve(low)
        p1, t1 = curve(high)
        first, second = _biarcs(p0, t0, p1, t1)
        fractions = np.linspace(0.0, 1.0, _CHECK_SAMPLES)
        u = low[:, None] + (high - low)[:, None] * fractions
        points = curve(u.ravel())[0].reshape(u.shape + (2,))
        error = np.minimum(first.distance(points), second.distance(points)).max(axis=1)
        ok = error <= _CHECK_MARGIN * tolerance
        data = None
        if timing is not None:
            timing_ok, data = timing(low, high, first, second)
            ok &= timing_ok
        if ok.any():
            accepted.append(
                (low[ok], _select(first, ok), _select(second, ok), _select_data(data, ok))
            )
        if ok.all():
            break
        middle = 0.5 * (low[~ok] + high[~ok])
        low, high = np.concatenate((low[~ok], middle)), np.concatenate((middle, high[~ok]))
        if sum(len(piece[0]) for piece in accepted) + len(low) > MAX_ARCS // 2:
            raise ValueError(
                f"{name}: the arc fit needs more than {MAX_ARCS} arcs; loosen tolerance (or "
                "speed_tolerance) or shrink the pattern"
            )
    else:
        raise ValueError(f"{name}: the arc fit did not converge; loosen tolerance")
    starts = np.concatenate([piece[0] for piece in accepted])
    order = np.argsort(starts)
    first = _concat([piece[1] for piece in accepted], order)
    second = _concat([piece[2] for piece in accepted], order)
    data = None
    if timing is not None:
        data = tuple(np.concatenate([piece[3][i] for piece in accepted])[order] for i in range(2))
    return starts[order], first, second, data


def _select(primitives: _Primitives, mask: Any) -> _Primitives:
    return _Primitives(*(getattr(primitives, f.name)[mask] for f in fields(_Primitives)))


def _select_data(data: Any, mask: Any) -> Any:
    return None if data is None else tuple(part[mask] for part in data)


def _concat(parts: list[_Primitives], order: Any) -> _Primitives:
    return _Primitives(
        *(np.concatenate([getattr(p, f.name) for p in parts])[order] for f in fields(_Primitives))
    )


def _segments(
    first: _Primitives,
    second: _Primitives,
    durations: tuple[FloatArray, FloatArray],
    label: str = "scan",
) -> list[Segment]:
    """Interleave the pieces' first and second arcs as ``label`` segments, durations in s."""
    segments: list[Segment] = []
    for index in range(len(first.radius)):
        for primitives, duration in ((first, durations[0]), (second, durations[1])):
            segments.append(_segment(primitives, index, float(duration[index]), label))
    return segments


def _segment(primitives: _Primitives, index: int, duration: float, label: str) -> Segment:
    if primitives.is_line[index]:
        start, end = primitives.start[index], primitives.end[index]
        return LineSegment(
            start=(float(start[0]), float(start[1])),
            end=(float(end[0]), float(end[1])),
            duration=duration,
            label=label,
        )
    return ArcSegment(
        center=(float(primitives.center[index, 0]), float(primitives.center[index, 1])),
        radius=float(primitives.radius[index]),
        start_angle=float(primitives.start_angle[index]),
        sweep=float(primitives.sweep[index]),
        duration=duration,
        label=label,
    )


# --- smooth turnarounds -----------------------------------------------------------------------

_GAUSS_NODES, _GAUSS_WEIGHTS = np.polynomial.legendre.leggauss(8)
_TURN_CELLS = 1024  # Hermite cells: their interpolation error is ~1e-19 m at 10 um
_TURN_PIECES = 32  # biarc pieces before halving
_SHAPE_SAMPLES = np.linspace(0.0, 1.0, 2049)


@dataclass(frozen=True)
class SmoothTurn:
    """
    A turnaround of length L (m) at constant ``speed`` (m/s) whose curvature is smooth.

    In its own frame it starts at (0, 0) heading +x and turns left by pi. With x = s / L and
    ``away`` = b >= 0 (rad):

        kappa(s) = ((pi + b) (1 - cos(2 pi x)) - b (1 - cos(4 pi x))) / L          (1/m)
        theta(s) = (pi + b) (x - sin(2 pi x) / (2 pi)) - b (x - sin(4 pi x) / (4 pi))

    Curvature and its slope are 0 at both ends, so the acceleration v^2 kappa rises from 0 and
    falls back to 0 (an arc steps it to v^2 / R), and nothing in it is faster than the second
    harmonic of the turn, 2 v / L (Hz). b > 4 / 3 turns away first (kappa < 0 near the ends),
    like the omega of arcs; kappa(L - s) = kappa(s), so theta(L - s) = pi - theta(s) and the turn
    ends where it started along the line, offset sideways by L integral_0^1 sin(theta) dx.
    """

    length: float
    away: float
    speed: float

    def heading(self, s: Any) -> FloatArray:
        """theta(s) (rad) at arc lengths s (m), clipped to [0, length]."""
        return _shape_heading(np.clip(np.asarray(s, dtype=float) / self.length, 0.0, 1.0),
                              self.away)

    @property
    def peak_acceleration(self) -> float:
        """Peak acceleration max v^2 |kappa| (m/s^2)."""
        return self.speed**2 * _shape_peak(self.away) / self.length

    @property
    def peak_jerk(self) -> float:
        """Peak jerk max v^3 |d kappa / ds| (m/s^3)."""
        x, b = _SHAPE_SAMPLES, self.away
        slope = (math.pi + b) * 2.0 * math.pi * np.sin(2.0 * math.pi * x) - b * 4.0 * math.pi * (
            np.sin(4.0 * math.pi * x)
        )
        return float(self.speed**3 * np.abs(slope).max() / self.length**2)

    def _cell_edges(self) -> FloatArray:
        return np.linspace(0.0, self.length, _TURN_CELLS + 1)

    def end_point(self) -> FloatArray:
        """The end (m), 8-point Gauss-Legendre on each cell (exact to ~1e-19 m)."""
        return self._cell_ends(self._cell_edges())[-1]

    def _cell_ends(self, edges: FloatArray) -> FloatArray:
        half = 0.5 * np.diff(edges)
        nodes = (edges[:-1] + half)[:, None] + half[:, None] * _GAUSS_NODES
        theta = self.heading(nodes)
        steps = np.stack(
            (
                (np.cos(theta) * _GAUSS_WEIGHTS).sum(axis=1) * half,
                (np.sin(theta) * _GAUSS_WEIGHTS).sum(axis=1) * half,
            ),
            axis=-1,
        )
        return np.vstack((np.zeros((1, 2)), np.cumsum(steps, axis=0)))

    def curve(self) -> Callable[[FloatArray], tuple[FloatArray, FloatArray]]:
        """
        The curve s -> (points (N, 2) m, unit tangents (N, 2)), as :func:`_fit` takes one.

        Points are cubic Hermite between the cell ends, with the exact tangents as slopes.
        """
        edges = self._cell_edges()
        points = self._cell_ends(edges)
        tangents = np.stack((np.cos(self.heading(edges)), np.sin(self.heading(edges))), -1)

        def curve(s: FloatArray) -> tuple[FloatArray, FloatArray]:
            s = np.clip(s, 0.0, self.length)
            cell = np.clip(np.searchsorted(edges, s, side="right") - 1, 0, len(edges) - 2)
            h = (edges[cell + 1] - edges[cell])[:, None]
            t = (s - edges[cell])[:, None] / h
            position = (
                (2 * t**3 - 3 * t**2 + 1) * points[cell]
                + (t**3 - 2 * t**2 + t) * h * tangents[cell]
                + (-2 * t**3 + 3 * t**2) * points[cell + 1]
                + (t**3 - t**2) * h * tangents[cell + 1]
            )
            theta = self.heading(s)
            return position, np.stack((np.cos(theta), np.sin(theta)), axis=-1)

        return curve


def _shape_heading(x: FloatArray, b: float) -> FloatArray:
    return (math.pi + b) * (x - np.sin(2.0 * math.pi * x) / (2.0 * math.pi)) - b * (
        x - np.sin(4.0 * math.pi * x) / (4.0 * math.pi)
    )


def _shape_offset(b: float) -> float:
    """integral_0^1 sin(theta(x)) dx: the sideways offset of a turn of length 1 (Gauss)."""
    edges = np.linspace(0.0, 1.0, 65)
    half = 0.5 * np.diff(edges)
    nodes = (edges[:-1] + half)[:, None] + half[:, None] * _GAUSS_NODES
    return float((np.sin(_shape_heading(nodes, b)) * _GAUSS_WEIGHTS * half[:, None]).sum())


def _shape_peak(b: float) -> float:
    """Peak curvature of the unit turn, max |kappa| L (1)."""
    x = _SHAPE_SAMPLES
    kappa = (math.pi + b) * (1.0 - np.cos(2.0 * math.pi * x))
    kappa -= b * (1.0 - np.cos(4.0 * math.pi * x))
    return float(np.abs(kappa).max())


def _bisect(function: Callable[[float], float], low: float, high: float) -> float:
    """The root of ``function`` in [low, high], where it changes sign (60 halvings)."""
    sign_low = function(low) > 0.0
    for _ in range(60):
        middle = 0.5 * (low + high)
        if (function(middle) > 0.0) == sign_low:
            low = middle
        else:
            high = middle
    return 0.5 * (low + high)


def _shape_peak_acceleration(b: float) -> float:
    """Peak v^2 kappa of the turn that spans the spacing, in units of v^2 / spacing (1)."""
    return _shape_peak(b) * _shape_offset(b)


@lru_cache(maxsize=1)
def _shape_branch() -> tuple[float, float]:
    """
    (b_peak, b_end): b_peak maximises the peak acceleration; at b_end the offset reaches 0.

    On (b_peak, b_end) the peak acceleration falls monotonically to 0 as the turn lengthens.
    """
    b_end = _bisect(_shape_offset, 0.0, 2.0 * math.pi)
    grid = np.linspace(0.0, b_end, 401)
    peaks = [_shape_peak_acceleration(float(b)) for b in grid]
    return float(grid[int(np.argmax(peaks))]), b_end


def smooth_turnaround(spacing: float, speed: float, max_acceleration: float) -> SmoothTurn:
    """
    The gentlest-needed smooth turnaround to the next raster line, ``spacing`` (m) to its left.

    A turn of shape b spans the spacing d when L = d / offset(b) (offset of the unit turn); its
    peak acceleration is then v^2 peak(b) offset(b) / d (m/s^2). That peaks at b_peak (0.73) and
    falls to 0 towards b_end (4.32, where the turn grows without bound), so b is the root on
    [b_peak, b_end) that puts the peak at ``max_acceleration``: the longest turn, hence the one
    with the least high-frequency content, that the bound allows (at a bound above every turn's
    peak: b_peak, the shortest on that branch). At 400 um/s and 1 um spacing: 0.32 m/s^2 gives
    b = 2.39, L = 5.53 um, 13.8 ms (an arc: 3.9 ms).
    """
    target = max_acceleration * spacing / speed**2
    b_peak, b_end = _shape_branch()
    if target >= _shape_peak_acceleration(b_peak):
        away = b_peak
    else:
        away = _bisect(lambda b: _shape_peak_acceleration(b) - target, b_peak, b_end)
    return SmoothTurn(spacing / _shape_offset(away), away, speed)


@lru_cache(maxsize=16)
def _fitted_turn(turn: SmoothTurn) -> tuple[Segment, ...]:
    """The turn as biarcs within DEFAULT_TOLERANCE in its own frame, labelled "turnaround"."""
    knots = np.linspace(0.0, turn.length, _TURN_PIECES + 1)
    _, first, second, _ = _fit(turn.curve(), knots, DEFAULT_TOLERANCE, None, "raster turnaround")
    durations = (first.length / turn.speed, second.length / turn.speed)
    return tuple(_segments(first, second, durations, "turnaround"))


def _placed(
    segments: tuple[Segment, ...], origin: FloatArray, heading: float, left: bool
) -> list[Segment]:
    """Segments of a left turn's own frame, mirrored if not ``left``, turned by heading, moved."""
    mirror = 1.0 if left else -1.0
    cos, sin = math.cos(heading), math.sin(heading)

    def place(point: Point) -> Point:
        x, y = point[0], mirror * point[1]
        return (float(origin[0] + cos * x - sin * y), float(origin[1] + sin * x + cos * y))

    placed: list[Segment] = []
    for segment in segments:
        if isinstance(segment, LineSegment):
            placed.append(replace(segment, start=place(segment.start), end=place(segment.end)))
        else:
            placed.append(
                replace(
                    segment,
                    center=place(segment.center),
                    start_angle=mirror * segment.start_angle + heading,
                    sweep=mirror * segment.sweep,
                )
            )
    return placed


# --- the scans --------------------------------------------------------------------------------


def _spiral_curve(params: SpiralParams) -> Callable[[FloatArray], tuple[FloatArray, FloatArray]]:
    """
    C(theta) = c + a theta (cos(s theta), sin(s theta)), s = direction (m).

    dC/dtheta = a (cos(s theta), sin(s theta)) + a theta s (-sin(s theta), cos(s theta)).
    """
    a, sign, centre = params.a, params.direction, np.asarray(params.center)

    def curve(theta: FloatArray) -> tuple[FloatArray, FloatArray]:
        radial = np.stack((np.cos(sign * theta), np.sin(sign * theta)), axis=-1)
        derivative = a * radial + (a * theta * sign)[:, None] * _left(radial)
        tangent = derivative / np.hypot(derivative[:, 0], derivative[:, 1])[:, None]
        return centre + (a * theta)[:, None] * radial, tangent

    return curve


def _spiral_lead_points(params: SpiralParams) -> tuple[FloatArray, FloatArray]:
    curve = _spiral_curve(params)
    start, start_tangent = curve(np.array([params.inner_radius / params.a]))
    end, end_tangent = curve(np.array([params.outer_radius / params.a]))
    return (
        start[0] - params.lead_length * start_tangent[0],
        end[0] + params.lead_length * end_tangent[0],
    )


def _spiral_scan(params: SpiralParams) -> list[Segment]:
    curve = _spiral_curve(params)
    theta0, theta1 = params.inner_radius / params.a, params.outer_radius / params.a
    count = max(4, math.ceil((theta1 - theta0) / (math.pi / 8)))
    knots = np.linspace(theta0, theta1, count + 1)
    _, first, second, _ = _fit(curve, knots, params.tolerance, None, "spiral")
    durations = (first.length / params.speed, second.length / params.speed)
    scan = _segments(first, second, durations)
    (start, end), (start_tangent, end_tangent) = curve(np.array([theta0, theta1]))
    return _with_leads(
        scan, start, start_tangent, params.speed, end, end_tangent, params.speed,
        params.lead_length,
    )


def _lissajous_scan(params: LissajousParams) -> list[Segment]:
    """
    Biarcs of the Lissajous figure with the true time law.

    A piece [t_a, t_b] is split at the joint: t_m is where the true length from t_a reaches the
    share L1 / (L1 + L2) of the piece's true length (trapezoidal in |C'(t)|); arc 1 lasts
    t_m - t_a and runs at v1 = L1 / (t_m - t_a), arc 2 lasts t_b - t_m. The piece is accepted when
    max |v_i / |C'(t)| - 1| <= _CHECK_MARGIN speed_tolerance at the check samples of its arc.
    """

    def curve(t: FloatArray) -> tuple[FloatArray, FloatArray]:
        return params.position(t), params.tangent(t)

    def timing(
        low: FloatArray, high: FloatArray, first: _Primitives, second: _Primitives
    ) -> tuple[Any, tuple[FloatArray, FloatArray]]:
        samples = 4 * _CHECK_SAMPLES
        fractions = np.linspace(0.0, 1.0, samples)
        t = low[:, None] + (high - low)[:, None] * fractions
        speed = np.hypot(*params.velocity(t.ravel()).T).reshape(t.shape)
        steps = 0.5 * (speed[:, 1:] + speed[:, :-1]) * np.diff(t, axis=1)
        walked = np.concatenate((np.zeros((len(low), 1)), np.cumsum(steps, axis=1)), axis=1)
        length1, length2 = first.length, second.length
        share = walked[:, -1] * length1 / (length1 + length2)
        # Linear interpolation of t at walked = share, row by row (walked rises along each row).
        after = np.clip(np.sum(walked < share[:, None], axis=1), 1, samples - 1)
        rows = np.arange(len(low))
        w0, w1 = walked[rows, after - 1], walked[rows, after]
        weight = (share - w0) / np.where(w1 > w0, w1 - w0, 1.0)
        joint = t[rows, after - 1] + weight * (t[rows, after] - t[rows, after - 1])
        duration1, duration2 = joint - low, high - joint
        valid = (duration1 > 0.0) & (duration2 > 0.0)
        v1 = length1 / np.where(valid, duration1, 1.0)
        v2 = length2 / np.where(valid, duration2, 1.0)
        commanded = np.where(t <= joint[:, None], v1[:, None], v2[:, None])
        error = np.abs(commanded / speed - 1.0).max(axis=1)
        return valid & (error <= _CHECK_MARGIN * params.speed_tolerance), (duration1, duration2)

    p, q = params.ratio
    duration = params.periods * params.period
    knots = _lissajous_knots(params, duration, 16 * (p + q) * params.periods)
    _, first, second, durations = _fit(curve, knots, params.tolerance, timing, "lissajous")
    scan = _segments(first, second, durations)
    ends = np.array([0.0, duration])
    (start, end), (start_tangent, end_tangent) = curve(ends)
    start_speed, end_speed = np.hypot(*params.velocity(ends).T)
    return _with_leads(
        scan, start, start_tangent, float(start_speed), end, end_tangent, float(end_speed),
        params.lead_length,
    )


def _lissajous_knots(params: LissajousParams, duration: float, floor: int) -> FloatArray:
    """
    Piece boundaries spaced for the speed tolerance, so few pieces need halving.

    An arc at its mean speed deviates from the true speed by about |d ln v / dt| / 2 times its
    duration, so a piece (two arcs) may last about c speed_tolerance / |d ln v / dt|; c = 3.0 is
    just below where most pieces fail the check (3.2 for the default figure) and get halved. The
    knots equidistribute the density |d ln v / dt| / (c speed_tolerance) + floor / duration (1/s)
    over [0, duration], with d ln v / dt = v.a / |v|^2 and a = -(2 pi f)^2 (C - center).
    """
    t = np.linspace(0.0, duration, 64 * floor + 1)
    velocity = params.velocity(t)
    w = 2.0 * math.pi * np.array([params.frequency_x, params.frequency_y])
    acceleration = -(w**2) * (params.position(t) - np.asarray(params.center))
    log_rate = np.abs(np.einsum("nk,nk->n", velocity, acceleration)) / np.einsum(
        "nk,nk->n", velocity, velocity
    )
    density = log_rate / (3.0 * params.speed_tolerance) + floor / duration
    steps = 0.5 * (density[1:] + density[:-1]) * np.diff(t)
    total = np.concatenate(([0.0], np.cumsum(steps)))
    count = max(8, math.ceil(total[-1]))
    if 2 * count > MAX_ARCS:
        raise ValueError(
            f"lissajous: the arc fit needs more than {MAX_ARCS} arcs (about {2 * count}); loosen "
            "speed_tolerance, run fewer periods or lower the frequency ratio"
        )
    knots = np.interp(np.linspace(0.0, total[-1], count + 1), total, t)
    knots[0], knots[-1] = 0.0, duration
    return knots


_BUILDERS: dict[str, Callable[[Any], list[Segment]]] = {
    "raster": _raster_scan,
    "spiral": _spiral_scan,
    "lissajous": _lissajous_scan,
}


def build_scan(name: str, params: ScanParams | None = None, t0: float = 0.0) -> ContourPath:
    """
    The scan ``name`` (one of SCANS) started at absolute time t0 (s).

    Segments: approach (smooth line rest -> lead-in start, approach_duration), lead-in
    ("approach"), the scan ("scan", raster turnarounds "turnaround"), lead-out ("approach").
    ``params`` defaults to the scan's dataclass defaults and must be that scan's dataclass.
    """
    if name not in SCANS:
        raise ValueError(f"unknown scan {name!r}; valid names are {SCANS}")
    if params is None:
        params = SCAN_PARAMS[name]()
    if not isinstance(params, SCAN_PARAMS[name]):
        raise ValueError(
            f"{name} needs {SCAN_PARAMS[name].__name__}, got {type(params).__name__}"
        )
    scan = _BUILDERS[name](params)
    _check_box(name, *_extent(scan), params.sensor_range)
    if params.rest == scan[0].start_point:
        raise ValueError(
            f"{name}: rest {params.rest} is where the scan starts, so the approach would not "
            "move; move rest"
        )
    approach = LineSegment(
        start=params.rest,
        end=scan[0].start_point,
        duration=params.approach_duration,
        label="approach",
        profile="smooth",
    )
    return ContourPath([approach, *scan], t0)
