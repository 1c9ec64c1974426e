# SPDX-License-Identifier: Apache-2.0
"""
The reference a controller consumes, in the exact form it travels on ``/ccc/reference``.

The trajectory publisher sends, per sample, the position P, the velocity dP/dt, the acceleration,
the yaw of the unit tangent (as a quaternion) and the heading rate (curvature x speed) in a
``trajectory_msgs/MultiDOFJointTrajectory``. :func:`reference_from_path` applies the same
encode/decode arithmetic to a sampled :class:`~ccc_paths.path.Path`, so the offline experiment and
a run through the ROS graph see bit-identical references. :class:`ReferenceBuffer` is the
controller side: it stores received chunks and answers "the reference at time t".

ROS-free: numpy only.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from typing import NamedTuple, Optional

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ccc_common.stamps import NS_PER_S
from ccc_paths.path import ContourPath


def sample_times_ns(t0_ns: int, sample_rate_hz: float, count: int) -> NDArray[np.int64]:
    """
    Absolute sample times t_k = t0 + round(k * 1e9 / f_s) in integer nanoseconds.

    Integer nanoseconds are what a ROS header stamp carries, so the driver's measurement stamps
    and the reference's sample times compare exactly.
    """
    k = np.arange(count, dtype=np.float64)
    return np.int64(t0_ns) + np.round(k * (NS_PER_S / sample_rate_hz)).astype(np.int64)


def sample_count(duration_s: float, sample_rate_hz: float) -> int:
    """
    Samples k = 0..N-1 at t_k = t0 + k / f_s covering ``duration_s`` (the last at or before it).

    The one definition shared by the trajectory publisher (how many samples it sends), the
    controller (where the reference ends) and the offline tools; the 1e-9 absorbs rounding of
    ``duration * f_s``.
    """
    return int(np.floor(duration_s * sample_rate_hz + 1e-9)) + 1


#: The most samples one path may have: about 1.1 kB each while it is built and published (1,005,001
#: samples peaked at 1.1 GiB, issue #21), so a path costs at most about 220 MiB: 200 s at 1 kHz.
MAX_REFERENCE_SAMPLES = 200_000


def sample_count_problem(duration_s: float, sample_rate_hz: float, what: str) -> Optional[str]:
    """Why a path of ``duration_s`` at ``sample_rate_hz`` is too long to sample, else None."""
    count = sample_count(duration_s, sample_rate_hz) if math.isfinite(duration_s) else math.inf
    if count <= MAX_REFERENCE_SAMPLES:
        return None
    return (
        f"{what} is {count} samples ({duration_s:.6g} s at {sample_rate_hz:g} Hz), limit "
        f"{MAX_REFERENCE_SAMPLES}: fewer turns, a faster path or a lower sample_rate"
    )


def encode_heading(tangent: NDArray[np.float64]) -> NDArray[np.float64]:
    """
    Encode unit tangents (N,2) as yaw quaternion components (N,2).

    (z, w) = (sin(theta/2), cos(theta/2)).
    """
    half_yaw = 0.5 * np.arctan2(tangent[..., 1], tangent[..., 0])
    return np.stack([np.sin(half_yaw), np.cos(half_yaw)], axis=-1)


def decode_heading(quaternion_zw: NDArray[np.float64]) -> NDArray[np.float64]:
    """Yaw quaternion (z, w) -> unit tangent (cos theta, sin theta) with theta = 2 atan2(z, w)."""
    yaw = 2.0 * np.arctan2(quaternion_zw[..., 0], quaternion_zw[..., 1])
    return np.stack([np.cos(yaw), np.sin(yaw)], axis=-1)


def encode_heading_rate(
    curvature: NDArray[np.float64], velocity: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Heading rate omega = kappa * |v| (rad/s): what ``velocities[0].angular.z`` carries."""
    return curvature * np.hypot(velocity[..., 0], velocity[..., 1])


def decode_curvature(
    heading_rate: NDArray[np.float64], velocity: NDArray[np.float64]
) -> NDArray[np.float64]:
    """
    Kappa = omega / |v| (1/m).

    0 where the reference is at rest (a point has no curvature to steer by).
    """
    speed = np.hypot(velocity[..., 0], velocity[..., 1])
    safe_speed = np.where(speed > 0.0, speed, 1.0)
    return np.where(speed > 0.0, heading_rate / safe_speed, 0.0)


