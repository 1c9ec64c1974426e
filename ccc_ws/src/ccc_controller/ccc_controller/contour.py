"""Contour-error estimators: the distance from the actual position A to the commanded path.

Conventions (docs/architecture.md): SI units (m, 1/m); the axial error is ``e = P - A`` with P the
reference point on the path; ``t`` is the unit tangent at P, ``n = rot90(t) = (-t_y, t_x)`` the left
normal, ``kappa`` the signed curvature at P (> 0 when the path turns left, centre of curvature at
``P + n / kappa``). The error is split into its path components

    e_t = e . t,        e_n = e . n        (m).

Every estimator returns the signed contour error ``eps_n`` (m; positive when the path lies to the left
of A, i.e. the correction A -> path points along +n) and the vector ``eps_vec = eps_n * n`` (m) that
the cross-coupling gain multiplies (eq. 15). They differ in how much of the path's shape they use:

| estimator   | uses        | error vs the exact distance                                   |
| ----------- | ----------- | ------------------------------------------------------------- |
| linear      | t           | kappa e_t^2 / 2 + O(|e|^3 kappa^2)   (eqs. 13-14)             |
| circle      | t, kappa    | 0 on a circle (eq. 1); O(|e|^3 |dkappa/ds|) on other paths     |
| curvature   | t, kappa    | O(|e|^3 (kappa^2 + |dkappa/ds|))                              |

All functions broadcast over leading axes: ``error (..., 2)``, ``tangent (..., 2)``, ``curvature (...)``.
None of them is valid across a corner of the path (a tangent discontinuity): there the nearest
path point can lie on the other segment and every estimate is off by up to ``|e|``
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
    """Estimated contour error.

    ``vector (..., 2)`` m: ``eps_vec = eps_n * n``, the correction from A towards the path along the left
    normal n at P (for the linear estimator it is eq. 14, ``(I - t t^T) e``).
    ``signed (...)`` m: ``eps_n``, positive when the path lies to the left of A.
    """

    vector: FloatArray
    signed: FloatArray


def _path_components(error: FloatArray, tangent: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Split e into ``e_t = e . t`` and ``e_n = e . n = e_y t_x - e_x t_y`` (m), n the left normal."""
    tangent_x = tangent[..., 0]
    tangent_y = tangent[..., 1]
    error_x = error[..., 0]
    error_y = error[..., 1]
    along = error_x * tangent_x + error_y * tangent_y
    normal_component = error_y * tangent_x - error_x * tangent_y
    return along, normal_component


def _along_normal(signed: FloatArray, tangent: FloatArray) -> FloatArray:
    """``eps_n * n`` with ``n = (-t_y, t_x)`` (m).

    Written column by column: numpy broadcasting a ``(B, 1)`` operand against ``(..., 2)`` runs its
    inner loop over the axis of length 2, about 10x slower than these two length-B products.
    """
    vector = np.empty(np.broadcast_shapes(signed.shape, tangent.shape[:-1]) + (2,))
    np.multiply(signed, -tangent[..., 1], out=vector[..., 0])
    np.multiply(signed, tangent[..., 0], out=vector[..., 1])
    return vector


def _signed_linear(along: FloatArray, normal_component: FloatArray, curvature: FloatArray) -> FloatArray:
    """First-order estimate, eqs. (6), (13)-(14): ``eps_n = e_n`` (m); the curvature is not used."""
    return normal_component


def _signed_circle(along: FloatArray, normal_component: FloatArray, curvature: FloatArray) -> FloatArray:
    """Exact distance to the osculating circle, eq. (1), in a cancellation-free form (m).

    ``eps_n = (2 e_n + kappa (e_t^2 + e_n^2)) / (1 + sqrt((kappa e_t)^2 + (1 + kappa e_n)^2))``.
    """
    kappa_along = curvature * along
    one_plus_kappa_normal = 1.0 + curvature * normal_component
    numerator = 2.0 * normal_component + curvature * (along * along + normal_component * normal_component)
    denominator = 1.0 + np.sqrt(kappa_along * kappa_along + one_plus_kappa_normal * one_plus_kappa_normal)
    return numerator / denominator


def _signed_curvature(along: FloatArray, normal_component: FloatArray, curvature: FloatArray) -> FloatArray:
    """Second-order estimate ``eps_n = e_n + kappa e_t^2 / 2`` (m)."""
    return normal_component + 0.5 * curvature * along * along


_SIGNED_ESTIMATES: Final[dict[str, Callable[[FloatArray, FloatArray, FloatArray], FloatArray]]] = {
    "linear": _signed_linear,
    "circle": _signed_circle,
    "curvature": _signed_curvature,
}


def _as_vectors(name: str, value: ArrayLike, check_finite: bool) -> FloatArray:
    array = np.asarray(value, dtype=np.float64)
    if array.ndim == 0 or array.shape[-1] != 2:
        raise ValueError(f"{name} must have shape (..., 2) (x, y in the last axis); got shape {array.shape}")
    if check_finite and not np.isfinite(array).all():
        raise ValueError(f"{name} contains NaN or inf; pass finite values in metres")
    return array


def _check_unit(tangent: FloatArray) -> None:
    norm_squared = tangent[..., 0] ** 2 + tangent[..., 1] ** 2
    worst = float(np.max(np.abs(norm_squared - 1.0)))
    if worst > 2.0 * _UNIT_TANGENT_TOLERANCE:
        raise ValueError(
            f"tangent must be a unit vector (|t| = 1): max ||t|^2 - 1| = {worst:.3g}; "
            "normalise the path direction before estimating the contour error"
        )


