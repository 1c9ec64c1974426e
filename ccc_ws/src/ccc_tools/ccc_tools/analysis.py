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
magnitude of eq. 1). Samples outside [t0, end] get the labels ``before_start`` / ``after_end``
and are never scored. Per scored label the statistics are max |x| and RMS sqrt(mean(x^2)).

ROS-free: numpy only. SI units throughout (m, s, V); nm only where a report prints.
"""

from __future__ import annotations

from collections.abc import Collection, Sequence
from dataclasses import dataclass
import math
from typing import Any, Optional, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import cKDTree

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
    none).
    """

    stamp_ns: NDArray[np.int64]
    t: FloatArray
    label: NDArray[np.str_]
    reference: FloatArray
    measured: FloatArray
    contour_error: FloatArray
    command: FloatArray
    controller_eps_n: FloatArray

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
    for name in np.unique(label):
        rows = label == name
        if name in (BEFORE_START, AFTER_END):
            contour_error[rows] = path.distance(measured[rows])
        else:
            contour_error[rows] = path.distance(measured[rows], [str(name)])
    t0_ns = int(round(path.t0 * 1e9))
    return RunSeries(
        stamp_ns=stamps,
        t=(stamps - t0_ns) / 1e9,
        label=label,
        reference=reference,
        measured=measured,
        contour_error=contour_error,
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