class ReferencePoint(NamedTuple):
    """
    The reference at one time, in Python floats: what one control step reads.

    P = (x, y) (m), dP/dt (m/s), d2P/dt2 (m/s^2), the unit tangent, the signed curvature (1/m).
    """

    x: float
    y: float
    vx: float
    vy: float
    ax: float
    ay: float
    tx: float
    ty: float
    curvature: float

    def at_rest(self) -> "ReferencePoint":
        """The same point and heading, not moving: what is held before and after a path."""
        return self._replace(vx=0.0, vy=0.0, ax=0.0, ay=0.0, curvature=0.0)

    def as_reference(self, t_ns: int) -> "Reference":
        """This point as a one-row :class:`Reference` stamped ``t_ns``."""
        return Reference(
            np.array([t_ns], np.int64),
            np.array([[self.x, self.y]]),
            np.array([[self.vx, self.vy]]),
            np.array([[self.ax, self.ay]]),
            np.array([[self.tx, self.ty]]),
            np.array([self.curvature]),
        )


@dataclass(frozen=True)
class Reference:
    """
    Reference samples at absolute times ``t_ns`` (int64 ns).

    P (m), dP/dt (m/s), d2P/dt2 (m/s^2), unit tangent, signed curvature (1/m, left turn positive).
    """

    t_ns: NDArray[np.int64]
    position: NDArray[np.float64]
    velocity: NDArray[np.float64]
    acceleration: NDArray[np.float64]
    tangent: NDArray[np.float64]
    curvature: NDArray[np.float64]

    def __len__(self) -> int:
        return int(self.t_ns.shape[0])

    def point(self, index: int) -> ReferencePoint:
        """Row ``index`` as floats."""
        (x, y), (vx, vy), (ax, ay), (tx, ty) = (
            self.position[index].tolist(),
            self.velocity[index].tolist(),
            self.acceleration[index].tolist(),
            self.tangent[index].tolist(),
        )
        return ReferencePoint(x, y, vx, vy, ax, ay, tx, ty, self.curvature[index].item())

    def row(self, index: int) -> "Reference":
        s = slice(index, index + 1)
        return Reference(
            self.t_ns[s],
            self.position[s],
            self.velocity[s],
            self.acceleration[s],
            self.tangent[s],
            self.curvature[s],
        )


def reference_from_path(path: ContourPath, t_ns: ArrayLike) -> Reference:
    """Sample ``path`` at absolute times ``t_ns`` (ns) via the wire encoding of /ccc/reference."""
    times_ns = np.asarray(t_ns, dtype=np.int64)
    sample = path.sample(times_ns / NS_PER_S)
    heading = encode_heading(sample.tangent)
    heading_rate = encode_heading_rate(sample.curvature, sample.velocity)
    return Reference(
        times_ns,
        sample.position,
        sample.velocity,
        sample.acceleration,
        decode_heading(heading),
        decode_curvature(heading_rate, sample.velocity),
    )


