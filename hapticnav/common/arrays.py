"""Checks of array arguments: the inputs a function is called with (points, vectors, poses,
images), not configuration (no Drake import).

Each ``as_*`` returns the value as the array the caller computes with, or raises ``ValueError``
naming the argument, the offending value (or its shape/dtype) and what is allowed. A scalar
argument is checked with the ``check_*`` of :mod:`hapticnav.common.errors`; a scenario section's
values are checked once, by its ``validate(prefix)``, when the scenario is loaded
(``docs/design.md``, section 5).
"""

from __future__ import annotations

import math

import numpy as np

#: Tolerance on ``R^T R - I`` and ``det(R) - 1`` when a 4x4 matrix is checked to be a rigid
#: transform (dimensionless; odometry poses in float64 are orthonormal to ~1e-12).
RIGID_TOLERANCE = 1e-6


def _describe(value) -> str:
    """Short description of an array-like value for error messages."""
    if isinstance(value, np.ndarray):
        if value.size <= 6:
            return f"array {value.tolist()!r} (dtype {value.dtype})"
        return f"array of shape {value.shape} (dtype {value.dtype})"
    text = repr(value)
    return text if len(text) <= 80 else text[:77] + "..."


def _float_array(value, name: str, what: str) -> np.ndarray:
    """``value`` as a float64 array; ValueError ``{name} must be {what}`` if it is not numeric."""
    try:
        return np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as error:
        raise ValueError(f"{name} must be {what}; got {_describe(value)}") from error


def as_points(value, name: str, dim: int = 3, allow_empty: bool = True) -> np.ndarray:
    """Return ``value`` as a finite float64 array of shape (N, dim); raise ValueError otherwise."""
    array = _float_array(value, name, f"a numeric array of shape (N, {dim})")
    if array.ndim == 1 and array.size == 0:
        array = array.reshape(0, dim)
    if array.ndim != 2 or array.shape[1] != dim:
        raise ValueError(f"{name} must have shape (N, {dim}); got shape {array.shape}")
    if not allow_empty and array.shape[0] == 0:
        raise ValueError(f"{name} must hold at least one row; got shape {array.shape}")
    if not np.all(np.isfinite(array)):
        bad = int(np.count_nonzero(~np.isfinite(array)))
        raise ValueError(f"{name} must be finite; got {bad} NaN/inf entries in {_describe(array)}")
    return array


def as_vector(value, name: str, size: int = 3) -> np.ndarray:
    """Return ``value`` as a finite float64 vector of shape (size,); raise ValueError otherwise."""
    array = _float_array(value, name, f"a numeric vector of shape ({size},)")
    if array.shape != (size,):
        raise ValueError(f"{name} must have shape ({size},); got shape {array.shape}")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{name} must be finite; got {_describe(array)}")
    return array


def as_pose(value, name: str) -> np.ndarray:
    """Return ``value`` as a float64 4x4 rigid transform; raise ValueError if it is not one.

    A rigid transform has a rotation block with ``R^T R = I`` and ``det R = +1`` (within
    :data:`RIGID_TOLERANCE`), a finite translation and a last row ``[0, 0, 0, 1]``.
    """
    X = _float_array(value, name, "a 4x4 homogeneous rigid transform")
    if X.shape != (4, 4):
        raise ValueError(f"{name} must be a 4x4 homogeneous rigid transform; got shape {X.shape}")
    # Pure-Python arithmetic on the 16 entries: ~5x faster than numpy calls on a 4x4 (this
    # check runs on every pose of the per-frame path).
    rows = X.tolist()
    (a, b, c, x), (d, e, f, y), (g, h, i, z), last = rows
    if not all(map(math.isfinite, (a, b, c, x, d, e, f, y, g, h, i, z, *last))):
        raise ValueError(f"{name} must be finite; got {rows!r}")
    # |R^T R - I| over the columns (a, d, g), (b, e, h), (c, f, i).
    orthonormal_error = max(
        abs(a * a + d * d + g * g - 1.0),
        abs(b * b + e * e + h * h - 1.0),
        abs(c * c + f * f + i * i - 1.0),
        abs(a * b + d * e + g * h),
        abs(a * c + d * f + g * i),
        abs(b * c + e * f + h * i),
    )
    determinant = a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g)
    last_row_error = max(abs(last[0]), abs(last[1]), abs(last[2]), abs(last[3] - 1.0))
    if (
        orthonormal_error > RIGID_TOLERANCE
        or abs(determinant - 1.0) > RIGID_TOLERANCE
        or last_row_error > RIGID_TOLERANCE
    ):
        raise ValueError(
            f"{name} must be a rigid transform (R^T R = I, det R = 1, last row [0 0 0 1]); "
            f"got |R^T R - I|max = {orthonormal_error:.3g}, det R = {determinant:.6g}, "
            f"last row {last!r}"
        )
    return X


def as_gray_image(value, name: str) -> np.ndarray:
    """Return ``value`` as a C-contiguous 2-D uint8 image; raise ValueError otherwise."""
    if not isinstance(value, np.ndarray):
        raise ValueError(f"{name} must be a numpy uint8 array of shape (H, W); got {type(value)}")
    if value.dtype != np.uint8:
        raise ValueError(
            f"{name} must have dtype uint8 (a grayscale image); got dtype {value.dtype}"
        )
    if value.ndim != 2:
        raise ValueError(
            f"{name} must be a 2-D grayscale image of shape (H, W); got shape {value.shape}"
        )
    if value.shape[0] < 1 or value.shape[1] < 1:
        raise ValueError(f"{name} must not be empty; got shape {value.shape}")
    return np.ascontiguousarray(value)