def estimate_contour_error(
    method: str,
    error: ArrayLike,
    tangent: ArrayLike,
    curvature: ArrayLike,
    *,
    validate: bool = True,
) -> ContourError:
    """Contour error of ``method`` (one of ``ESTIMATORS``) for ``error = P - A`` (m) at a path point.

    ``tangent`` is the unit tangent at P, ``curvature`` the signed curvature at P (1/m; ignored by
    ``"linear"``). Returns ``eps_n`` (m) and ``eps_vec = eps_n * n`` (m).

    ``validate=False`` skips the finiteness and unit-tangent checks (about a third of the cost for large
    batches); only for callers that have already checked their inputs, such as the controller's step.
    """
    if method not in _SIGNED_ESTIMATES:
        raise ValueError(f"unknown contour-error estimator {method!r}; choose one of {ESTIMATORS}")
    error_array = _as_vectors("error", error, validate)
    tangent_array = _as_vectors("tangent", tangent, validate)
    curvature_array = np.asarray(curvature, dtype=np.float64)
    if validate:
        if not np.isfinite(curvature_array).all():
            raise ValueError("curvature contains NaN or inf; pass the signed curvature in 1/m (0 on a line)")
        _check_unit(tangent_array)
    along, normal_component = _path_components(error_array, tangent_array)
    try:
        signed = _SIGNED_ESTIMATES[method](along, normal_component, curvature_array)
    except ValueError as broadcast_error:
        raise ValueError(
            f"curvature shape {curvature_array.shape} does not broadcast with the error/tangent shape "
            f"{along.shape}; pass one curvature per point"
        ) from broadcast_error
    return ContourError(vector=_along_normal(signed, tangent_array), signed=signed)


def contour_error_linear(error: ArrayLike, tangent: ArrayLike) -> ContourError:
    """First-order contour error, eqs. (13)-(14): the component of e normal to the path at P.

        eps_vec = (I - t t^T) e = e_n n,     eps_n = e . n      (m)

    Exact when the path is a straight line. On a curved path the nearest path point is not on the
    tangent line; the estimate then misses the path's bending over the along-track offset ``e_t``:
    ``eps_exact - eps_n = kappa e_t^2 / 2 + O(|e|^3 kappa^2)`` (e.g. 12.5 nm for e_t = 100 nm on a
    400 nm radius circle).
    """
    return estimate_contour_error("linear", error, tangent, 0.0)


def contour_error_circle(error: ArrayLike, tangent: ArrayLike, curvature: ArrayLike) -> ContourError:
    """Eq. (1), ``eps = |A - C| - R``, evaluated exactly on the circle osculating the path at P.

    The osculating circle has centre ``C = P + n / kappa`` and radius ``R = 1 / |kappa|``; on a circular
    segment it is the circle itself, so this is eq. (1) without the expansions of eqs. (4)-(6).
    Derivation: ``A - C = -e - n / kappa = -(e_t t + (e_n + 1/kappa) n)``, hence

        |A - C|^2 - R^2 = e_t^2 + e_n^2 + 2 e_n / kappa.

    Dividing by ``|A - C| + R`` and multiplying numerator and denominator by ``|kappa|`` (using
    ``|kappa| |A - C| = sqrt((kappa e_t)^2 + (1 + kappa e_n)^2)``):

        |A - C| - R = sign(kappa) (2 e_n + kappa (e_t^2 + e_n^2)) / (1 + sqrt((kappa e_t)^2 + (1 + kappa e_n)^2)).

    The signed contour error along n is ``eps_n = sign(kappa) (|A - C| - R)`` (for a right turn the centre
    is on the right, so moving away from it is moving left), which removes the sign:

        eps_n = (2 e_n + kappa (e_t^2 + e_n^2)) / (1 + sqrt((kappa e_t)^2 + (1 + kappa e_n)^2))    (m)

    The denominator is >= 1, so there is no cancellation of ``|A - C|`` against ``R`` (which loses
    all digits when R >> |e|) and no division by kappa: at ``kappa = 0`` it is exactly ``e_n``, the linear
    estimate. ``eps_vec = eps_n n``. Exact on circles; on other smooth paths the error is
    ``O(|e|^3 |dkappa/ds|)`` (the osculating circle matches the path to second order).
    """
    return estimate_contour_error("circle", error, tangent, curvature)


def contour_error_curvature(error: ArrayLike, tangent: ArrayLike, curvature: ArrayLike) -> ContourError:
    """Second-order contour error, exact to O(|e|^2) on any smooth path.

    Near P the path is ``X(s) = P + s t + kappa s^2 / 2 n + O(s^3)``. In the frame (P; t, n) the actual
    position is ``A = (-e_t, -e_n)`` and the path is the graph ``y(x) = kappa x^2 / 2``; the offset of the
    path above A, measured along n at ``x = -e_t``, is ``kappa e_t^2 / 2 + e_n``. The distance to the
    curve is that offset times the cosine of the path's slope there (``kappa e_t``), i.e. it differs
    by ``O(kappa^2 |e|^3)``, and the neglected ``O(s^3)`` term of the path adds ``O(|dkappa/ds| |e|^3)``:

        eps_n = e_n + kappa e_t^2 / 2        (m),     eps_vec = eps_n n.

    On a circle the leading error is ``-kappa^2 e_t^2 e_n / 2`` (the third-order term of eq. 1's
    expansion), at most ``|e|^3 kappa^2 / (3 sqrt(3))``.
    """
    return estimate_contour_error("curvature", error, tangent, curvature)
