# SPDX-License-Identifier: Apache-2.0
"""
Contour and axial errors of a recorded run, computed from the measured positions and the path.

Given the path geometry (the exact :class:`ccc_paths.path.Path`, or a :class:`PolylinePath` built
from the sampled ``/ccc/path`` when the exact description is missing) and the measured positions
A_k stamped with their sampling times t_k, for every sample

    P_k     = P(t_k)                                    reference at the measurement's stamp (m)
    e_k     = P_k - A_k                                 axial error, paper section 3.1 (m)
    eps_k   = min over segments s labelled L_k of dist(A_k, s)   exact contour error (m, >= 0)

where L_k is the label of the segment active at t_k (for a circle eps_k = | |A_k - C| - R |, the
magnitude of eq. 1): the paper scores its line and its circle each against its own geometry. A
program's feed moves (``contour``) and a scan's lines (``scan``) are scored against the whole path
(the minimum over every segment): a stage that lags onto the unscored turnaround or rapid just
before a scan line is on the programmed path, and its distance to the next line would be its lag
(about 0.9 um at 20 um/s), not a contour error. Samples outside [t0, end] get the labels
``before_start`` / ``after_end`` and are never scored. Per scored label the statistics are
max |x| and RMS sqrt(mean(x^2)).

For a :class:`ccc_paths.path.ContourPath` the minimum runs over the exact segments through a
:class:`SegmentIndex` (a k-d tree over points sampled along the segments picks the candidates,
the exact distance of ContourPath.distance is evaluated on those only), so a program of thousands
of segments is scored in well under a second per 10^5 samples.

ROS-free: numpy and scipy. SI units throughout (m, s, V); nm only where a report prints.
"""

from __future__ import annotations

from collections.abc import Collection, Sequence
from dataclasses import dataclass
import math
from typing import Any, Optional, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import cKDTree

from ccc_paths.path import ArcSegment, ContourPath, DwellSegment, LineSegment, Segment

BEFORE_START = "before_start"
AFTER_END = "after_end"
POLYLINE_LABEL = "path"
ALL_SCORED = "all"

FloatArray = NDArray[np.float64]
NEAREST_VERTICES = (
    8  # candidates per point in project_onto_polyline (more than the branches meeting at a corner)
)


class PathGeometry(Protocol):
    """What the analysis needs of a path (``ccc_paths.path.Path`` satisfies it)."""

    @property
    def t0(self) -> float: ...

    @property
    def end_time(self) -> float: ...

    @property
    def labels(self) -> tuple[str, ...]: ...

    def sample(self, t: ArrayLike) -> Any: ...

    def label_at(self, t: ArrayLike) -> NDArray[np.str_]: ...

    def distance(
        self, points: ArrayLike, labels: Optional[Collection[str]] = None
    ) -> FloatArray: ...


