# SPDX-License-Identifier: Apache-2.0
"""
Contour-error estimators: the distance from the actual position A to the commanded path.

Conventions (docs/architecture.md): SI units (m, 1/m); the axial error is ``e = P - A`` with P the
reference point on the path; ``t`` is the unit tangent at P, ``n = rot90(t) = (-t_y, t_x)`` the
left normal, ``kappa`` the signed curvature at P (> 0 when the path turns left, centre of curvature
at ``P + n / kappa``). The error is split into its path components

    e_t = e . t,        e_n = e . n        (m).

Every estimator returns the signed contour error ``eps_n`` (m; positive when the path lies to the
left of A, i.e. the correction A -> path points along +n) and the vector ``eps_vec = eps_n * n``
(m) that the cross-coupling gain multiplies (eq. 15). They differ in how much of the path's shape
they use:

| estimator   | uses        | error vs the exact distance                                   |
| ----------- | ----------- | ------------------------------------------------------------- |
| linear      | t           | kappa e_t^2 / 2 + O(|e|^3 kappa^2)   (eqs. 13-14)             |
| circle      | t, kappa    | 0 on a circle (eq. 1); O(|e|^3 |dkappa/ds|) on other paths     |
| curvature   | t, kappa    | O(|e|^3 (kappa^2 + |dkappa/ds|))                              |

All functions broadcast over leading axes: ``error (..., 2)``, ``tangent (..., 2)``, ``curvature
(...)``. None of them is valid across a corner of the path (a tangent discontinuity): there the
nearest path point can lie on the other segment and every estimate is off by up to ``|e|``
(docs/controller.md, "The corner caveat").
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Final

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]

ESTIMATORS: Final[tuple[str, ...]] = ("linear", "circle", "curvature")

# |t| is checked against 1 to this tolerance: tangents come from normalised path derivatives
# (error ~1e-16); a looser mismatch means the caller passed a velocity, not a direction.
_UNIT_TANGENT_TOLERANCE: Final[float] = 1e-6


@dataclass(frozen=True, eq=False)
class ContourError:
    """
    Estimated contour error.

    ``vector (..., 2)`` m: ``eps_vec = eps_n * n``, the correction from A towards the path along
    the left normal n at P (for the linear estimator it is eq. 14, ``(I - t t^T) e``). ``signed
    (...)`` m: ``eps_n``, positive when the path lies to the left of A.
    """

    vector: FloatArray
    signed: FloatArray


def _normal_component(
    error_x: FloatArray, error_y: FloatArray, tangent_x: FloatArray, tangent_y: FloatArray
) -> FloatArray:
    """``e_n = e . n = e_y t_x - e_x t_y`` (m), n the left normal."""
    return error_y * tangent_x - error_x * tangent_y


def _signed_linear(
    error_x: FloatArray,
    error_y: FloatArray,
    tangent_x: FloatArray,
    tangent_y: FloatArray,
    curvature: FloatArray,
) -> FloatArray:
    """
    First-order estimate, eqs. (6), (13)-(14).

    ``eps_n = e_n`` (m); the curvature is not used.
    """
    return _normal_component(error_x, error_y, tangent_x, tangent_y)


def _signed_circle(
    error_x: FloatArray,
    error_y: FloatArray,
    tangent_x: FloatArray,
    tangent_y: FloatArray,
    curvature: FloatArray,
) -> FloatArray:
    """
    Exact distance to the osculating circle, eq. (1), in a cancellation-free form (m).

    ``eps_n = q / (1 + sqrt(1 + kappa q))`` with ``q = 2 e_n + kappa |e|^2``; ``1 + kappa q`` is
    ``(kappa e_t)^2 + (1 + kappa e_n)^2 = (|A - C| / R)^2``, clamped at 0 because rounding can take
    it a few ulp below 0 when A sits exactly at the centre.
    """
    normal_component = _normal_component(error_x, error_y, tangent_x, tangent_y)
    numerator = 2.0 * normal_component + curvature * (error_x * error_x + error_y * error_y)
    centre_distance_squared = np.maximum(1.0 + curvature * numerator, 0.0)
    return numerator / (1.0 + np.sqrt(centre_distance_squared))


def _signed_curvature(
    error_x: FloatArray,
    error_y: FloatArray,
    tangent_x: FloatArray,
    tangent_y: FloatArray,
    curvature: FloatArray,
) -> FloatArray:
    """Second-order estimate ``eps_n = e_n + kappa e_t^2 / 2`` (m)."""
    along = error_x * tangent_x + error_y * tangent_y
    return _normal_component(error_x, error_y, tangent_x, tangent_y) + (0.5 * curvature) * (
        along * along
    )


_SIGNED_ESTIMATES: Final[dict[str, Callable[..., FloatArray]]] = {
    "linear": _signed_linear,
    "circle": _signed_circle,
    "curvature": _signed_curvature,
}


def signed_contour_error(
    method: str,
    error_x: FloatArray,
    error_y: FloatArray,
    tangent_x: FloatArray,
    tangent_y: FloatArray,
    curvature: FloatArray,
) -> FloatArray:
    """
    Unchecked kernel of ``estimate_contour_error`` on components: ``eps_n`` (m) of ``method``.

    ``error_* = (P - A)_*`` (m), ``tangent_*`` the unit tangent's components, ``curvature`` (1/m),
    all broadcastable. No validation: for hot loops (the controller's step) whose inputs are
    already checked; a bad ``method`` raises ``KeyError``.
    """
    return _SIGNED_ESTIMATES[method](error_x, error_y, tangent_x, tangent_y, curvature)


def along_normal(signed: FloatArray, tangent: FloatArray) -> FloatArray:
    """
    ``eps_vec = eps_n n`` with ``n = (-t_y, t_x)``, shape ``(..., 2)`` (m).

    Written column by column: numpy broadcasting a ``(B, 1)`` operand against ``(..., 2)`` runs its
    inner loop over the axis of length 2, about 10x slower than these two length-B products.
    """
    vector = np.empty(np.broadcast_shapes(np.shape(signed), tangent.shape[:-1]) + (2,))
    np.multiply(signed, tangent[..., 1], out=vector[..., 0])
    np.negative(vector[..., 0], out=vector[..., 0])
    np.multiply(signed, tangent[..., 0], out=vector[..., 1])
    return vector


def _as_vectors(name: str, value: ArrayLike) -> FloatArray:
    array = np.asarray(value, dtype=np.float64)
    if array.ndim == 0 or array.shape[-1] != 2:
        raise ValueError(
            f"{name} must have shape (..., 2) (x, y in the last axis); got shape {array.shape}"
        )
    if not np.isfinite(array).all():
        raise ValueError(f"{name} contains NaN or inf; pass finite values in metres")
    return array


def check_unit_tangent(tangent: FloatArray) -> None:
    """
    Raise ``ValueError`` unless every tangent ``(..., 2)`` has ``| |t|^2 - 1 | <= 2e-6``.

    Tangents come from normalised path derivatives (error ~1e-16); a larger mismatch means the
    caller passed a velocity or an unnormalised direction, which would scale every estimate.
    """
    norm_squared = tangent[..., 0] * tangent[..., 0] + tangent[..., 1] * tangent[..., 1]
    worst = max(float(np.max(norm_squared)) - 1.0, 1.0 - float(np.min(norm_squared)))
    if not worst <= 2.0 * _UNIT_TANGENT_TOLERANCE:
        raise ValueError(
            f"tangent must be a unit vector (|t| = 1): max ||t|^2 - 1| = {worst:.3g}; "
            "normalise the path direction before estimating the contour error"
        )


def estimate_contour_error(
    method: str, error: ArrayLike, tangent: ArrayLike, curvature: ArrayLike
) -> ContourError:
    """
    Contour error of ``method`` (one of ``ESTIMATORS``) for ``error = P - A`` (m) at a path point.

    ``tangent`` is the unit tangent at P, ``curvature`` the signed curvature at P (1/m; ignored by
    ``"linear"``). Returns ``eps_n`` (m) and ``eps_vec = eps_n * n`` (m). Raises ``ValueError`` for
    an unknown method, non-finite values, a non-unit tangent or shapes that do not broadcast.
    """
    if method not in _SIGNED_ESTIMATES:
        raise ValueError(f"unknown contour-error estimator {method!r}; choose one of {ESTIMATORS}")
    error_array = _as_vectors("error", error)
    tangent_array = _as_vectors("tangent", tangent)
    curvature_array = np.asarray(curvature, dtype=np.float64)
    if not np.isfinite(curvature_array).all():
        raise ValueError(
            "curvature contains NaN or inf; pass the signed curvature in 1/m (0 on a line)"
        )
    check_unit_tangent(tangent_array)
    try:
        signed = signed_contour_error(
            method,
            error_array[..., 0],
            error_array[..., 1],
            tangent_array[..., 0],
            tangent_array[..., 1],
            curvature_array,
        )
    except ValueError as broadcast_error:
        raise ValueError(
            f"shapes do not broadcast: error {error_array.shape}, tangent {tangent_array.shape}, "
            f"curvature {curvature_array.shape}; pass one tangent and curvature per point"
        ) from broadcast_error
    return ContourError(vector=along_normal(signed, tangent_array), signed=np.asarray(signed))


def contour_error_linear(error: ArrayLike, tangent: ArrayLike) -> ContourError:
    """
    First-order contour error, eqs. (13)-(14): the component of e normal to the path at P.

        eps_vec = (I - t t^T) e = e_n n,     eps_n = e . n      (m)

    Exact when the path is a straight line. On a curved path the nearest path point is not on the
    tangent line; the estimate then misses the path's bending over the along-track offset ``e_t``:
    ``eps_exact - eps_n = kappa e_t^2 / 2 + O(|e|^3 kappa^2)`` (e.g. 12.5 nm for e_t = 100 nm on a
    400 nm radius circle).
    """
    return estimate_contour_error("linear", error, tangent, 0.0)


def contour_error_circle(
    error: ArrayLike, tangent: ArrayLike, curvature: ArrayLike
) -> ContourError:
    """
    Eq. (1), ``eps = |A - C| - R``, evaluated exactly on the circle osculating the path at P.

    The osculating circle has centre ``C = P + n / kappa`` and radius ``R = 1 / |kappa|``; on a
    circular segment it is the circle itself, so this is eq. (1) without the expansions of eqs.
    (4)-(6). Derivation: ``A - C = -e - n / kappa = -(e_t t + (e_n + 1/kappa) n)``, hence

        |A - C|^2 - R^2 = e_t^2 + e_n^2 + 2 e_n / kappa.

    Dividing by ``|A - C| + R`` and multiplying numerator and denominator by ``|kappa|`` (using
    ``|kappa| |A - C| = sqrt((kappa e_t)^2 + (1 + kappa e_n)^2)``):

        |A - C| - R = sign(kappa) (2 e_n + kappa (e_t^2 + e_n^2)) / (1 + sqrt((kappa e_t)^2 + (1 +
        kappa e_n)^2)).

    The signed contour error along n is ``eps_n = sign(kappa) (|A - C| - R)`` (for a right turn the
    centre is on the right, so moving away from it is moving left), which removes the sign:

        eps_n = (2 e_n + kappa (e_t^2 + e_n^2)) / (1 + sqrt((kappa e_t)^2 + (1 + kappa e_n)^2))
        (m)

    Because ``(kappa e_t)^2 + (1 + kappa e_n)^2 = 1 + kappa q`` with ``q = 2 e_n + kappa (e_t^2 +
    e_n^2)`` the numerator, the code evaluates ``eps_n = q / (1 + sqrt(1 + kappa q))`` (``e_t^2 +
    e_n^2 = |e|^2``). The denominator is >= 1, so there is no cancellation of ``|A - C|`` against
    ``R`` (which loses all digits when R >> |e|) and no division by kappa: at ``kappa = 0`` it is
    exactly ``e_n``, the linear estimate. ``eps_vec = eps_n n``. Exact on circles; on other smooth
    paths the error is ``O(|e|^3 |dkappa/ds|)`` (the osculating circle matches the path to second
    order).
    """
    return estimate_contour_error("circle", error, tangent, curvature)


def contour_error_curvature(
    error: ArrayLike, tangent: ArrayLike, curvature: ArrayLike
) -> ContourError:
    """
    Second-order contour error, exact to O(|e|^2) on any smooth path.

    Near P the path is ``X(s) = P + s t + kappa s^2 / 2 n + O(s^3)``. In the frame (P; t, n) the
    actual position is ``A = (-e_t, -e_n)`` and the path is the graph ``y(x) = kappa x^2 / 2``; the
    offset of the path above A, measured along n at ``x = -e_t``, is ``kappa e_t^2 / 2 + e_n``. The
    distance to the curve is that offset times the cosine of the path's slope there (``kappa
    e_t``), i.e. it differs by ``O(kappa^2 |e|^3)``, and the neglected ``O(s^3)`` term of the path
    adds ``O(|dkappa/ds| |e|^3)``:

        eps_n = e_n + kappa e_t^2 / 2        (m),     eps_vec = eps_n n.

    On a circle the leading error is ``-kappa^2 e_t^2 e_n / 2`` (the third-order term of eq. 1's
    expansion), at most ``|e|^3 kappa^2 / (3 sqrt(3))``.
    """
    return estimate_contour_error("curvature", error, tangent, curvature)
