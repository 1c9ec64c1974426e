# SPDX-License-Identifier: Apache-2.0
"""
Time-parameterised planar paths: line, arc and dwell segments, sampling and exact distance.

Conventions (docs/architecture.md): SI units (m, s, rad), points are the last axis of size 2,
the tangent is the unit direction of motion, the normal is the tangent rotated by +90 deg and the
signed curvature is > 0 when the path turns left (counter-clockwise arcs).

A segment of duration T started at time t_i is traversed as

    tau = (t - t_i) / T  in [0, 1]     (normalised time, 1)
    s   = s(tau)         in [0, 1]     (normalised arc progress, given by the speed profile)

so the path speed is |dP/ds| * (ds/dtau) / T  (m/s).

Time laws s(tau) of a line or arc (its ``profile``): ``constant`` and ``smooth`` are closed forms
(:func:`profile_progress`); ``planned`` is a feed-rate planner's jerk-limited speed profile held
by the segment as a :class:`SpeedPlan` (piecewise-constant jerk along the arc length, exact
piecewise polynomials; :mod:`ccc_paths.planner` makes them).
"""

from __future__ import annotations

from collections.abc import Collection, Mapping, Sequence
from dataclasses import dataclass
import math
from typing import Any, ClassVar, get_args, Literal, Optional, Union

import numpy as np
import numpy.typing as npt

Profile = Literal["constant", "smooth"]
PROFILES: tuple[str, ...] = get_args(Profile)
#: The time law of a segment holding a SpeedPlan (not a preset profile: it needs the plan).
PLANNED = "planned"
SegmentProfile = Literal["constant", "smooth", "planned"]
SEGMENT_PROFILES: tuple[str, ...] = get_args(SegmentProfile)
#: Relative mismatch allowed between a SpeedPlan's integrated length/duration and its segment's
#: (plus PLAN_LENGTH_FLOOR m: rounding of a plan cut from a longer one, on a pm-short segment).
PLAN_TOLERANCE = 1e-9
PLAN_LENGTH_FLOOR = 1e-15
DEFAULT_RAMP_FRACTION = 0.2
#: Segment labels scored as contour: the presets' "line" and "circle", a program's feed moves
#: ("contour", G1/G2/G3) and a scan's lines ("scan"); approach, "rapid" (G0), "turnaround" and
#: "dwell" segments are run but not scored.
SCORED_LABELS = ("line", "circle", "contour", "scan")
PATH_FORMAT = "ccc_path/1"
CONTINUITY_TOLERANCE = 1e-12  # m: positions of consecutive segments must meet this closely

FloatArray = npt.NDArray[np.float64]
Point = tuple[float, float]