class ReferenceBuffer:
    """
    Received reference samples of one trajectory (identified by its start time t0), by time.

    ``lookup(t)`` returns the sample stamped exactly ``t`` when there is one (the normal case: the
    trajectory is sampled on the control grid); between two samples it interpolates linearly;
    before the first sample it holds the first point and after ``end_ns`` (when known) the last,
    at rest.
    Inside a gap that has not arrived yet, it returns ``None`` so the caller can wait.
    """

    def __init__(self) -> None:
        self.t0_ns: Optional[int] = None
        self._ends: dict[int, int] = {}
        self._chunks: dict[int, Reference] = {}
        self._merged: Optional[Reference] = None
        self._typical_period = NS_PER_S
        # of the merged samples, read once per merge: the first and last times (int ns), the
        # points held before and after them, and the row of the last exact hit
        self._first_ns = self._last_ns = 0
        self._rest_first = self._rest_last = ReferencePoint(*(0.0,) * 9)
        self._hint = -1

    def insert(self, t0_ns: int, chunk: Reference) -> None:
        """Add one chunk. A chunk of a different trajectory (new t0) replaces everything held."""
        if len(chunk) == 0:
            return
        if self.t0_ns != t0_ns:
            self.t0_ns = t0_ns
            self._chunks.clear()
        self._chunks[int(chunk.t_ns[0])] = chunk
        self._merged = None

    def set_end(self, t0_ns: int, end_ns: int) -> None:
        """
        Set the absolute time of the last sample of the trajectory starting at ``t0_ns``.

        After it the last point is held; it may be announced before or after the chunks arrive.
        """
        self._ends[int(t0_ns)] = int(end_ns)

    @property
    def end_ns(self) -> Optional[int]:
        return None if self.t0_ns is None else self._ends.get(self.t0_ns)

    @property
    def samples(self) -> Optional[Reference]:
        if self._merged is None and self._chunks:
            parts = [self._chunks[k] for k in sorted(self._chunks)]
            self._merged = Reference(
                *(
                    np.concatenate([getattr(p, f) for p in parts])
                    for f in (
                        "t_ns",
                        "position",
                        "velocity",
                        "acceleration",
                        "tangent",
                        "curvature",
                    )
                )
            )
            merged = self._merged
            times = merged.t_ns
            self._typical_period = (
                int(np.median(np.diff(times[:64]))) if len(times) > 1 else NS_PER_S
            )
            self._first_ns, self._last_ns = int(times[0]), int(times[-1])
            self._rest_first = merged.point(0).at_rest()
            self._rest_last = merged.point(len(merged) - 1).at_rest()
            self._hint = -1
        return self._merged

    def lookup(self, t_ns: int) -> Optional[Reference]:
        """:meth:`point` as a one-row :class:`Reference` stamped ``t_ns`` (None: wait)."""
        point = self.point(t_ns)
        return None if point is None else point.as_reference(t_ns)

    def point(self, t_ns: int) -> Optional[ReferencePoint]:
        """
        The reference at ``t_ns`` (int ns) as floats, by the rules above; None: wait for it.

        The control step's hot path (one call per sample, no arrays built): the row after the
        last exact hit is tried first, since lockstep and a sampled path walk the grid forward.
        """
        ref = self.samples
        if ref is None:
            return None
        if t_ns <= self._first_ns:
            return self._rest_first
        if t_ns >= self._last_ns:
            if t_ns == self._last_ns:
                return ref.point(len(ref) - 1)
            complete = self.end_ns is not None and self._last_ns >= self.end_ns
            return self._rest_last if complete else None
        times = ref.t_ns
        i = self._hint + 1
        if not 0 < i < len(ref) or times[i] != t_ns:
            i = int(np.searchsorted(times, t_ns, side="left"))
        if times[i] == t_ns:
            self._hint = i
            return ref.point(i)
        period = times[i] - times[i - 1]
        if period > 4 * self._typical_period:
            return None  # a chunk in between has not arrived yet
        w = (t_ns - times[i - 1]) / period
        return _interpolated(ref, i - 1, float(w))


def _interpolated(ref: Reference, lo: int, w: float) -> ReferencePoint:
    """
    The reference between rows ``lo`` and ``lo + 1``: ``(1 - w) a + w b``, the tangent renormed.

    In Python floats (the same IEEE operations as the arrays' ``(1.0 - w) * a + w * b``): a
    real-time sample is never on the grid, so this runs every period, and numpy's per-call cost on
    arrays of two numbers made it a sixth of the controller's time.
    """
    a = 1.0 - w
    rows = slice(lo, lo + 2)
    (px0, py0), (px1, py1) = ref.position[rows].tolist()
    (vx0, vy0), (vx1, vy1) = ref.velocity[rows].tolist()
    (ax0, ay0), (ax1, ay1) = ref.acceleration[rows].tolist()
    (tx0, ty0), (tx1, ty1) = ref.tangent[rows].tolist()
    k0, k1 = ref.curvature[rows].tolist()
    tx, ty = a * tx0 + w * tx1, a * ty0 + w * ty1
    norm = math.sqrt(tx * tx + ty * ty)
    return ReferencePoint(
        a * px0 + w * px1,
        a * py0 + w * py1,
        a * vx0 + w * vx1,
        a * vy0 + w * vy1,
        a * ax0 + w * ax1,
        a * ay0 + w * ay1,
        tx / norm,
        ty / norm,
        a * k0 + w * k1,
    )
