# SPDX-License-Identifier: Apache-2.0
"""
Feed-rate planning: a tool path (list of Move, stage frame) -> a ContourPath with S-curve speeds.

The geometry stays exactly the programmed lines and arcs; only the time law is planned. Moves
are grouped into runs: consecutive untimed moves joined tangentially with the same speed limit
(a line into its tangent arc at one feed, a finely sampled curve). Each run gets one jerk-limited
speed profile along its arc length,

    v_in -> v_peak (S-curve) -> cruise at v_peak -> v_peak -> v_out (S-curve),

cut at its moves' ends into one path.SpeedPlan (profile "planned") per segment. The acceleration
along the path is 0 at the ends of every run and continuous inside, so it is continuous (and the
jerk piecewise constant) across the whole program. One speed change u -> w (dv = |w - u|) with
the limits a = max_acceleration (m/s^2), j = max_jerk (m/s^3) takes

    T(dv) = dv / a + a / j      if dv >= a^2 / j   (+-j for a/j s, a held, -+j for a/j s)
    T(dv) = 2 sqrt(dv / j)      otherwise          (peak acceleration sqrt(j dv) < a: 2 phases)

and, the profile being point-symmetric, covers D(u, w) = (u + w) / 2 T(|w - u|)  (m).

Speed limits of a move (m/s): min(programmed feed, max_speed); rapid (G0) moves and moves
without a feed (CSV without a feed column) max_speed; on an arc of radius R also the centripetal
acceleration and the jerk of uniform circular motion:

    v^2 / R <= a  and  v^3 / R^2 <= j    ->    v <= min(sqrt(a R), (j R^2)^(1/3))

(so while the speed changes on an arc the vector acceleration may reach sqrt(2) a). Where a line
meets its tangent arc the curvature steps, and with it the centripetal acceleration, by at most
v^2 / R <= a: the exact geometry implies it; the flexure's answer is ~ a / (2 pi 400 Hz)^2, 16 pm
at a = 1e-4 m/s^2.

Junctions (the corner rule). The reference follows the exact geometry, so a corner passed at a
non-zero speed v_c makes the reference velocity step by 2 v_c sin(phi / 2) (phi the deflection
angle between the exit and the entry tangent): an impulse of acceleration that rings the 400 Hz
flexure and that no jerk limit covers. So:

- a tangent junction (phi <= TANGENT_ANGLE, line -> tangent arc, arc -> arc, collinear lines) is
  passed at the lower of both moves' speed limits (its velocity step v phi is below 1e-3 v: at
  10 um/s a 10 nm/s step, ~ 4 pm of ringing at 400 Hz);
- a corner (phi > TANGENT_ANGLE) is passed at the junction-deviation speed of the contour
  tolerance delta = contour_tolerance (m), with theta = pi - phi the angle inside the corner:

      v_c = sqrt(a delta sin(theta / 2) / (1 - sin(theta / 2)))

  (the speed of a circle of centripetal acceleration a that stays within delta of the corner).
  delta = 0, the default, stops exactly at every corner: the reference then never leaves the
  geometry and has no velocity step, and the S-curve into and out of the stop does not ring the
  flexure. delta > 0 trades that for speed: the reference still takes the sharp corner, with the
  velocity step above, and how far the stage then deviates is the loop's, not the planner's.

Dwells (G4) and the ends of the program are stops. A backward then a forward pass over the
whole sequence of runs lowers every junction speed to what the runs' lengths can reach with
D(u, w) <= L, so every entry and exit speed is reachable; each run then cruises at the highest
peak speed its length allows. Timed moves (Move.duration, CSV ``t,x,y``) keep their time exactly:
their junction speeds are capped at their mean speed L / duration, the peak speed is solved so the
S-curve takes exactly that long, and a move the limits cannot make in that time is a ProgramError
naming it.
"""

from __future__ import annotations

from bisect import bisect_right
from collections.abc import Sequence
from dataclasses import dataclass
import math
from typing import Optional

from ccc_paths.path import (
    ArcSegment,
    ContourPath,
    DwellSegment,
    LineSegment,
    PLANNED,
    Segment,
    SpeedPlan,
)
from ccc_paths.toolpath import Move, ProgramError, SourceLocation