def finite_number(value: Any, what: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{what} must be a real number, got {value!r}")
    number = float(value)
    if not math.isfinite(number):
        raise ValueError(f"{what} must be finite, got {number!r}")
    return number


def point_pair(value: Any, what: str) -> Point:
    try:
        components = list(value)
    except TypeError:
        raise ValueError(f"{what} must be a pair (x, y) of numbers in m, got {value!r}") from None
    if len(components) != 2:
        raise ValueError(
            f"{what} must be a pair (x, y) of numbers in m, got {len(components)} values"
        )
    return (
        finite_number(components[0], f"{what}[0] (x)"),
        finite_number(components[1], f"{what}[1] (y)"),
    )


def positive_number(value: Any, what: str) -> float:
    number = finite_number(value, what)
    if number <= 0.0:
        raise ValueError(f"{what} must be > 0, got {number!r}")
    return number


def _check_label(label: Any, kind: str) -> None:
    if not isinstance(label, str) or not label:
        raise ValueError(f"{kind} label must be a non-empty string, got {label!r}")


def _check_profile(profile: Any, ramp_fraction: Any, what: str) -> float:
    if profile not in SEGMENT_PROFILES:
        raise ValueError(f"{what}: profile must be one of {SEGMENT_PROFILES}, got {profile!r}")
    ramp = finite_number(ramp_fraction, f"{what}: ramp_fraction")
    if not 0.0 < ramp <= 0.5:
        raise ValueError(
            f"{what}: ramp_fraction must be in (0, 0.5] (fraction of the duration per blend), got "
            f"{ramp!r}"
        )
    return ramp


def profile_progress(
    tau: npt.ArrayLike, profile: Profile, ramp_fraction: npt.ArrayLike = DEFAULT_RAMP_FRACTION
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """
    Normalised arc progress s(tau) and its derivatives ds/dtau, d2s/dtau2 (all dimensionless).

    tau is clipped to [0, 1]; s(0) = 0, s(1) = 1 for both profiles.

    ``constant`` (the paper: uniform speed, the velocity steps at the segment ends):

        s = tau,   ds/dtau = 1,   d2s/dtau2 = 0

    ``smooth`` (cruise at constant speed between two minimum-jerk blends of width r =
    ramp_fraction, 0 < r <= 0.5, at each end; starts and ends at rest with continuous acceleration,
    the duration is preserved). With the quintic smoothstep h(u) = 10u^3 - 15u^4 + 6u^5, its
    integral H(u) = 2.5u^4 - 3u^5 + u^6 (H(1) = 1/2), h'(u) = 30u^2 (1 - u)^2, and the cruise speed
    V = 1 / (1 - r) (so that the blends plus the cruise cover s = 1):

        tau <= r (u = tau / r):  s = V r H(u)         ds/dtau = V h(u)  d2s/dtau2 = V h'(u) / r
        r < tau < 1 - r:         s = V (tau - r / 2)  ds/dtau = V       d2s/dtau2 = 0
        tau >= 1 - r (mirror):   s = 1 - s(1 - tau)   ds/dtau = ds/dtau(1 - tau)
                                                      d2s/dtau2 = -d2s/dtau2(1 - tau)

    ds/dtau and d2s/dtau2 are 0 at tau = 0 and tau = 1 and continuous everywhere (the jerk is not).
    """
    tau_clipped = np.clip(np.asarray(tau, dtype=float), 0.0, 1.0)
    if profile == "constant":
        return tau_clipped.copy(), np.ones_like(tau_clipped), np.zeros_like(tau_clipped)
    if profile != "smooth":
        raise ValueError(f"profile must be one of {PROFILES}, got {profile!r}")
    ramp = np.broadcast_to(np.asarray(ramp_fraction, dtype=float), tau_clipped.shape)
    if np.any(~((ramp > 0.0) & (ramp <= 0.5))):
        raise ValueError("ramp_fraction must be in (0, 0.5] (fraction of the duration per blend)")
    cruise_speed = 1.0 / (1.0 - ramp)
    mirrored = tau_clipped > 0.5
    # The profile is point-symmetric about tau = 1/2, so evaluate the first half and mirror.
    half_tau = np.where(mirrored, 1.0 - tau_clipped, tau_clipped)
    u = np.minimum(half_tau / ramp, 1.0)
    in_blend = half_tau < ramp
    blend_s = cruise_speed * ramp * u**4 * (2.5 - 3.0 * u + u**2)
    blend_ds = cruise_speed * u**3 * (10.0 - 15.0 * u + 6.0 * u**2)
    blend_dds = cruise_speed * 30.0 * u**2 * (1.0 - u) ** 2 / ramp
    half_s = np.where(in_blend, blend_s, cruise_speed * (half_tau - 0.5 * ramp))
    half_ds = np.where(in_blend, blend_ds, cruise_speed)
    half_dds = np.where(in_blend, blend_dds, 0.0)
    s = np.where(mirrored, 1.0 - half_s, half_s)
    dds = np.where(mirrored, -half_dds, half_dds)
    return s, half_ds, dds


@dataclass(frozen=True)
class SpeedPlan:
    """
    A segment's planned speed along its arc length: pieces of constant jerk (an S-curve).

    From the entry state (arc length s = 0, speed v = entry_speed m/s, acceleration along the path
    a = entry_acceleration m/s^2), piece k lasts T_k s with constant jerk j_k m/s^3; with
    dt = t - t_k in [0, T_k] (t_k = T_0 + ... + T_(k-1)):

        a(t) = a_k + j_k dt                                        (m/s^2)
        v(t) = v_k + a_k dt + j_k dt^2 / 2                         (m/s)
        s(t) = s_k + v_k dt + a_k dt^2 / 2 + j_k dt^3 / 6          (m)

    and piece k + 1 starts from the end state of piece k. The speed never goes negative (checked,
    to a relative 1e-9 of the peak speed), so s(t) is monotonic. A segment with profile
    "planned" maps it to its normalised progress with A = s(T), the plan's length:

        s(tau) = s(tau T) / A,  ds/dtau = v T / A,  d2s/dtau2 = a T^2 / A.
    """

    entry_speed: float
    pieces: tuple[tuple[float, float], ...]
    entry_acceleration: float = 0.0

    def __post_init__(self) -> None:
        speed = finite_number(self.entry_speed, "SpeedPlan: entry_speed (m/s)")
        if speed < 0.0:
            raise ValueError(f"SpeedPlan: entry_speed must be >= 0 m/s, got {speed!r}")
        acceleration = finite_number(
            self.entry_acceleration, "SpeedPlan: entry_acceleration (m/s^2)"
        )
        try:
            raw = list(self.pieces)
        except TypeError:
            raise ValueError(
                "SpeedPlan: pieces must be a list of (duration s, jerk m/s^3), got "
                f"{self.pieces!r}"
            ) from None
        if not raw:
            raise ValueError("SpeedPlan: pieces must not be empty")
        pieces = []
        for k, piece in enumerate(raw):
            what = f"SpeedPlan: piece {k}"
            try:
                duration, jerk = piece
            except (TypeError, ValueError):
                raise ValueError(
                    f"{what} must be a pair (duration s, jerk m/s^3), got {piece!r}"
                ) from None
            pieces.append(
                (
                    positive_number(duration, f"{what}: duration (s)"),
                    finite_number(jerk, f"{what}: jerk (m/s^3)"),
                )
            )
        object.__setattr__(self, "entry_speed", speed)
        object.__setattr__(self, "entry_acceleration", acceleration)
        object.__setattr__(self, "pieces", tuple(pieces))
        t, s, v, a = [0.0], [0.0], [speed], [acceleration]
        lowest = peak = speed
        for duration, jerk in pieces:
            t0, s0, v0, a0 = t[-1], s[-1], v[-1], a[-1]
            t.append(t0 + duration)
            s.append(s0 + v0 * duration + a0 * duration**2 / 2 + jerk * duration**3 / 6)
            v.append(v0 + a0 * duration + jerk * duration**2 / 2)
            a.append(a0 + jerk * duration)
            lowest, peak = min(lowest, v[-1]), max(peak, abs(v[-1]))
            # The speed is a parabola in dt: its vertex may lie inside the piece.
            if jerk != 0.0 and 0.0 < -a0 / jerk < duration:
                lowest = min(lowest, v0 - a0**2 / (2.0 * jerk))
        if lowest < -PLAN_TOLERANCE * peak:
            raise ValueError(
                f"SpeedPlan: the speed goes negative ({lowest!r} m/s); a plan moves forward only"
            )
        if not s[-1] > 0.0:
            raise ValueError(f"SpeedPlan: the plan covers no distance (s(T) = {s[-1]!r} m)")
        object.__setattr__(self, "_table", (np.array(t), np.array(s), np.array(v), np.array(a)))

    @property
    def duration(self) -> float:
        """Sum of the piece durations (s)."""
        return float(self._table[0][-1])  # type: ignore[attr-defined]

    @property
    def length(self) -> float:
        """Arc length covered s(T) (m)."""
        return float(self._table[1][-1])  # type: ignore[attr-defined]

    @property
    def exit_speed(self) -> float:
        """v(T) (m/s)."""
        return float(self._table[2][-1])  # type: ignore[attr-defined]

    @property
    def exit_acceleration(self) -> float:
        """a(T) (m/s^2)."""
        return float(self._table[3][-1])  # type: ignore[attr-defined]

    def boundaries(self) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """Piece start times t_k (s), s_k (m), v_k (m/s), a_k (m/s^2), shape (K + 1,) each."""
        table = self._table  # type: ignore[attr-defined]
        return table[0].copy(), table[1].copy(), table[2].copy(), table[3].copy()

    def evaluate(self, t: npt.ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """Arc length s (m), v (m/s), a (m/s^2), jerk (m/s^3) at local times t (s) in [0, T]."""
        _, jerk, position, speed, acceleration = _plan_pieces(self, t)
        return position, speed, acceleration, jerk

    def to_dict(self) -> dict[str, Any]:
        """{"entry_speed", "entry_acceleration", "pieces": [[duration, jerk], ...]}."""
        return {
            "entry_speed": self.entry_speed,
            "entry_acceleration": self.entry_acceleration,
            "pieces": [list(piece) for piece in self.pieces],
        }

    @classmethod
    def from_dict(cls, data: Any, what: str = "plan") -> SpeedPlan:
        """Inverse of to_dict; ValueError naming the wrong field."""
        if not isinstance(data, Mapping):
            raise ValueError(f"{what} must be a mapping, got {type(data).__name__}")
        allowed = {"entry_speed", "entry_acceleration", "pieces"}
        unknown = sorted(set(data) - allowed)
        if unknown:
            raise ValueError(f"{what}: unknown field(s) {unknown}; allowed: {sorted(allowed)}")
        missing = [name for name in ("entry_speed", "pieces") if name not in data]
        if missing:
            raise ValueError(f"{what}: missing field(s) {missing}")
        pieces = data["pieces"]
        if not isinstance(pieces, Sequence) or isinstance(pieces, (str, bytes)):
            raise ValueError(f"{what}: field 'pieces' must be a list of [duration s, jerk m/s^3]")
        return cls(
            entry_speed=data["entry_speed"],
            pieces=tuple(tuple(piece) for piece in pieces),  # type: ignore[arg-type]
            entry_acceleration=data.get("entry_acceleration", 0.0),
        )


def _plan_pieces(
    plan: SpeedPlan, t: npt.ArrayLike
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
    """(t, jerk, s, v, a) of one plan at local times t (s), clipped to [0, T]."""
    starts, s0, v0, a0 = plan._table  # type: ignore[attr-defined]
    times = np.clip(np.asarray(t, dtype=float), 0.0, starts[-1])
    piece = np.clip(np.searchsorted(starts, times, side="right") - 1, 0, len(plan.pieces) - 1)
    jerk = np.array([j for _, j in plan.pieces])[piece]
    dt = times - starts[piece]
    acceleration = a0[piece] + jerk * dt
    speed = v0[piece] + a0[piece] * dt + jerk * dt**2 / 2
    position = s0[piece] + v0[piece] * dt + a0[piece] * dt**2 / 2 + jerk * dt**3 / 6
    return times, jerk, position, speed, acceleration


def _check_plan(
    plan: Any, profile: str, duration: float, length: float, what: str
) -> Optional[SpeedPlan]:
    if profile != PLANNED:
        if plan is not None:
            raise ValueError(f"{what}: a plan needs profile {PLANNED!r}, got profile {profile!r}")
        return None
    if isinstance(plan, Mapping):
        plan = SpeedPlan.from_dict(plan, f"{what}: plan")
    if not isinstance(plan, SpeedPlan):
        raise ValueError(f"{what}: profile {PLANNED!r} needs a SpeedPlan, got {plan!r}")
    if abs(plan.duration - duration) > PLAN_TOLERANCE * duration:
        raise ValueError(
            f"{what}: the plan lasts {plan.duration!r} s but the segment {duration!r} s"
        )
    if abs(plan.length - length) > PLAN_TOLERANCE * length + PLAN_LENGTH_FLOOR:
        raise ValueError(
            f"{what}: the plan covers {plan.length!r} m but the segment is {length!r} m long"
        )
    return plan


@dataclass(frozen=True)
class LineSegment:
    """
    Straight line P(s) = start + s (end - start), s = s(tau) from the speed profile (m).

    Velocity dP/dt = (end - start) (ds/dtau) / T, acceleration (end - start) (d2s/dtau2) / T^2;
    tangent (end - start) / |end - start|, curvature 0. ``plan``: the SpeedPlan of profile
    "planned" (None otherwise).
    """

    start: Point
    end: Point
    duration: float
    label: str
    profile: SegmentProfile = "constant"
    ramp_fraction: float = DEFAULT_RAMP_FRACTION
    plan: Optional[SpeedPlan] = None

    kind: ClassVar[str] = "line"

    def __post_init__(self) -> None:
        _check_label(self.label, "LineSegment")
        what = f"LineSegment {self.label!r}"
        object.__setattr__(self, "start", point_pair(self.start, f"{what}: start"))
        object.__setattr__(self, "end", point_pair(self.end, f"{what}: end"))
        object.__setattr__(
            self, "duration", positive_number(self.duration, f"{what}: duration (s)")
        )
        object.__setattr__(
            self, "ramp_fraction", _check_profile(self.profile, self.ramp_fraction, what)
        )
        if self.start == self.end:
            raise ValueError(
                f"{what}: start and end coincide at {self.start}; use a DwellSegment to hold a "
                "point"
            )
        object.__setattr__(
            self, "plan", _check_plan(self.plan, self.profile, self.duration, self.length, what)
        )

    @property
    def start_point(self) -> Point:
        return self.start

    @property
    def end_point(self) -> Point:
        return self.end

    @property
    def length(self) -> float:
        """|end - start| (m)."""
        return math.hypot(self.end[0] - self.start[0], self.end[1] - self.start[1])


@dataclass(frozen=True)
class ArcSegment:
    """
    Circular arc P(s) = center + radius (cos phi, sin phi), phi = start_angle + sweep s (m, rad).

    sweep > 0 runs counter-clockwise; |sweep| may exceed 2 pi (4 full circles: sweep = 8 pi).
    Velocity dP/dt = radius sweep (ds/dtau) / T (-sin phi, cos phi); acceleration radius [sweep
    (d2s/dtau2) / T^2 (-sin phi, cos phi) - (sweep (ds/dtau) / T)^2 (cos phi, sin phi)]; tangent
    sign(sweep) (-sin phi, cos phi); signed curvature sign(sweep) / radius (1/m). ``plan``: the
    SpeedPlan of profile "planned" (None otherwise), over the arc length radius |sweep|.
    """

    center: Point
    radius: float
    start_angle: float
    sweep: float
    duration: float
    label: str
    profile: SegmentProfile = "constant"
    ramp_fraction: float = DEFAULT_RAMP_FRACTION
    plan: Optional[SpeedPlan] = None

    kind: ClassVar[str] = "arc"

    def __post_init__(self) -> None:
        _check_label(self.label, "ArcSegment")
        what = f"ArcSegment {self.label!r}"
        object.__setattr__(self, "center", point_pair(self.center, f"{what}: center"))
        object.__setattr__(self, "radius", positive_number(self.radius, f"{what}: radius (m)"))
        object.__setattr__(
            self, "start_angle", finite_number(self.start_angle, f"{what}: start_angle (rad)")
        )
        object.__setattr__(self, "sweep", finite_number(self.sweep, f"{what}: sweep (rad)"))
        object.__setattr__(
            self, "duration", positive_number(self.duration, f"{what}: duration (s)")
        )
        object.__setattr__(
            self, "ramp_fraction", _check_profile(self.profile, self.ramp_fraction, what)
        )
        if self.sweep == 0.0:
            raise ValueError(
                f"{what}: sweep must be non-zero (> 0 counter-clockwise, < 0 clockwise)"
            )
        object.__setattr__(
            self, "plan", _check_plan(self.plan, self.profile, self.duration, self.length, what)
        )

    def point_at_angle(self, angle: float) -> Point:
        """Center + radius (cos angle, sin angle) (m)."""
        return (
            self.center[0] + self.radius * math.cos(angle),
            self.center[1] + self.radius * math.sin(angle),
        )

    @property
    def start_point(self) -> Point:
        return self.point_at_angle(self.start_angle)

    @property
    def end_point(self) -> Point:
        return self.point_at_angle(self.start_angle + self.sweep)

    @property
    def length(self) -> float:
        """Arc length radius |sweep| (m)."""
        return self.radius * abs(self.sweep)

    @property
    def is_full_circle(self) -> bool:
        """|sweep| >= 2 pi: the arc covers its whole circle."""
        return abs(self.sweep) >= 2.0 * math.pi


@dataclass(frozen=True)
class DwellSegment:
    """
    Hold P = point for the duration (velocity and acceleration 0, curvature 0).

    Its tangent is borrowed from the path: the tangent at the start of the next line/arc segment,
    or at the end of the previous one if none follows, so cross-coupling during a dwell is oriented
    like the coming move.
    """

    point: Point
    duration: float
    label: str

    kind: ClassVar[str] = "dwell"
    profile: ClassVar[Profile] = "constant"

    def __post_init__(self) -> None:
        _check_label(self.label, "DwellSegment")
        what = f"DwellSegment {self.label!r}"
        object.__setattr__(self, "point", point_pair(self.point, f"{what}: point"))
        object.__setattr__(
            self, "duration", positive_number(self.duration, f"{what}: duration (s)")
        )

    @property
    def start_point(self) -> Point:
        return self.point

    @property
    def end_point(self) -> Point:
        return self.point


Segment = Union[LineSegment, ArcSegment, DwellSegment]
_SEGMENT_TYPES = (LineSegment, ArcSegment, DwellSegment)


def _line_tangent(segment: LineSegment) -> FloatArray:
    direction = np.subtract(segment.end, segment.start)
    return direction / np.hypot(direction[0], direction[1])


def _arc_tangent(segment: ArcSegment, angle: float) -> FloatArray:
    return math.copysign(1.0, segment.sweep) * np.array([-math.sin(angle), math.cos(angle)])


def _entry_tangent(segment: LineSegment | ArcSegment) -> FloatArray:
    if isinstance(segment, LineSegment):
        return _line_tangent(segment)
    return _arc_tangent(segment, segment.start_angle)


def _exit_tangent(segment: LineSegment | ArcSegment) -> FloatArray:
    if isinstance(segment, LineSegment):
        return _line_tangent(segment)
    return _arc_tangent(segment, segment.start_angle + segment.sweep)


@dataclass(frozen=True)
class PathSample:
    """
    The path at N times.

    T (N,) s, position/velocity/acceleration (N, 2) in m, m/s, m/s^2, unit tangent (N, 2), signed
    curvature (N,) 1/m (0 on lines and dwells), segment_index (N,) int.
    """

    t: FloatArray
    position: FloatArray
    velocity: FloatArray
    acceleration: FloatArray
    tangent: FloatArray
    curvature: FloatArray
    segment_index: npt.NDArray[np.int64]


_KIND_LINE, _KIND_ARC, _KIND_DWELL = 0, 1, 2


class ContourPath:
    """
    A continuous sequence of segments started at absolute time t0 (s).

    Segment i runs over [segment_times[i], segment_times[i + 1]); the final instant belongs to the
    last segment. Before t0 the path holds its first point, after the end its last point, with zero
    velocity and acceleration and the tangent/curvature of the first/last segment at that point.
    """

    def __init__(self, segments: Sequence[Segment], t0: float = 0.0) -> None:
        segments = tuple(segments)
        if not segments:
            raise ValueError("a ContourPath needs at least one segment")
        for index, segment in enumerate(segments):
            if not isinstance(segment, _SEGMENT_TYPES):
                raise ValueError(
                    f"segment {index} must be a LineSegment, ArcSegment or DwellSegment, got "
                    f"{type(segment).__name__}"
                )
        for index in range(1, len(segments)):
            previous_end = segments[index - 1].end_point
            start = segments[index].start_point
            gap = math.hypot(start[0] - previous_end[0], start[1] - previous_end[1])
            if gap > CONTINUITY_TOLERANCE:
                raise ValueError(
                    f"segment {index} ({segments[index].label!r}) starts {gap * 1e9:.6g} nm away "
                    "from the end of "
                    f"segment {index - 1} ({segments[index - 1].label!r}); consecutive segments "
                    "must meet "
                    f"within {CONTINUITY_TOLERANCE * 1e9:g} nm"
                )
        if not any(not isinstance(segment, DwellSegment) for segment in segments):
            raise ValueError(
                "a ContourPath needs at least one line or arc segment: a dwell borrows its "
                "tangent from one"
            )
        self._segments: tuple[Segment, ...] = segments
        self._t0 = finite_number(t0, "t0 (s)")
        durations = np.array([segment.duration for segment in segments])
        self._segment_times = self._t0 + np.concatenate(([0.0], np.cumsum(durations)))
        self._build_tables()

    def _build_tables(self) -> None:
        """Per-segment parameter arrays, so sample() gathers by segment index, not a loop."""
        count = len(self._segments)
        self._kind = np.empty(count, dtype=np.int64)
        self._origin = np.zeros((count, 2))  # line start or dwell point
        self._delta = np.zeros((count, 2))  # line end - start
        self._center = np.zeros((count, 2))
        self._radius = np.ones(count)
        self._start_angle = np.zeros(count)
        self._sweep = np.zeros(count)
        self._smooth = np.zeros(count, dtype=bool)
        self._ramp = np.full(count, DEFAULT_RAMP_FRACTION)
        self._fixed_tangent = np.zeros((count, 2))  # lines and dwells
        self._duration = np.array([segment.duration for segment in self._segments])
        moving = [
            i for i, segment in enumerate(self._segments) if not isinstance(segment, DwellSegment)
        ]
        # A dwell borrows the tangent of the next moving segment (else the previous one): found by
        # bisection, so a program with many dwells is not quadratic in its length.
        moving_index = np.asarray(moving, dtype=np.int64)
        self._planned = np.zeros(count, dtype=bool)
        plan_tables: list[tuple[int, SpeedPlan]] = []
        for index, segment in enumerate(self._segments):
            if isinstance(segment, LineSegment):
                self._kind[index] = _KIND_LINE
                self._origin[index] = segment.start
                self._delta[index] = np.subtract(segment.end, segment.start)
                self._fixed_tangent[index] = _line_tangent(segment)
            elif isinstance(segment, ArcSegment):
                self._kind[index] = _KIND_ARC
                self._center[index] = segment.center
                self._radius[index] = segment.radius
                self._start_angle[index] = segment.start_angle
                self._sweep[index] = segment.sweep
            else:
                self._kind[index] = _KIND_DWELL
                self._origin[index] = segment.point
                after = int(np.searchsorted(moving_index, index, side="right"))
                if after < len(moving):
                    entry = self._segments[moving[after]]
                    self._fixed_tangent[index] = _entry_tangent(entry)  # type: ignore[arg-type]
                else:
                    exit_ = self._segments[moving[-1]]
                    self._fixed_tangent[index] = _exit_tangent(exit_)  # type: ignore[arg-type]
            if not isinstance(segment, DwellSegment):
                self._smooth[index] = segment.profile == "smooth"
                self._ramp[index] = segment.ramp_fraction
                if segment.plan is not None:
                    self._planned[index] = True
                    plan_tables.append((index, segment.plan))
        self._build_plan_tables(plan_tables)

    def _build_plan_tables(self, plans: Sequence[tuple[int, SpeedPlan]]) -> None:
        """
        All planned segments' pieces in one sorted table, so sample() finds them by bisection.

        Piece k of segment i has the key i + t_k / T_i (in [i, i + 1)); a sample of segment i at
        normalised time tau has the key i + tau, so one searchsorted finds every sample's piece.
        """
        count = len(self._segments)
        self._plan_first = np.zeros(count, dtype=np.int64)
        self._plan_last = np.zeros(count, dtype=np.int64)
        self._plan_length = np.ones(count)
        keys, starts, durations, jerks, s0, v0, a0 = ([] for _ in range(7))
        total = 0
        for index, plan in plans:
            t, s, v, a = plan.boundaries()
            pieces = len(plan.pieces)
            self._plan_first[index] = total
            self._plan_last[index] = total + pieces - 1
            self._plan_length[index] = plan.length
            total += pieces
            keys.append(index + t[:-1] / self._duration[index])
            starts.append(t[:-1])
            durations.append(np.diff(t))
            jerks.append(np.array([j for _, j in plan.pieces]))
            s0.append(s[:-1])
            v0.append(v[:-1])
            a0.append(a[:-1])

        def joined(parts: list[FloatArray]) -> FloatArray:
            return np.concatenate(parts) if parts else np.zeros(0)

        self._piece_key = joined(keys)
        self._piece_start = joined(starts)
        self._piece_duration = joined(durations)
        self._piece_jerk = joined(jerks)
        self._piece_s = joined(s0)
        self._piece_v = joined(v0)
        self._piece_a = joined(a0)

    def _planned_progress(
        self, index: npt.NDArray[np.int64], tau: FloatArray
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """s(tau), ds/dtau, d2s/dtau2 of planned segments (SpeedPlan: s = s(tau T) / A)."""
        tau = np.clip(tau, 0.0, 1.0)
        piece = np.searchsorted(self._piece_key, index + tau, side="right") - 1
        piece = np.clip(piece, self._plan_first[index], self._plan_last[index])
        duration = self._duration[index]
        dt = np.clip(tau * duration - self._piece_start[piece], 0.0, self._piece_duration[piece])
        jerk, a0, v0 = self._piece_jerk[piece], self._piece_a[piece], self._piece_v[piece]
        acceleration = a0 + jerk * dt
        speed = v0 + a0 * dt + jerk * dt**2 / 2
        arc = self._piece_s[piece] + v0 * dt + a0 * dt**2 / 2 + jerk * dt**3 / 6
        length = self._plan_length[index]
        return (
            np.clip(arc / length, 0.0, 1.0),
            speed * duration / length,
            acceleration * duration**2 / length,
        )

    @property
    def segments(self) -> tuple[Segment, ...]:
        return self._segments

    @property
    def t0(self) -> float:
        """Absolute start time (s)."""
        return self._t0

    @property
    def duration(self) -> float:
        """Sum of the segment durations (s)."""
        return float(self._segment_times[-1] - self._t0)

    @property
    def end_time(self) -> float:
        """t0 + duration (s)."""
        return float(self._segment_times[-1])

    @property
    def labels(self) -> tuple[str, ...]:
        return tuple(segment.label for segment in self._segments)

    @property
    def segment_times(self) -> FloatArray:
        """Segment boundaries t0 + cumulative durations, shape (N_seg + 1,) (s)."""
        return self._segment_times.copy()

    def _times(self, t: npt.ArrayLike) -> FloatArray:
        times = np.atleast_1d(np.asarray(t, dtype=float))
        if times.ndim != 1:
            raise ValueError(
                f"t must be a scalar or a 1-D array of times in s, got shape {times.shape}"
            )
        if not np.all(np.isfinite(times)):
            raise ValueError("t must be finite (s); got NaN or inf")
        return times

    def _segment_index(self, times: FloatArray) -> npt.NDArray[np.int64]:
        index = np.searchsorted(self._segment_times, times, side="right") - 1
        return np.clip(index, 0, len(self._segments) - 1).astype(np.int64)

    def sample(self, t: npt.ArrayLike) -> PathSample:
        """
        Position, velocity, acceleration, tangent and curvature at absolute times t (s).

        Vectorised over t. P(t) = segment geometry at s(tau), tau = (t - t_i) / T_i (see the
        segment classes and profile_progress); t is clipped to [t0, t0 + duration] for the
        position, and the velocity and acceleration are 0 outside that interval.
        """
        times = self._times(t)
        index = self._segment_index(times)
        duration = self._duration[index]
        tau = (times - self._segment_times[index]) / duration
        s, ds, dds = profile_progress(tau, "constant")
        smooth = np.flatnonzero(self._smooth[index])
        if smooth.size:
            s[smooth], ds[smooth], dds[smooth] = profile_progress(
                tau[smooth], "smooth", self._ramp[index[smooth]]
            )
        planned = np.flatnonzero(self._planned[index])
        if planned.size:
            s[planned], ds[planned], dds[planned] = self._planned_progress(
                index[planned], tau[planned]
            )
        inside = (times >= self._t0) & (times <= self._segment_times[-1])
        speed_scale = np.where(inside, ds / duration, 0.0)  # ds/dt (1/s)
        accel_scale = np.where(inside, dds / duration**2, 0.0)  # d2s/dt2 (1/s^2)

        # Lines and dwells share P = origin + delta s (a dwell has delta = 0); arcs overwrite their
        # rows.
        delta = self._delta[index]
        position = self._origin[index] + delta * s[:, None]
        velocity = delta * speed_scale[:, None]
        acceleration = delta * accel_scale[:, None]
        tangent = self._fixed_tangent[index]
        curvature = np.zeros(times.shape[0])

        arc = np.flatnonzero(self._kind[index] == _KIND_ARC)
        if arc.size:
            seg = index[arc]
            radius = self._radius[seg]
            sweep = self._sweep[seg]
            angle = self._start_angle[seg] + sweep * s[arc]
            cos_angle, sin_angle = np.cos(angle), np.sin(angle)
            radial = np.stack((cos_angle, sin_angle), axis=-1)
            ccw_tangent = np.stack((-sin_angle, cos_angle), axis=-1)
            angular_rate = sweep * speed_scale[arc]  # dphi/dt (rad/s)
            position[arc] = self._center[seg] + radius[:, None] * radial
            velocity[arc] = (radius * angular_rate)[:, None] * ccw_tangent
            acceleration[arc] = (radius * sweep * accel_scale[arc])[:, None] * ccw_tangent - (
                radius * angular_rate**2
            )[:, None] * radial
            direction = np.sign(sweep)
            tangent[arc] = direction[:, None] * ccw_tangent
            curvature[arc] = direction / radius

        return PathSample(
            t=times,
            position=position,
            velocity=velocity,
            acceleration=acceleration,
            tangent=tangent,
            curvature=curvature,
            segment_index=index,
        )

    def label_at(self, t: npt.ArrayLike) -> npt.NDArray[np.str_]:
        """
        Label of the segment active at each absolute time t (s), shape (N,).

        Clamped like sample().
        """
        return np.array(self.labels)[self._segment_index(self._times(t))]

    def distance(self, points: npt.ArrayLike, labels: Collection[str] | None = None) -> FloatArray:
        """
        Return the exact unsigned Euclidean distance from points to labelled segments (m).

        ``points`` has shape (..., 2); the distance, shape (...), is to the union of the segments
        whose label is in ``labels`` (all segments if None):

        line  S->E: |A - (S + clip(((A - S).(E - S)) / |E - S|^2, 0, 1) (E - S))|
        arc   C, R: full circle (|sweep| >= 2 pi): | |A - C| - R |; partial arc: the same if the
              polar angle of A - C lies within the swept angles, else the distance to the nearer
              endpoint
        dwell Q:    |A - Q|
        """
        array = np.asarray(points, dtype=float)
        if array.ndim == 0 or array.shape[-1] != 2:
            raise ValueError(f"points must have shape (..., 2) (x, y in m), got {array.shape}")
        if not np.all(np.isfinite(array)):
            raise ValueError("points must be finite (m); got NaN or inf")
        if labels is None:
            selected = self._segments
        else:
            wanted = {labels} if isinstance(labels, str) else set(labels)
            selected = tuple(segment for segment in self._segments if segment.label in wanted)
            if not selected:
                raise ValueError(
                    f"no segment has a label in {sorted(wanted)}; the path's labels are "
                    f"{self.labels}"
                )
        best = np.full(array.shape[:-1], np.inf)
        for segment in selected:
            np.minimum(best, _distance_to_segment(array, segment), out=best)
        return best

    def with_start_time(self, t0: float) -> ContourPath:
        """The same segments started at absolute time t0 (s)."""
        return ContourPath(self._segments, t0)

    def to_dict(self) -> dict[str, Any]:
        """
        JSON-serialisable description: {"format": "ccc_path/1", "t0", "segments": [...]}.

        Each segment has "kind" ("line" | "arc" | "dwell"), "label", "duration" and "profile", plus
        line: "ramp_fraction", "start", "end"; arc: "ramp_fraction", "center", "radius",
        "start_angle", "sweep"; dwell: "point". Points are [x, y] lists in m. A line or arc of
        profile "planned" also has "plan": {"entry_speed" m/s, "entry_acceleration" m/s^2,
        "pieces": [[duration s, jerk m/s^3], ...]} (SpeedPlan.to_dict).
        """
        return {
            "format": PATH_FORMAT,
            "t0": self._t0,
            "segments": [_segment_to_dict(s) for s in self._segments],
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> ContourPath:
        """
        Inverse of to_dict (exact round trip).

        Raises ValueError naming the wrong field and segment.

        Top-level keys other than format, t0 and segments are metadata (e.g. what the trajectory
        publisher adds to /ccc/path_description) and are ignored; unknown segment fields are
        errors.
        """
        if not isinstance(data, Mapping):
            raise ValueError(f"a path description must be a mapping, got {type(data).__name__}")
        if data.get("format") != PATH_FORMAT:
            raise ValueError(
                f"path description field 'format' must be {PATH_FORMAT!r}, got "
                f"{data.get('format')!r}"
            )
        if "t0" not in data:
            raise ValueError("path description is missing field 't0' (start time in s)")
        t0 = finite_number(data["t0"], "path description field 't0'")
        raw_segments = data.get("segments")
        if not isinstance(raw_segments, Sequence) or isinstance(raw_segments, (str, bytes)):
            raise ValueError(
                "path description field 'segments' must be a list, got "
                f"{type(raw_segments).__name__}"
            )
        segments = [_segment_from_dict(raw, index) for index, raw in enumerate(raw_segments)]
        return cls(segments, t0)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, ContourPath):
            return NotImplemented
        return self._t0 == other._t0 and self._segments == other._segments

    def __hash__(self) -> int:
        return hash((self._t0, self._segments))

    def __repr__(self) -> str:
        return f"ContourPath(segments={list(self._segments)!r}, t0={self._t0!r})"


def _distance_to_segment(points: FloatArray, segment: Segment) -> FloatArray:
    if isinstance(segment, DwellSegment):
        offset = points - np.asarray(segment.point)
        return np.hypot(offset[..., 0], offset[..., 1])
    if isinstance(segment, LineSegment):
        start = np.asarray(segment.start)
        delta = np.subtract(segment.end, segment.start)
        along = np.clip(((points - start) @ delta) / (delta @ delta), 0.0, 1.0)
        offset = points - (start + along[..., None] * delta)
        return np.hypot(offset[..., 0], offset[..., 1])
    relative = points - np.asarray(segment.center)
    radial_distance = np.abs(np.hypot(relative[..., 0], relative[..., 1]) - segment.radius)
    if segment.is_full_circle:
        return radial_distance
    polar = np.arctan2(relative[..., 1], relative[..., 0])
    # Angle travelled from the start, measured in the direction of motion, in [0, 2 pi).
    travelled = np.mod(
        math.copysign(1.0, segment.sweep) * (polar - segment.start_angle), 2.0 * math.pi
    )
    to_start = points - np.asarray(segment.start_point)
    to_end = points - np.asarray(segment.end_point)
    endpoint_distance = np.minimum(
        np.hypot(to_start[..., 0], to_start[..., 1]), np.hypot(to_end[..., 0], to_end[..., 1])
    )
    return np.where(travelled <= abs(segment.sweep), radial_distance, endpoint_distance)


def _segment_to_dict(segment: Segment) -> dict[str, Any]:
    common: dict[str, Any] = {
        "kind": segment.kind,
        "label": segment.label,
        "duration": segment.duration,
        "profile": segment.profile,
    }
    planned = {} if getattr(segment, "plan", None) is None else {"plan": segment.plan.to_dict()}
    if isinstance(segment, LineSegment):
        return {
            **common,
            "ramp_fraction": segment.ramp_fraction,
            "start": list(segment.start),
            "end": list(segment.end),
            **planned,
        }
    if isinstance(segment, ArcSegment):
        return {
            **common,
            "ramp_fraction": segment.ramp_fraction,
            "center": list(segment.center),
            "radius": segment.radius,
            "start_angle": segment.start_angle,
            "sweep": segment.sweep,
            **planned,
        }
    return {**common, "point": list(segment.point)}


_REQUIRED_FIELDS = {
    "line": ("label", "duration", "profile", "start", "end"),
    "arc": ("label", "duration", "profile", "center", "radius", "start_angle", "sweep"),
    "dwell": ("label", "duration", "point"),
}
_OPTIONAL_FIELDS = {
    "line": ("ramp_fraction", "plan"),
    "arc": ("ramp_fraction", "plan"),
    "dwell": ("profile",),
}
_POINT_FIELDS = ("start", "end", "center", "point")
_NUMBER_FIELDS = ("duration", "radius", "start_angle", "sweep", "ramp_fraction")


def _segment_from_dict(raw: Any, index: int) -> Segment:
    if not isinstance(raw, Mapping):
        raise ValueError(f"segment {index} must be a mapping, got {type(raw).__name__}")
    kind = raw.get("kind")
    if kind not in _REQUIRED_FIELDS:
        raise ValueError(
            f"segment {index}: field 'kind' must be one of {sorted(_REQUIRED_FIELDS)}, got "
            f"{kind!r}"
        )
    where = f"segment {index} ({kind})"
    required = _REQUIRED_FIELDS[kind]
    allowed = set(required) | set(_OPTIONAL_FIELDS[kind]) | {"kind"}
    missing = [name for name in required if name not in raw]
    if missing:
        raise ValueError(f"{where}: missing field(s) {missing}")
    unknown = sorted(set(raw) - allowed)
    if unknown:
        raise ValueError(f"{where}: unknown field(s) {unknown}; allowed: {sorted(allowed)}")
    fields: dict[str, Any] = {}
    for name, value in raw.items():
        if name == "kind":
            continue
        if name in _POINT_FIELDS:
            fields[name] = point_pair(value, f"{where}: field {name!r}")
        elif name in _NUMBER_FIELDS:
            fields[name] = finite_number(value, f"{where}: field {name!r}")
        elif name == "plan":
            fields[name] = SpeedPlan.from_dict(value, f"{where}: field 'plan'")
        else:
            fields[name] = value
    if kind == "dwell":
        if fields.pop("profile", "constant") != "constant":
            raise ValueError(
                f"{where}: field 'profile' of a dwell must be 'constant' (a dwell does not move)"
            )
    try:
        if kind == "line":
            return LineSegment(**fields)
        if kind == "arc":
            return ArcSegment(**fields)
        return DwellSegment(**fields)
    except ValueError as error:
        raise ValueError(f"{where}: {error}") from None