def project_onto_polyline(vertices: ArrayLike, points: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """
    Nearest point on the polyline through ``vertices`` (M, 2) and its distance (m), per point.

    ``points`` has shape (N, 2). For the segment V_i -> V_{i+1} the foot of A is
        F = V_i + clip(((A - V_i).(V_{i+1} - V_i)) / |V_{i+1} - V_i|^2, 0, 1) (V_{i+1} - V_i)
    and the result is the F with the smallest |A - F| over the segments that touch the
    NEAREST_VERTICES vertices nearest to A (k-d tree). That is the polyline's nearest point
    whenever it lies on such a segment, which holds for a path sampled finely compared with its
    radius of curvature (the control-rate samples of a ccc path); repeated consecutive vertices
    (dwells) are merged first.
    """
    polyline = _points(vertices, "vertices")
    queries = _points(points, "points")
    if polyline.shape[0] == 0:
        raise ValueError("vertices must hold at least one point (M >= 1)")
    keep = np.concatenate(([True], np.any(np.diff(polyline, axis=0) != 0.0, axis=1)))
    polyline = polyline[keep]
    if polyline.shape[0] == 1 or queries.shape[0] == 0:
        gaps = queries - polyline[0]
        return np.broadcast_to(polyline[0], queries.shape).copy(), np.hypot(gaps[:, 0], gaps[:, 1])
    neighbours = min(NEAREST_VERTICES, polyline.shape[0])
    _, vertex = cKDTree(polyline).query(queries, k=neighbours)
    vertex = vertex.reshape(queries.shape[0], neighbours)
    last_segment = polyline.shape[0] - 2
    # The segments before and after each candidate vertex.
    segment = np.clip(np.concatenate([vertex - 1, vertex], axis=1), 0, last_segment)
    starts = polyline[segment]
    deltas = polyline[segment + 1] - starts
    offsets = queries[:, None, :] - starts
    along = np.clip(
        np.einsum("nkj,nkj->nk", offsets, deltas) / np.einsum("nkj,nkj->nk", deltas, deltas),
        0.0,
        1.0,
    )
    feet = starts + along[..., None] * deltas
    gaps = queries[:, None, :] - feet
    squared = np.einsum("nkj,nkj->nk", gaps, gaps)
    best = np.argmin(squared, axis=1)
    rows = np.arange(queries.shape[0])
    return feet[rows, best], np.sqrt(squared[rows, best])


_KIND_LINE, _KIND_ARC = 0, 1  # a dwell is a line of zero length in the pair tables
INDEX_SAMPLES = 8000  # k-d tree points spread over the path's length (plus 2 per segment)
FIRST_CANDIDATES = 24  # tree neighbours tried first; a point whose ball holds more asks again


class SegmentIndex:
    """
    Exact nearest point of a set of path segments, found through a k-d tree of candidates.

    Every segment is sampled at arc-length spacing h_j <= h (both ends included; a full circle
    once round, a dwell at its point), so any point Q of segment j lies within h / 2 of one of
    its samples. For a query A let d_s be the distance to the nearest sample; the exact distance
    d* <= d_s, and a segment j can only come closer than d_s if one of its samples lies within
    d_s + h / 2 of A (|A - q| <= |A - Q| + |Q - q| <= d_s + h / 2). Those segments are the
    candidates; on them the exact formulas of ContourPath.distance give the foot F and |A - F|:

        line  S->E: F = S + clip(((A - S).(E - S)) / |E - S|^2, 0, 1) (E - S)
        arc   C, R: F = C + R (A - C) / |A - C|, distance | |A - C| - R |, if the polar angle of
              A - C lies within the sweep (always for a full circle), else the nearer endpoint
        dwell Q:    F = Q

    so the result equals the minimum over all segments (the same numbers as ContourPath.distance,
    to rounding), at the cost of a tree query and a few candidates per point.
    """

    def __init__(self, segments: Sequence[Segment], samples: int = INDEX_SAMPLES) -> None:
        segments = tuple(segments)
        if not segments:
            raise ValueError("a SegmentIndex needs at least one segment")
        count = len(segments)
        self._segments = segments
        self._kind = np.full(count, _KIND_LINE, dtype=np.int64)
        self._start = np.zeros((count, 2))
        self._end = np.zeros((count, 2))
        self._center = np.zeros((count, 2))
        self._radius = np.ones(count)
        self._start_angle = np.zeros(count)
        self._sweep = np.zeros(count)
        self._full = np.zeros(count, dtype=bool)
        lengths = np.zeros(count)
        for j, segment in enumerate(segments):
            self._start[j] = segment.start_point
            self._end[j] = segment.end_point
            if isinstance(segment, ArcSegment):
                self._kind[j] = _KIND_ARC
                self._center[j] = segment.center
                self._radius[j] = segment.radius
                self._start_angle[j] = segment.start_angle
                self._sweep[j] = segment.sweep
                self._full[j] = segment.is_full_circle
                lengths[j] = segment.radius * min(abs(segment.sweep), 2.0 * math.pi)
            elif isinstance(segment, LineSegment):
                lengths[j] = segment.length
            elif not isinstance(segment, DwellSegment):
                raise ValueError(
                    f"segment {j} must be a LineSegment, ArcSegment or DwellSegment, got "
                    f"{type(segment).__name__}"
                )
        total = float(np.sum(lengths))
        spacing = total / max(int(samples), 1) if total > 0.0 else 1.0
        intervals = np.maximum(np.ceil(lengths / spacing), 1).astype(np.int64)
        intervals[lengths == 0.0] = 0  # a dwell: its point only
        #: largest arc-length spacing h of the samples (m)
        per_interval = np.where(intervals > 0, lengths / np.maximum(intervals, 1), 0.0)
        self.spacing = float(np.max(per_interval))
        owner = np.repeat(np.arange(count), intervals + 1)
        first = np.concatenate(([0], np.cumsum(intervals + 1)[:-1]))
        fraction = (np.arange(owner.size) - first[owner]) / np.maximum(intervals[owner], 1)
        chord = self._end[owner] - self._start[owner]
        along_line = self._start[owner] + fraction[:, None] * chord
        turned = np.sign(self._sweep[owner]) * np.minimum(np.abs(self._sweep[owner]), 2 * math.pi)
        angle = self._start_angle[owner] + turned * fraction
        on_arc = self._center[owner] + self._radius[owner, None] * np.stack(
            (np.cos(angle), np.sin(angle)), axis=-1
        )
        points = np.where((self._kind[owner] == _KIND_ARC)[:, None], on_arc, along_line)
        self._owner = owner
        self._tree = cKDTree(points)

    @property
    def segments(self) -> tuple[Segment, ...]:
        return self._segments

    def nearest(self, points: ArrayLike) -> tuple[FloatArray, FloatArray, NDArray[np.int64]]:
        """
        Foot F (N, 2) m, exact distance |A - F| (N,) m and the segment F lies on (N,) per point.

        ``points`` has shape (N, 2); the segment is an index into :attr:`segments`.
        """
        queries = _points(points, "points")
        count = queries.shape[0]
        foot = np.zeros((count, 2))
        distance = np.full(count, np.inf)
        segment = np.zeros(count, dtype=np.int64)
        pending = np.arange(count)
        neighbours = FIRST_CANDIDATES
        slack = 0.5 * self.spacing * (1.0 + 1e-9) + 1e-15  # m: h / 2 and rounding
        while pending.size:
            k = min(neighbours, self._tree.n)
            gaps, sample = self._tree.query(queries[pending], k=k)
            gaps = gaps.reshape(pending.size, k)
            sample = sample.reshape(pending.size, k)
            radius = gaps[:, :1] + slack
            # Complete: every sample within the radius is among the k returned.
            done = (gaps[:, -1] > radius[:, 0]) | (k == self._tree.n)
            rows, cols = np.nonzero(done[:, None] & (gaps <= radius))
            if rows.size:
                candidate = self._owner[sample[rows, cols]]
                feet, lengths = self._pair_nearest(queries[pending[rows]], candidate)
                order = np.lexsort((lengths, rows))  # per row, the nearest candidate first
                first = order[np.concatenate(([True], rows[order][1:] != rows[order][:-1]))]
                target = pending[rows[first]]
                foot[target], distance[target] = feet[first], lengths[first]
                segment[target] = candidate[first]
            pending = pending[~done]
            neighbours *= 4
        return foot, distance, segment

    def distance(self, points: ArrayLike) -> FloatArray:
        """Return the exact distance in m, shape (...), from points (..., 2) to the segments."""
        array = np.asarray(points, dtype=float)
        if array.ndim == 0 or array.shape[-1] != 2:
            raise ValueError(f"points must have shape (..., 2) (x, y in m), got {array.shape}")
        _, distance, _ = self.nearest(array.reshape(-1, 2))
        return distance.reshape(array.shape[:-1])

    def _pair_nearest(
        self, points: FloatArray, segment: NDArray[np.int64]
    ) -> tuple[FloatArray, FloatArray]:
        """Foot and distance of point i on segment[i] (the class docstring's formulas)."""
        start, end = self._start[segment], self._end[segment]
        delta = end - start
        squared = np.einsum("ij,ij->i", delta, delta)
        along = np.clip(
            np.einsum("ij,ij->i", points - start, delta) / np.where(squared > 0.0, squared, 1.0),
            0.0,
            1.0,
        )
        foot = start + along[:, None] * delta
        offset = points - foot
        distance = np.hypot(offset[:, 0], offset[:, 1])
        arc = np.flatnonzero(self._kind[segment] == _KIND_ARC)
        if arc.size:
            seg, where = segment[arc], points[arc]
            relative = where - self._center[seg]
            reach = np.hypot(relative[:, 0], relative[:, 1])
            radius = self._radius[seg]
            # At the centre every point of the circle is nearest: take the start direction.
            unit = np.where(
                (reach > 0.0)[:, None],
                relative / np.where(reach > 0.0, reach, 1.0)[:, None],
                np.stack((np.cos(self._start_angle[seg]), np.sin(self._start_angle[seg])), -1),
            )
            radial_foot = self._center[seg] + radius[:, None] * unit
            radial_distance = np.abs(reach - radius)
            polar = np.arctan2(relative[:, 1], relative[:, 0])
            sweep = self._sweep[seg]
            travelled = np.mod(np.sign(sweep) * (polar - self._start_angle[seg]), 2.0 * math.pi)
            within = self._full[seg] | (travelled <= np.abs(sweep))
            to_start = where - start[arc]
            to_end = where - end[arc]
            start_distance = np.hypot(to_start[:, 0], to_start[:, 1])
            end_distance = np.hypot(to_end[:, 0], to_end[:, 1])
            nearer_end = np.where(
                (end_distance < start_distance)[:, None], end[arc], start[arc]
            )
            foot[arc] = np.where(within[:, None], radial_foot, nearer_end)
            distance[arc] = np.where(
                within, radial_distance, np.minimum(start_distance, end_distance)
            )
        return foot, distance


def segment_index(path: ContourPath, labels: Optional[Collection[str]] = None) -> SegmentIndex:
    """
    A :class:`SegmentIndex` of the path's segments whose label is in ``labels`` (all if None).

    Raises ValueError naming the path's labels when none matches.
    """
    if labels is None:
        return SegmentIndex(path.segments)
    wanted = {labels} if isinstance(labels, str) else set(labels)
    chosen = [segment for segment in path.segments if segment.label in wanted]
    if not chosen:
        raise ValueError(
            f"no segment has a label in {sorted(wanted)}; the path's labels are {path.labels}"
        )
    return SegmentIndex(chosen)


def nearest_on_path(
    path: PathGeometry, points: ArrayLike, labels: Optional[Collection[str]] = None
) -> tuple[FloatArray, FloatArray]:
    """
    Nearest point F (N, 2) m of the path's segments labelled ``labels`` and |A - F| (N,) m.

    Exact segments for a ContourPath (:class:`SegmentIndex`), the polyline for a PolylinePath.
    """
    if isinstance(path, ContourPath):
        foot, distance, _ = segment_index(path, labels).nearest(points)
        return foot, distance
    if isinstance(path, PolylinePath):
        return project_onto_polyline(path.vertices, points)
    raise ValueError(
        f"nearest_on_path needs a ContourPath or a PolylinePath, got {type(path).__name__}"
    )


@dataclass(frozen=True)
class PolylineSample:
    """Positions (N, 2) in m of a :class:`PolylinePath` at N times."""

    t: FloatArray
    position: FloatArray


class PolylinePath:
    """
    The path as the sampled polyline of ``/ccc/path``: vertices (M, 2) m at absolute times (M,) s.

    P(t) interpolates the vertices linearly in time (exact on the sampling grid) and holds the
    first / last vertex outside [t_0, t_{M-1}]; the distance is to the polyline. It has no segment
    labels: every sample in the path's time span is labelled ``path``. With samples at the control
    rate the chord error is negligible (800 nm circle at 1 Hz sampled at 1 kHz: sagitta c^2 / (8 R)
    = 2e-12 m).
    """

    def __init__(self, times: ArrayLike, vertices: ArrayLike) -> None:
        self._times = np.asarray(times, dtype=float)
        self._vertices = _points(vertices, "vertices")
        if self._times.ndim != 1 or self._times.shape[0] != self._vertices.shape[0]:
            raise ValueError(
                f"times must be 1-D with one time per vertex, got shapes {self._times.shape} and "
                f"{self._vertices.shape}"
            )
        if self._times.shape[0] == 0:
            raise ValueError("a polyline path needs at least one vertex")
        if not np.all(np.isfinite(self._times)):
            raise ValueError("vertex times must be finite (s)")
        if np.any(np.diff(self._times) < 0.0):
            raise ValueError(
                "vertex times must not decrease (s); pass the poses in the order of their stamps"
            )

    @property
    def t0(self) -> float:
        return float(self._times[0])

    @property
    def end_time(self) -> float:
        return float(self._times[-1])

    @property
    def labels(self) -> tuple[str, ...]:
        return (POLYLINE_LABEL,)

    @property
    def vertices(self) -> FloatArray:
        return self._vertices.copy()

    def sample(self, t: ArrayLike) -> PolylineSample:
        times = np.atleast_1d(np.asarray(t, dtype=float))
        position = np.stack(
            [np.interp(times, self._times, self._vertices[:, axis]) for axis in (0, 1)], axis=-1
        )
        return PolylineSample(times, position)

    def label_at(self, t: ArrayLike) -> NDArray[np.str_]:
        return np.full(np.atleast_1d(np.asarray(t, dtype=float)).shape, POLYLINE_LABEL)

    def distance(self, points: ArrayLike, labels: Optional[Collection[str]] = None) -> FloatArray:
        array = np.asarray(points, dtype=float)
        _, distance = project_onto_polyline(self._vertices, array.reshape(-1, 2))
        return distance.reshape(array.shape[:-1])


@dataclass(frozen=True)
class RunSeries:
    """
    One run aligned on the measurement stamps (N samples, sorted by stamp).

    stamp_ns (N,) int64 absolute ns; t (N,) s since the path start t0; label (N,) segment label;
    reference (N, 2) P(t) m; measured (N, 2) A m; contour_error (N,) exact eps >= 0 m; command (N,
    2) amplifier input V from the ``/stage/command`` carrying the same stamp (NaN where none);
    controller_eps_n (N,) signed contour error the controller reported for that stamp, m (NaN where
    none); contour_foot (N, 2) the point F of the segments scored against that is nearest to A, m
    (contour_error = |A - F|).
    """

    stamp_ns: NDArray[np.int64]
    t: FloatArray
    label: NDArray[np.str_]
    reference: FloatArray
    measured: FloatArray
    contour_error: FloatArray
    command: FloatArray
    controller_eps_n: FloatArray
    contour_foot: FloatArray

    @property
    def axial_error(self) -> FloatArray:
        """E = P - A (N, 2) m, paper section 3.1."""
        return self.reference - self.measured

    def __len__(self) -> int:
        return int(self.stamp_ns.shape[0])


def _points(values: ArrayLike, what: str) -> FloatArray:
    array = np.asarray(values, dtype=float)
    if array.ndim != 2 or array.shape[1] != 2:
        raise ValueError(f"{what} must have shape (N, 2) (x, y in m), got {array.shape}")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{what} must be finite (m); got NaN or inf")
    return array


def _stamps(values: ArrayLike, count: int, what: str) -> NDArray[np.int64]:
    stamps = np.asarray(values)
    if stamps.ndim != 1 or stamps.shape[0] != count:
        raise ValueError(f"{what} must be 1-D with {count} stamps (ns), got shape {stamps.shape}")
    if stamps.size and not np.issubdtype(stamps.dtype, np.integer):
        raise ValueError(f"{what} must be integer nanoseconds, got dtype {stamps.dtype}")
    return stamps.astype(np.int64)


def _match_by_stamp(
    stamps_ns: NDArray[np.int64],
    source_stamps: Optional[ArrayLike],
    values: Optional[ArrayLike],
    width: int,
    what: str,
) -> FloatArray:
    """
    Values of the source whose stamp equals each of stamps_ns (the last one if repeated).

    NaN where none.
    """
    matched = np.full((stamps_ns.shape[0], width), np.nan)
    if source_stamps is None or values is None:
        return matched
    table = np.asarray(values, dtype=float).reshape(-1, width)
    source = _stamps(source_stamps, table.shape[0], f"{what} stamps")
    if source.size == 0:
        return matched
    order = np.argsort(source, kind="stable")
    sorted_stamps, sorted_values = source[order], table[order]
    # searchsorted 'right' - 1 picks the last of equal stamps: a republished value replaces the
    # first.
    index = np.clip(np.searchsorted(sorted_stamps, stamps_ns, side="right") - 1, 0, None)
    hit = sorted_stamps[index] == stamps_ns
    matched[hit] = sorted_values[index[hit]]
    return matched


def _nearest(
    path: PathGeometry, points: FloatArray, labels: Optional[list[str]]
) -> tuple[FloatArray, FloatArray]:
    """Foot and distance (m); a path type other than the two known ones gives NaN feet."""
    if isinstance(path, (ContourPath, PolylinePath)):
        return nearest_on_path(path, points, labels)
    return np.full(points.shape, np.nan), path.distance(points, labels)


#: Scored labels whose samples are scored against the whole path (module docstring).
WHOLE_PATH_LABELS = ("contour", "scan")


def align_run(
    path: PathGeometry,
    position_stamps_ns: ArrayLike,
    positions: ArrayLike,
    *,
    command_stamps_ns: Optional[ArrayLike] = None,
    commands: Optional[ArrayLike] = None,
    contour_stamps_ns: Optional[ArrayLike] = None,
    contour_eps_n: Optional[ArrayLike] = None,
) -> RunSeries:
    """
    Align measured positions A_k (N, 2) m stamped t_k (N,) ns with the path.

    P(t_k), labels, exact eps_k (module docstring), plus the commands and the controller's eps_n
    matched by identical stamp.

    Repeated position stamps keep their first sample (a measurement is taken once).
    """
    measured = _points(positions, "positions")
    stamps = _stamps(position_stamps_ns, measured.shape[0], "position stamps")
    if stamps.size == 0:
        raise ValueError("no measured positions: record /stage/position during the run")
    stamps, first = np.unique(stamps, return_index=True)
    measured = measured[first]
    absolute = stamps / 1e9
    reference = np.asarray(path.sample(absolute).position, dtype=float)
    label = np.asarray(path.label_at(absolute)).astype(object)
    label[absolute < path.t0] = BEFORE_START
    label[absolute > path.end_time] = AFTER_END
    label = label.astype(str)
    contour_error = np.full(stamps.shape[0], np.nan)
    foot = np.full((stamps.shape[0], 2), np.nan)
    for name in np.unique(label):
        rows = label == name
        whole_path = name in (BEFORE_START, AFTER_END, *WHOLE_PATH_LABELS)
        chosen = None if whole_path else [str(name)]
        foot[rows], contour_error[rows] = _nearest(path, measured[rows], chosen)
    t0_ns = int(round(path.t0 * 1e9))
    return RunSeries(
        stamp_ns=stamps,
        t=(stamps - t0_ns) / 1e9,
        label=label,
        reference=reference,
        measured=measured,
        contour_error=contour_error,
        contour_foot=foot,
        command=_match_by_stamp(stamps, command_stamps_ns, commands, 2, "command"),
        controller_eps_n=_match_by_stamp(
            stamps, contour_stamps_ns, contour_eps_n, 1, "contour error"
        )[:, 0],
    )


@dataclass(frozen=True)
class SegmentMetrics:
    """
    Error statistics over the samples of one label (or ``all`` scored labels), SI (m).

    max = max |x|, rms = sqrt(mean(x^2)); controller_* are over the samples that have a controller
    value (NaN when none has).
    """

    label: str
    samples: int
    contour_max: float
    contour_rms: float
    axial_x_max: float
    axial_x_rms: float
    axial_y_max: float
    axial_y_rms: float
    controller_samples: int
    controller_max: float
    controller_rms: float


def _max_rms(values: FloatArray) -> tuple[float, float]:
    if values.size == 0:
        return math.nan, math.nan
    return float(np.max(np.abs(values))), float(np.sqrt(np.mean(values**2)))


def _metrics(series: RunSeries, rows: NDArray[np.bool_], label: str) -> SegmentMetrics:
    axial = series.axial_error[rows]
    controller = series.controller_eps_n[rows]
    controller = controller[np.isfinite(controller)]
    contour_max, contour_rms = _max_rms(series.contour_error[rows])
    x_max, x_rms = _max_rms(axial[:, 0])
    y_max, y_rms = _max_rms(axial[:, 1])
    c_max, c_rms = _max_rms(controller)
    return SegmentMetrics(
        label,
        int(np.count_nonzero(rows)),
        contour_max,
        contour_rms,
        x_max,
        x_rms,
        y_max,
        y_rms,
        int(controller.size),
        c_max,
        c_rms,
    )


def segment_metrics(series: RunSeries, scored_labels: Sequence[str]) -> list[SegmentMetrics]:
    """
    Statistics per scored label present in the run, in the order given.

    ``all`` of them together.
    """
    if not scored_labels:
        raise ValueError(
            "scored_labels is empty; pass the labels to score, e.g. ('line', 'circle')"
        )
    present = [name for name in scored_labels if np.any(series.label == name)]
    if not present:
        raise ValueError(
            f"no measured sample lies on a scored segment {tuple(scored_labels)} "
            f"(labels seen: {sorted(set(series.label.tolist()))}); record the whole run"
        )
    rows = [_metrics(series, series.label == name, name) for name in present]
    rows.append(_metrics(series, np.isin(series.label, present), ALL_SCORED))
    return rows


def trial_metrics(
    series: RunSeries,
    first_ns: int,
    trial_ns: float,
    repetitions: int,
    scored_labels: Sequence[str],
) -> list[SegmentMetrics]:
    """
    Statistics of the scored samples of each trial (``trial 0``, ``trial 1``, ...), SI (m).

    Trial ``j`` holds the samples stamped in ``[first + j T, first + (j + 1) T)`` (``T =
    trial_ns``; ccc_paths.repetition); a trial without a scored sample is left out.
    """
    scored = np.isin(series.label, list(scored_labels))
    trial = np.floor((series.stamp_ns - first_ns) / trial_ns).astype(np.int64)
    rows = []
    for index in range(repetitions):
        chosen = scored & (trial == index)
        if np.any(chosen):
            rows.append(_metrics(series, chosen, f"trial {index}"))
    return rows


def choose_magnification(max_error: float, extent: float, fraction: float = 0.25) -> float:
    """
    Largest M from the 1-2-5 series (1, 2, 5, 10, 20, ...) with M * max_error <= fraction * extent.

    So the magnified error of a plot of the path (extent m across) fills at most ``fraction`` of
    it; 1 when the error is already that large or zero.
    """
    for value, what in ((max_error, "max_error"), (extent, "extent"), (fraction, "fraction")):
        if not math.isfinite(value) or value < 0.0:
            raise ValueError(f"{what} must be finite and >= 0 (m), got {value!r}")
    if max_error == 0.0 or extent == 0.0:
        return 1.0
    limit = fraction * extent / max_error
    if limit <= 1.0:
        return 1.0
    decade = 10.0 ** math.floor(math.log10(limit))
    return max(step * decade for step in (1.0, 2.0, 5.0) if step * decade <= limit * (1.0 + 1e-12))


def magnified_trace(
    reference_vertices: ArrayLike, measured: ArrayLike, magnification: float
) -> FloatArray:
    """
    F + M (A - F) (N, 2) m with F the nearest point of the reference polyline to each A.

    The actual path with its contour error magnified M times, drawn around the reference (paper
    figures 5-6).
    """
    if not math.isfinite(magnification) or magnification <= 0.0:
        raise ValueError(f"magnification must be finite and > 0, got {magnification!r}")
    actual = _points(measured, "measured")
    nearest, _ = project_onto_polyline(reference_vertices, actual)
    return nearest + magnification * (actual - nearest)


#: Window of the zero-phase moving average of the XY figure's filtered position (s): 9 samples at
#: 1 kHz, short against the paper's 1 s circle and a program's corners, 1/3 of white noise.
FILTER_WINDOW = 0.009


def _run_bounds(
    groups: Optional[ArrayLike], count: int
) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """First and last index of the run of equal ``groups`` values holding each sample."""
    if groups is None:
        return np.zeros(count, dtype=np.int64), np.full(count, count - 1, dtype=np.int64)
    group = np.asarray(groups)
    if group.shape != (count,):
        raise ValueError(f"groups must have shape ({count},), got {group.shape}")
    change = np.flatnonzero(group[1:] != group[:-1]) + 1
    starts = np.concatenate(([0], change)).astype(np.int64)
    ends = np.concatenate((change, [count])).astype(np.int64) - 1
    run = np.searchsorted(starts, np.arange(count), side="right") - 1
    return starts[run], ends[run]


def moving_average(
    values: ArrayLike, half: int, groups: Optional[ArrayLike] = None
) -> FloatArray:
    """
    Centred mean of 2 half + 1 samples along axis 0, shrunk symmetrically near an end.

    y_k = (1 / (2 h_k + 1)) sum_{j = k - h_k}^{k + h_k} x_j,  h_k = min(half, k - a_k, b_k - k)
    with [a_k, b_k] the run of consecutive samples around k whose ``groups`` value equals g_k (the
    whole series if None): symmetric at every sample, so zero phase (no lag), y = x for a constant
    or linear x, and no sample is averaged with one of another run (e.g. scored with unscored).
    """
    array = np.asarray(values, dtype=float)
    if isinstance(half, bool) or not isinstance(half, (int, np.integer)) or half < 0:
        raise ValueError(f"half must be an integer >= 0 (samples), got {half!r}")
    count = array.shape[0]
    if count == 0 or half == 0:
        return array.copy()
    k = np.arange(count)
    first, last = _run_bounds(groups, count)
    reach = np.minimum(np.minimum(k - first, last - k), half)
    summed = np.concatenate((np.zeros((1,) + array.shape[1:]), np.cumsum(array, axis=0)))
    shape = (count,) + (1,) * (array.ndim - 1)
    total = summed[k + reach + 1] - summed[k - reach]
    return total / (2 * reach + 1).reshape(shape)


def filtered_positions(
    t: ArrayLike,
    reference: ArrayLike,
    measured: ArrayLike,
    window: float = FILTER_WINDOW,
    groups: Optional[ArrayLike] = None,
) -> tuple[FloatArray, int]:
    """
    Filtered positions A_f = P - MA_n(P - A) (N, 2) m and the window n (samples).

    MA_n is :func:`moving_average` over n = 2 h + 1 samples, the odd n nearest window * f_s with
    f_s = 1 / median(t_{k+1} - t_k) (t in s, window in s), within runs of equal ``groups``.
    Averaging the axial error P - A instead of A keeps the filter from cutting the path's own
    corners (A_f = P exactly when A = P plus a constant offset); white noise of sigma leaves
    sigma / sqrt(n).
    """
    times = np.asarray(t, dtype=float)
    commanded = _points(reference, "reference")
    actual = _points(measured, "measured")
    if times.ndim != 1 or times.shape[0] != actual.shape[0] or commanded.shape != actual.shape:
        raise ValueError(
            f"t (N,), reference (N, 2) and measured (N, 2) must agree, got {times.shape}, "
            f"{commanded.shape} and {actual.shape}"
        )
    if not math.isfinite(window) or window < 0.0:
        raise ValueError(f"window must be finite and >= 0 (s), got {window!r}")
    steps = np.diff(times)
    period = float(np.median(steps)) if steps.size else 0.0
    half = int(round((window / period - 1.0) / 2.0)) if period > 0.0 else 0
    half = max(half, 0)
    return commanded - moving_average(commanded - actual, half, groups), 2 * half + 1


#: A scored arc at least this fraction of the scored length is a feature the magnified error
#: must not turn inside out (a program's circle); shorter arcs (corner fillets) are not.
FEATURE_ARC_FRACTION = 0.05


def feature_size(segments: Sequence[Segment]) -> float:
    """
    The size (m) a magnified contour error is judged against: min(extent, 2 R).

    extent is the larger side of the segments' bounding box (arcs by their outline), R the
    smallest radius of an arc that makes at least FEATURE_ARC_FRACTION of the total length, so
    choose_magnification(max error, feature_size) keeps the magnified error within a quarter of
    such a circle's diameter (it would cross the centre beyond R).
    """
    moving = [segment for segment in segments if not isinstance(segment, DwellSegment)]
    if not moving:
        return 0.0
    corners = np.concatenate([segment_outline(segment) for segment in moving])
    size = float(np.max(np.ptp(corners, axis=0)))
    arcs = [segment for segment in moving if isinstance(segment, ArcSegment)]
    lengths = {id(a): a.radius * min(abs(a.sweep), 2.0 * math.pi) for a in arcs}
    total = sum(lengths.values()) + sum(
        segment.length for segment in moving if isinstance(segment, LineSegment)
    )
    for arc in arcs:
        if lengths[id(arc)] >= FEATURE_ARC_FRACTION * total:
            size = min(size, 2.0 * arc.radius)
    return size


def segment_outline(segment: Segment, max_step: float = math.radians(0.5)) -> FloatArray:
    """
    Points (K, 2) m tracing a segment for drawing: a line's two ends, an arc every <= max_step rad.

    An arc's chord then departs from it by at most R (1 - cos(max_step / 2)) (1e-5 R at 0.5 deg);
    a dwell is its point.
    """
    if isinstance(segment, ArcSegment):
        steps = max(int(math.ceil(abs(segment.sweep) / max_step)), 2)
        angle = segment.start_angle + segment.sweep * np.linspace(0.0, 1.0, steps + 1)
        return np.stack(
            (
                segment.center[0] + segment.radius * np.cos(angle),
                segment.center[1] + segment.radius * np.sin(angle),
            ),
            axis=-1,
        )
    if isinstance(segment, LineSegment):
        return np.array([segment.start, segment.end], dtype=float)
    return np.array([segment.point], dtype=float)


def central_speed(
    t: ArrayLike, positions: ArrayLike, half: int, groups: Optional[ArrayLike] = None
) -> FloatArray:
    """
    Speed |A_{k+h} - A_{k-h}| / (t_{k+h} - t_{k-h}) (N,) m/s, h = half within the run of k.

    A central difference over 2 h samples: zero phase like the moving average, its noise falls as
    1 / h; near an end of the series or of a run of equal ``groups`` the difference becomes
    one-sided rather than reach into another run. t (N,) s, positions (N, 2) m; NaN where no time
    elapsed (a run of one sample).
    """
    times = np.asarray(t, dtype=float)
    points = _points(positions, "positions")
    if times.ndim != 1 or times.shape[0] != points.shape[0]:
        raise ValueError(
            f"t must be 1-D with one time per position, got {times.shape} and {points.shape}"
        )
    if isinstance(half, bool) or not isinstance(half, (int, np.integer)) or half < 1:
        raise ValueError(f"half must be an integer >= 1 (samples), got {half!r}")
    count = times.shape[0]
    k = np.arange(count)
    first, last = _run_bounds(groups, count)
    ahead, behind = np.minimum(k + half, last), np.maximum(k - half, first)
    elapsed = times[ahead] - times[behind]
    step = points[ahead] - points[behind]
    with np.errstate(divide="ignore", invalid="ignore"):
        speed = np.hypot(step[:, 0], step[:, 1]) / elapsed
    return np.where(elapsed > 0.0, speed, np.nan)