#: rad: junctions whose tangents deflect by no more than this are tangent (no corner stop).
TANGENT_ANGLE = 1e-3
#: m: consecutive moves must meet this closely (the readers write continuous moves).
JOIN_TOLERANCE = 1e-9
_BISECTIONS = 100

Piece = tuple[float, float]


@dataclass(frozen=True)
class PlannerLimits:
    """
    Limits of the planned reference.

    max_speed m/s (also the speed of rapid moves), max_acceleration m/s^2 along the path (and the
    centripetal limit on arcs), max_jerk m/s^3, contour_tolerance m: the junction deviation of a
    corner (0: stop at every corner).
    """

    max_speed: float
    max_acceleration: float
    max_jerk: float
    contour_tolerance: float = 0.0

    def __post_init__(self) -> None:
        for name in ("max_speed", "max_acceleration", "max_jerk", "contour_tolerance"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ValueError(f"PlannerLimits.{name} must be a number, got {value!r}")
            floor_ok = value >= 0.0 if name == "contour_tolerance" else value > 0.0
            if not (math.isfinite(value) and floor_ok):
                bound = ">= 0" if name == "contour_tolerance" else "> 0"
                raise ValueError(f"PlannerLimits.{name} must be finite and {bound}, got {value!r}")
            object.__setattr__(self, name, float(value))


# ---------------------------------------------------------------- one speed change


def ramp_time(dv: float, a: float, j: float) -> float:
    """T(dv) (s) of a jerk-limited speed change by dv >= 0 m/s (module docstring)."""
    if dv >= a * a / j:
        return dv / a + a / j
    return 2.0 * math.sqrt(dv / j)


def ramp_distance(u: float, w: float, a: float, j: float) -> float:
    """D(u, w) = (u + w) / 2 T(|w - u|) (m): the distance of a speed change u -> w."""
    return 0.5 * (u + w) * ramp_time(abs(w - u), a, j)


def reachable_speed(u: float, length: float, a: float, j: float) -> float:
    """
    Largest w >= u (m/s) with D(u, w) <= length: the speed reachable from u within length (m).

    D is symmetric, so it is also the highest speed from which u can be reached. With b = a^2 / j,
    if w - u >= b: (w^2 - u^2) / a + (u + w) b / a = 2 L, i.e.

        w = (-b + sqrt((b - 2u)^2 + 8 a L)) / 2;

    else dv = w - u solves (2u + dv)^2 dv = L^2 j (convex and increasing in dv: Newton from
    above, started at min(b, (L^2 j)^(1/3), L^2 j / (4 u^2)), each an upper bound of the root).
    """
    b = a * a / j
    w = 0.5 * (-b + math.sqrt((b - 2.0 * u) ** 2 + 8.0 * a * length))
    if w - u >= b:
        return w
    target = length * length * j
    dv = min(b, math.cbrt(target), target / (4.0 * u * u) if u > 0.0 else math.inf)
    for _ in range(60):
        value = (2.0 * u + dv) ** 2 * dv - target
        step = value / ((2.0 * u + dv) * (2.0 * u + 3.0 * dv))
        dv -= step
        if step <= 1e-15 * (u + dv):
            break
    return u + max(dv, 0.0)


def ramp_pieces(u: float, w: float, a: float, j: float) -> list[Piece]:
    """The (duration s, jerk m/s^3) pieces of the speed change u -> w, from and to a = 0."""
    dv = abs(w - u)
    if dv == 0.0:
        return []
    sign = 1.0 if w > u else -1.0
    if dv >= a * a / j:
        rise = a / j
        hold = dv / a - rise
        middle = [(hold, 0.0)] if hold > 0.0 else []
        return [(rise, sign * j), *middle, (rise, -sign * j)]
    rise = math.sqrt(dv / j)
    return [(rise, sign * j), (rise, -sign * j)]


def _ramps_distance(v_in: float, peak: float, v_out: float, a: float, j: float) -> float:
    return ramp_distance(v_in, peak, a, j) + ramp_distance(peak, v_out, a, j)


def _ramps_time(v_in: float, peak: float, v_out: float, a: float, j: float) -> float:
    return ramp_time(abs(peak - v_in), a, j) + ramp_time(abs(peak - v_out), a, j)


def peak_speed(v_in: float, v_out: float, length: float, cap: float, a: float, j: float) -> float:
    """
    Highest peak speed (m/s) in [max(v_in, v_out), cap] whose two S-curves fit in length (m).

    D(v_in, p) + D(p, v_out) increases with p and lies between 2 D(max end, p) and 2 D(min end,
    p), so the root lies between reachable_speed(min end, L / 2) and reachable_speed(max end,
    L / 2) (equal ends: that is the answer); bisection keeps the feasible lower end.
    """
    if _ramps_distance(v_in, cap, v_out, a, j) <= length:
        return cap
    low_end, high_end = min(v_in, v_out), max(v_in, v_out)
    low = max(high_end, reachable_speed(low_end, 0.5 * length, a, j))
    if low_end == high_end:
        return min(low, cap)
    high = min(cap, reachable_speed(high_end, 0.5 * length, a, j))
    if _ramps_distance(v_in, low, v_out, a, j) > length:
        low = high_end  # rounding: fall back to the always feasible bracket
    for _ in range(_BISECTIONS):
        middle = 0.5 * (low + high)
        if _ramps_distance(v_in, middle, v_out, a, j) <= length:
            low = middle
        else:
            high = middle
        if high - low <= 1e-13 * high:
            break
    return low


def profile_pieces(
    v_in: float, peak: float, v_out: float, length: float, a: float, j: float
) -> list[Piece]:
    """Pieces of v_in -> peak, a cruise at peak over the rest of length (m), peak -> v_out."""
    cruise = (length - _ramps_distance(v_in, peak, v_out, a, j)) / peak
    middle = [(cruise, 0.0)] if cruise > 1e-15 * length / peak else []
    return [*ramp_pieces(v_in, peak, a, j), *middle, *ramp_pieces(peak, v_out, a, j)]


def _timed_pieces(
    v_in: float, v_out: float, length: float, duration: float, cap: float, a: float, j: float
) -> Optional[list[Piece]]:
    """
    Pieces taking exactly duration (s), or None if the limits cannot.

    time(p) = T(|p - v_in|) + T(|p - v_out|) + (L - D(v_in, p) - D(p, v_out)) / p decreases with
    the peak (or, below the ends, the dip) speed p, so p is found by bisection between the lowest
    feasible p and the untimed peak; the cruise then takes what the ramps leave of the duration.
    """
    fastest = peak_speed(v_in, v_out, length, cap, a, j)

    def time(peak: float) -> float:
        return _ramps_time(v_in, peak, v_out, a, j) + (
            length - _ramps_distance(v_in, peak, v_out, a, j)
        ) / peak

    if duration < time(fastest) * (1.0 - 1e-12):
        return None
    low = 0.0
    high = min(v_in, v_out)
    if _ramps_distance(v_in, high, v_out, a, j) > length:
        return None
    if _ramps_distance(v_in, 0.0, v_out, a, j) > length:
        # The lowest feasible dip: the ramps down to it and back fill the whole length.
        for _ in range(_BISECTIONS):
            middle = 0.5 * (low + high)
            if _ramps_distance(v_in, middle, v_out, a, j) <= length:
                high = middle
            else:
                low = middle
        low = high
        if duration > time(low) * (1.0 + 1e-12):
            return None
    slow, fast = max(low, 1e-300), fastest
    for _ in range(_BISECTIONS):
        middle = 0.5 * (slow + fast)
        if time(middle) > duration:
            slow = middle
        else:
            fast = middle
        if fast - slow <= 1e-15 * fast:
            break
    peak = fast
    cruise = duration - _ramps_time(v_in, peak, v_out, a, j)
    middle_piece = [(cruise, 0.0)] if cruise > 1e-15 * duration else []
    return [*ramp_pieces(v_in, peak, a, j), *middle_piece, *ramp_pieces(peak, v_out, a, j)]


# ---------------------------------------------------------------- geometry of the moves


@dataclass
class _Item:
    move: Move
    segment_kind: str  # "line" | "arc" | "dwell"
    label: str
    length: float = 0.0
    start: tuple[float, float] = (0.0, 0.0)
    end: tuple[float, float] = (0.0, 0.0)
    center: tuple[float, float] = (0.0, 0.0)
    radius: float = 0.0
    start_angle: float = 0.0
    sweep: float = 0.0
    dwell: float = 0.0
    cap: float = 0.0  # m/s: the highest speed anywhere on the move
    junction_cap: float = 0.0  # m/s: the highest speed at its ends


def _dwell(move: Move, point: tuple[float, float], seconds: float) -> _Item:
    return _Item(move, "dwell", "dwell", start=point, end=point, dwell=seconds)


def _label(move: Move) -> str:
    if move.kind == "dwell":
        return "dwell"
    return "rapid" if move.rapid else "contour"


def _entry_tangent(item: _Item) -> tuple[float, float]:
    if item.segment_kind == "line":
        dx, dy = item.end[0] - item.start[0], item.end[1] - item.start[1]
        return (dx / item.length, dy / item.length)
    return _arc_tangent(item, item.start_angle)


def _exit_tangent(item: _Item) -> tuple[float, float]:
    if item.segment_kind == "line":
        return _entry_tangent(item)
    return _arc_tangent(item, item.start_angle + item.sweep)


def _arc_tangent(item: _Item, angle: float) -> tuple[float, float]:
    sign = math.copysign(1.0, item.sweep)
    return (-sign * math.sin(angle), sign * math.cos(angle))


def _distance(p: tuple[float, float], q: tuple[float, float]) -> float:
    return math.hypot(p[0] - q[0], p[1] - q[1])


def _items(moves: Sequence[Move], limits: PlannerLimits) -> list[_Item]:
    """Moves -> items with exact, chained geometry and speed caps; zero-length moves dropped."""
    items: list[_Item] = []
    position: Optional[tuple[float, float]] = None
    a, j = limits.max_acceleration, limits.max_jerk
    for move in moves:
        if not isinstance(move, Move):
            raise ProgramError(None, f"plan() takes Move objects, got {type(move).__name__}")
        start = (float(move.start[0]), float(move.start[1]))
        if position is not None:
            gap = _distance(start, position)
            if gap > JOIN_TOLERANCE:
                raise ProgramError(
                    move.source,
                    f"the move starts {gap * 1e9:.6g} nm away from where the previous one ended; "
                    "moves must be continuous",
                )
            start = position  # chained, so the segments meet exactly
        if move.kind == "dwell":
            if move.dwell_time < 0.0 or not math.isfinite(move.dwell_time):
                raise ProgramError(move.source, f"dwell time {move.dwell_time!r} s must be >= 0")
            if move.dwell_time > 0.0:
                items.append(_dwell(move, start, move.dwell_time))
            position = start
            continue
        if move.rapid or move.feed is None:
            feed = limits.max_speed  # G0, or CSV waypoints without a feed column
        else:
            if not (math.isfinite(move.feed) and move.feed > 0.0):
                raise ProgramError(move.source, f"feed rate {move.feed!r} m/s must be > 0")
            feed = min(move.feed, limits.max_speed)
        if move.duration is not None and not (math.isfinite(move.duration) and move.duration > 0):
            raise ProgramError(move.source, f"move time {move.duration!r} s must be > 0")
        item = _Item(move, move.kind, _label(move), start=start, cap=feed)
        if move.kind == "line":
            end = (float(move.end[0]), float(move.end[1]))
            item.end, item.length = end, _distance(start, end)
            if item.length == 0.0:
                if move.duration is not None:  # a timed hold (CSV: the same point twice)
                    items.append(_dwell(move, start, move.duration))
                position = start
                continue
        elif move.kind == "arc":
            if move.center is None:
                raise ProgramError(move.source, "arc move without a centre")
            center = (float(move.center[0]), float(move.center[1]))
            radius = _distance(start, center)
            if radius == 0.0:
                raise ProgramError(move.source, "arc of radius 0: the centre is the start point")
            end = (float(move.end[0]), float(move.end[1]))
            mismatch = abs(_distance(end, center) - radius)
            if mismatch > JOIN_TOLERANCE:
                raise ProgramError(
                    move.source,
                    f"arc end point is {mismatch * 1e9:.6g} nm off the circle through the start",
                )
            start_angle = math.atan2(start[1] - center[1], start[0] - center[0])
            end_angle = math.atan2(end[1] - center[1], end[0] - center[0])
            # Swept angle in the direction of motion, in (0, 2 pi]; start == end: a full circle.
            turn = (start_angle - end_angle) if move.clockwise else (end_angle - start_angle)
            swept = turn % (2.0 * math.pi)
            if swept == 0.0 or _distance(start, end) <= 1e-12 * radius:
                swept = 2.0 * math.pi
            sweep = -swept if move.clockwise else swept
            item.center, item.radius = center, radius
            item.start_angle, item.sweep = start_angle, sweep
            item.length = radius * abs(sweep)
            item.end = (
                center[0] + radius * math.cos(start_angle + sweep),
                center[1] + radius * math.sin(start_angle + sweep),
            )
        else:
            raise ProgramError(move.source, f"unknown move kind {move.kind!r}")
        if move.duration is not None:
            item.cap = limits.max_speed  # a timed move's feed is its time
        if move.kind == "arc":
            item.cap = min(item.cap, math.sqrt(a * item.radius), math.cbrt(j * item.radius**2))
        item.junction_cap = item.cap
        if move.duration is not None:
            item.junction_cap = min(item.cap, item.length / move.duration)
        items.append(item)
        position = item.end
    return items


def corner_speed(deflection: float, limits: PlannerLimits) -> float:
    """
    Junction speed (m/s) allowed by the corner rule for a deflection angle phi (rad) in [0, pi].

    inf for tangent junctions (phi <= TANGENT_ANGLE); else the junction deviation speed
    sqrt(a delta sin(theta / 2) / (1 - sin(theta / 2))), theta = pi - phi (0 when delta = 0).
    """
    if deflection <= TANGENT_ANGLE:
        return math.inf
    half = math.sin(0.5 * (math.pi - deflection))
    if limits.contour_tolerance == 0.0 or half <= 0.0:
        return 0.0
    return math.sqrt(limits.max_acceleration * limits.contour_tolerance * half / (1.0 - half))


def _deflection(before: _Item, after: _Item) -> float:
    t0, t1 = _exit_tangent(before), _entry_tangent(after)
    return math.atan2(abs(t0[0] * t1[1] - t0[1] * t1[0]), t0[0] * t1[0] + t0[1] * t1[1])


# ---------------------------------------------------------------- the plan


@dataclass
class _Run:
    """Consecutive tangent, untimed moves of one speed limit: planned as one S-curve."""

    items: list[_Item]
    length: float
    cap: float
    junction_cap: float

    @property
    def is_dwell(self) -> bool:
        return self.items[0].segment_kind == "dwell"


def _runs(items: Sequence[_Item], limits: PlannerLimits) -> list[_Run]:
    """
    Group the items into runs.

    A run continues across a tangent junction between two untimed moves with the same speed
    limit: its acceleration need not return to 0 there, so a chain of short moves (a finely
    sampled curve) is not held to the staircase of one S-curve per move.
    """
    runs: list[_Run] = []
    for item in items:
        if runs:
            last = runs[-1]
            previous = last.items[-1]
            if (
                not last.is_dwell
                and item.segment_kind != "dwell"
                and previous.move.duration is None
                and item.move.duration is None
                and abs(previous.cap - item.cap) <= 1e-12 * item.cap
                and _deflection(previous, item) <= TANGENT_ANGLE
            ):
                last.items.append(item)
                last.length += item.length
                continue
        runs.append(_Run([item], item.length, item.cap, item.junction_cap))
    return runs


def junction_speeds(runs: Sequence[_Run], limits: PlannerLimits) -> list[float]:
    """Speeds (m/s) at the N + 1 junctions of N runs, after the backward and forward passes."""
    a, j = limits.max_acceleration, limits.max_jerk
    count = len(runs)
    speeds = [0.0] * (count + 1)
    for k in range(1, count):
        before, after = runs[k - 1], runs[k]
        if before.is_dwell or after.is_dwell:
            continue  # a dwell is a stop
        corner = corner_speed(_deflection(before.items[-1], after.items[0]), limits)
        speeds[k] = min(before.junction_cap, after.junction_cap, corner)
    for k in range(count - 1, -1, -1):
        if not runs[k].is_dwell:
            speeds[k] = min(speeds[k], reachable_speed(speeds[k + 1], runs[k].length, a, j))
    for k in range(count):
        if not runs[k].is_dwell:
            speeds[k + 1] = min(speeds[k + 1], reachable_speed(speeds[k], runs[k].length, a, j))
    return speeds


def _timed_error(item: _Item, v_in: float, v_out: float, limits: PlannerLimits) -> ProgramError:
    a, j = limits.max_acceleration, limits.max_jerk
    move = item.move
    assert move.duration is not None
    fastest = peak_speed(v_in, v_out, item.length, item.cap, a, j)
    shortest = _ramps_time(v_in, fastest, v_out, a, j) + (
        item.length - _ramps_distance(v_in, fastest, v_out, a, j)
    ) / fastest
    need = (
        f"at least {shortest:.6g} s"
        if move.duration < shortest
        else "less time (it cannot slow down enough between its neighbours)"
    )
    arc = ", centripetal on the arc" if item.segment_kind == "arc" else ""
    return ProgramError(
        move.source,
        f"timed move of {item.length * 1e9:.6g} nm in {move.duration:.6g} s breaks the planner "
        f"limits (max_speed {limits.max_speed:g} m/s, max_acceleration {a:g} m/s^2, max_jerk "
        f"{j:g} m/s^3{arc}): from {v_in:.6g} to {v_out:.6g} m/s it needs {need}; give it more "
        "time or raise the limits",
    )


def _piece_states(
    v_in: float, pieces: Sequence[Piece]
) -> tuple[list[float], list[float], list[float], list[float]]:
    """Start times (s), arc lengths (m), speeds (m/s), accelerations (m/s^2) of the pieces."""
    t, s, v, acc = [0.0], [0.0], [v_in], [0.0]
    for duration, jerk in pieces:
        t0, s0, v0, a0 = t[-1], s[-1], v[-1], acc[-1]
        t.append(t0 + duration)
        s.append(s0 + v0 * duration + a0 * duration**2 / 2 + jerk * duration**3 / 6)
        v.append(v0 + a0 * duration + jerk * duration**2 / 2)
        acc.append(a0 + jerk * duration)
    return t, s, v, acc


def _time_at(
    target: float, states: tuple[list[float], list[float], list[float], list[float]],
    pieces: Sequence[Piece],
) -> float:
    """
    The time (s) at which the run's arc length reaches target (m).

    s(t) is monotonic, so find the piece by bisection, then solve s_k + v_k dt + a_k dt^2 / 2 +
    j_k dt^3 / 6 = target for dt by bisection (the cubic is increasing in dt).
    """
    t, s, v, acc = states
    k = min(max(bisect_right(s, target) - 1, 0), len(pieces) - 1)
    duration, jerk = pieces[k]
    low, high = 0.0, duration
    for _ in range(_BISECTIONS):
        middle = 0.5 * (low + high)
        reached = s[k] + v[k] * middle + acc[k] * middle**2 / 2 + jerk * middle**3 / 6
        if reached < target:
            low = middle
        else:
            high = middle
        if high - low <= 1e-16 * (t[k] + duration):
            break
    return t[k] + 0.5 * (low + high)


def _split(
    run: _Run, v_in: float, pieces: Sequence[Piece]
) -> list[tuple[SpeedPlan, float]]:
    """
    The run's S-curve cut at its moves' ends: (SpeedPlan, duration s) per move.

    Each move's plan starts from the run's state at the time its arc length is reached (speed and
    acceleration along the path, continuous across the cut) and holds the run's pieces clipped
    to its time window.
    """
    if len(run.items) == 1:
        plan_ = SpeedPlan(v_in, tuple(pieces))
        return [(plan_, plan_.duration)]
    states = _piece_states(v_in, pieces)
    t, s, v, acc = states
    # The integrated length differs from the geometric one by rounding: cut in proportion.
    scale = s[-1] / run.length
    boundaries = [0.0]
    walked = 0.0
    for item in run.items[:-1]:
        walked += item.length
        boundaries.append(_time_at(walked * scale, states, pieces))
    boundaries.append(t[-1])
    plans = []
    for begin, end in zip(boundaries[:-1], boundaries[1:]):
        k = min(max(bisect_right(t, begin) - 1, 0), len(pieces) - 1)
        dt = begin - t[k]
        jerk = pieces[k][1]
        speed = v[k] + acc[k] * dt + jerk * dt**2 / 2
        acceleration = acc[k] + jerk * dt
        clipped = []
        for index in range(k, len(pieces)):
            lo, hi = max(t[index], begin), min(t[index + 1], end)
            if hi > lo:
                clipped.append((hi - lo, pieces[index][1]))
            if t[index + 1] >= end:
                break
        piece_plan = SpeedPlan(max(speed, 0.0), tuple(clipped), acceleration)
        plans.append((piece_plan, piece_plan.duration))
    return plans


def _segment(item: _Item, plan_: SpeedPlan, duration: float) -> Segment:
    if item.segment_kind == "line":
        return LineSegment(item.start, item.end, duration, item.label, PLANNED, plan=plan_)
    return ArcSegment(
        item.center,
        item.radius,
        item.start_angle,
        item.sweep,
        duration,
        item.label,
        PLANNED,
        plan=plan_,
    )


def _run_segments(run: _Run, v_in: float, v_out: float, limits: PlannerLimits) -> list[Segment]:
    if run.is_dwell:
        item = run.items[0]
        return [DwellSegment(item.start, item.dwell, item.label)]
    a, j = limits.max_acceleration, limits.max_jerk
    first = run.items[0]
    timed_duration = first.move.duration
    if timed_duration is None:
        peak = peak_speed(v_in, v_out, run.length, run.cap, a, j)
        pieces = profile_pieces(v_in, peak, v_out, run.length, a, j)
    else:
        timed = _timed_pieces(v_in, v_out, run.length, timed_duration, run.cap, a, j)
        if timed is None:
            raise _timed_error(first, v_in, v_out, limits)
        pieces = timed
    segments = []
    for item, (plan_, duration) in zip(run.items, _split(run, v_in, pieces)):
        try:
            segments.append(
                _segment(item, plan_, duration if timed_duration is None else timed_duration)
            )
        except ValueError as error:
            raise ProgramError(item.move.source, f"cannot plan this move: {error}") from None
    return segments


def feed_cap_summary(moves: Sequence[Move], limits: PlannerLimits) -> Optional[str]:
    """
    One line when the limits hold a programmed feed down, by how much and by which limit.

    None when every feed move can reach its programmed feed (F word or CSV feed; a timed move's
    time is checked by plan() itself). The cap of a move is min(feed, max_speed) and, on an arc
    of radius R, sqrt(max_acceleration R) and cbrt(max_jerk R^2) (module docstring).
    """
    items = [
        item
        for item in _items(moves, limits)
        if item.segment_kind != "dwell"
        and not item.move.rapid
        and item.move.feed is not None
        and item.move.duration is None
    ]
    capped = [item for item in items if item.cap < item.move.feed * (1.0 - 1e-9)]
    if not capped:
        return None
    worst = min(capped, key=lambda item: item.cap / item.move.feed)
    feed, cap = float(worst.move.feed), worst.cap
    if cap >= limits.max_speed * (1.0 - 1e-9):
        by = f"max_speed {limits.max_speed:g} m/s"
    elif worst.segment_kind == "arc" and math.isclose(
        cap, math.sqrt(limits.max_acceleration * worst.radius), rel_tol=1e-9
    ):
        by = (
            f"max_acceleration {limits.max_acceleration:g} m/s^2 on an arc of radius "
            f"{worst.radius * 1e6:.4g} um (v <= sqrt(a R))"
        )
    else:
        by = f"max_jerk {limits.max_jerk:g} m/s^3 on an arc of radius {worst.radius * 1e6:.4g} um"
    return (
        f"feed capped on {len(capped)} of {len(items)} feed moves: at most {cap * 1e6:.4g} um/s "
        f"where {worst.move.source} asks {feed * 1e6:.4g} um/s ({cap / feed:.1%} of it), by {by}; "
        "raise that limit to run the program as written"
    )


def plan(moves: Sequence[Move], limits: PlannerLimits, t0: float = 0.0) -> ContourPath:
    """
    Plan the feed along the whole move sequence (module docstring) and return the ContourPath.

    Labels: feed moves "contour", rapid moves "rapid", dwells "dwell". The path starts and ends
    at rest. Raises ProgramError naming the move that cannot be planned.
    """
    if not isinstance(limits, PlannerLimits):
        raise ProgramError(None, f"plan() needs PlannerLimits, got {type(limits).__name__}")
    items = _items(moves, limits)
    if not any(item.segment_kind != "dwell" for item in items):
        where: Optional[SourceLocation] = moves[0].source if moves else None
        raise ProgramError(where, "the program has no move of non-zero length: nothing to run")
    runs = _runs(items, limits)
    speeds = junction_speeds(runs, limits)
    segments: list[Segment] = []
    for k, run in enumerate(runs):
        segments.extend(_run_segments(run, speeds[k], speeds[k + 1], limits))
    try:
        return ContourPath(segments, t0)
    except ValueError as error:
        raise ProgramError(None, f"the planned path is inconsistent: {error}") from None
