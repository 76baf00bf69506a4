"""Unit-quaternion helpers: the one quaternion convention of the package (no rclpy).

Convention
----------
* Arrays of shape (4,) (or (n, 4) where a function says so) in ROS order ``(x, y, z, w)``,
  Hamilton product, ``q * v * q^-1`` rotates v.
* q and -q are one rotation. Every quaternion the package normalises is made canonical:
  unit norm and ``w >= 0`` (:func:`normalized`, and :func:`normalized_scalar` on the
  generator's per-pose path). Laws that compare two orientations take the short way
  regardless of sign (:func:`slerp`, :func:`world_error`).
* A quaternion counts as unit when its norm is within :data:`UNIT_TOLERANCE` of 1 (ROS
  publishers round); zero or non-finite quaternions are errors, never silently the identity.

TF composition, demonstration averaging, the model file and the generator's orientation law all
use this module. Rotation vectors (axis times angle, radians) are arrays of shape (3,).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]

IDENTITY_QUATERNION: FloatArray = np.array([0.0, 0.0, 0.0, 1.0])

UNIT_TOLERANCE = 1e-3
"""Largest accepted distance of a quaternion's norm from 1 (rounding, not a broken message)."""

# Below this rotation angle exp/log use their series so that tiny errors do not divide by ~0.
_SMALL_ANGLE = 1e-8


def is_valid_quaternion(quaternion: ArrayLike, *, tolerance: float = UNIT_TOLERANCE) -> bool:
    """Return whether ``quaternion`` is finite and of unit norm within ``tolerance``.

    Parameters
    ----------
    quaternion : array, shape (4,)
        Candidate quaternion ``(x, y, z, w)``.
    tolerance : float
        Allowed deviation of the norm from 1 (ROS publishers round their values).

    Returns
    -------
    bool
        True when the quaternion can be used as an orientation.
    """
    q = np.asarray(quaternion, dtype=float)
    if q.shape != (4,) or not np.all(np.isfinite(q)):
        return False
    return abs(float(np.linalg.norm(q)) - 1.0) <= tolerance


def normalized(quaternion: ArrayLike) -> FloatArray:
    """Return quaternions scaled to unit norm and made canonical (``w >= 0``).

    Parameters
    ----------
    quaternion : array, shape (4,) or (n, 4)
        Non-zero, finite quaternions ``(x, y, z, w)``.

    Returns
    -------
    array, shape (4,) or (n, 4)
        Unit quaternions with non-negative scalar part.

    Raises
    ------
    ValueError
        A zero or non-finite quaternion (naming the first one).
    """
    q = np.asarray(quaternion, dtype=float)
    norms = np.linalg.norm(q, axis=-1, keepdims=True)
    bad = ~(np.isfinite(norms) & (norms > 0.0))
    if bad.any():
        first = q.reshape(-1, 4)[int(np.flatnonzero(bad.reshape(-1))[0])]
        raise ValueError(f'cannot normalize quaternion {first.tolist()}')
    unit = q / norms
    return np.where(unit[..., 3:4] < 0.0, -unit, unit)


def normalized_scalar(x: float, y: float, z: float, w: float
                      ) -> tuple[float, float, float, float] | None:
    """:func:`normalized` on plain floats for one (near-)unit quaternion, or None if invalid.

    The generator's per-pose path: no allocation. Invalid means non-finite, or a norm more
    than :data:`UNIT_TOLERANCE` away from 1 (a broken message, not rounding).

    Parameters
    ----------
    x, y, z, w : float
        The quaternion.

    Returns
    -------
    tuple of 4 float or None
        The canonical unit quaternion.
    """
    norm = math.sqrt(x * x + y * y + z * z + w * w)
    if not (math.isfinite(norm) and abs(norm - 1.0) <= UNIT_TOLERANCE):
        return None
    if w < 0.0:
        norm = -norm
    return x / norm, y / norm, z / norm, w / norm


def multiply(first: ArrayLike, second: ArrayLike) -> FloatArray:
    """Return the Hamilton product ``first * second`` (apply ``second``, then ``first``).

    Parameters
    ----------
    first, second : array, shape (4,) or (n, 4)
        Quaternions ``(x, y, z, w)``; broadcast against each other.

    Returns
    -------
    array, shape (4,) or (n, 4)
        The product quaternions.
    """
    ax, ay, az, aw = np.moveaxis(np.asarray(first, dtype=float), -1, 0)
    bx, by, bz, bw = np.moveaxis(np.asarray(second, dtype=float), -1, 0)
    return np.stack([aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw,
                     aw * bw - ax * bx - ay * by - az * bz], axis=-1)


def conjugate(quaternion: ArrayLike) -> FloatArray:
    """Return the conjugate (the inverse of a unit quaternion).

    Parameters
    ----------
    quaternion : array, shape (4,) or (n, 4)
        Quaternions ``(x, y, z, w)``.

    Returns
    -------
    array, shape (4,) or (n, 4)
        ``(-x, -y, -z, w)``.
    """
    return np.asarray(quaternion, dtype=float) * np.array([-1.0, -1.0, -1.0, 1.0])


def rotate(quaternion: ArrayLike, vectors: ArrayLike) -> FloatArray:
    """Rotate ``vectors`` by unit quaternions.

    Parameters
    ----------
    quaternion : array, shape (4,) or (n, 4)
        Unit quaternions ``(x, y, z, w)``.
    vectors : array, shape (3,) or (n, 3)
        Vectors to rotate.

    Returns
    -------
    array, shape (3,) or (n, 3)
        The rotated vectors.
    """
    q = np.asarray(quaternion, dtype=float)
    v = np.asarray(vectors, dtype=float)
    u, w = q[..., :3], q[..., 3:4]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def _quadratic_map() -> FloatArray:
    """(16, 9): the entries of R as quadratic forms of a unit q (``q q^T`` flattened)."""
    x, y, z, w = range(4)
    # R entry (i, j) -> (coefficient, a, b) terms of q_a q_b; 1 = |q|^2 on the diagonal.
    terms = {
        (0, 0): [(1, x, x), (-1, y, y), (-1, z, z), (1, w, w)],
        (0, 1): [(2, x, y), (-2, w, z)], (0, 2): [(2, x, z), (2, w, y)],
        (1, 0): [(2, x, y), (2, w, z)],
        (1, 1): [(-1, x, x), (1, y, y), (-1, z, z), (1, w, w)],
        (1, 2): [(2, y, z), (-2, w, x)], (2, 0): [(2, x, z), (-2, w, y)],
        (2, 1): [(2, y, z), (2, w, x)],
        (2, 2): [(-1, x, x), (-1, y, y), (1, z, z), (1, w, w)],
    }
    table = np.zeros((16, 9))
    for (i, j), products in terms.items():
        for coefficient, a, b in products:
            table[4 * a + b, 3 * i + j] += coefficient
    return table


def _shepperd_forms() -> tuple[FloatArray, FloatArray, FloatArray]:
    """Return the affine maps of Shepperd's method on R's 9 entries (row-major).

    ``(9, 16)`` and ``(16,)``: to the four forms ``4 q_k q`` (k = x, y, z, w); ``(9, 4)``: to
    R00, R11, R22 and the trace, the largest of which says which form is accurate.
    """
    entry = {(i, j): 3 * i + j for i in range(3) for j in range(3)}
    # form k, component c -> (sign, entry) terms; plus 1 where c == k.
    forms = [
        [[(1, (0, 0)), (-1, (1, 1)), (-1, (2, 2))], [(1, (0, 1)), (1, (1, 0))],
         [(1, (0, 2)), (1, (2, 0))], [(1, (2, 1)), (-1, (1, 2))]],
        [[(1, (0, 1)), (1, (1, 0))], [(-1, (0, 0)), (1, (1, 1)), (-1, (2, 2))],
         [(1, (1, 2)), (1, (2, 1))], [(1, (0, 2)), (-1, (2, 0))]],
        [[(1, (0, 2)), (1, (2, 0))], [(1, (1, 2)), (1, (2, 1))],
         [(-1, (0, 0)), (-1, (1, 1)), (1, (2, 2))], [(1, (1, 0)), (-1, (0, 1))]],
        [[(1, (2, 1)), (-1, (1, 2))], [(1, (0, 2)), (-1, (2, 0))],
         [(1, (1, 0)), (-1, (0, 1))], [(1, (0, 0)), (1, (1, 1)), (1, (2, 2))]],
    ]
    linear, constant = np.zeros((9, 16)), np.zeros(16)
    for k, form in enumerate(forms):
        constant[4 * k + k] = 1.0
        for c, terms in enumerate(form):
            for sign, ij in terms:
                linear[entry[ij], 4 * k + c] += sign
    choice = np.zeros((9, 4))
    for k, ij in enumerate([(0, 0), (1, 1), (2, 2)]):
        choice[entry[ij], k] = 1.0
        choice[entry[ij], 3] = 1.0
    return linear, constant, choice


_TO_MATRIX = _quadratic_map()
_FROM_MATRIX, _FROM_MATRIX_CONSTANT, _FROM_MATRIX_CHOICE = _shepperd_forms()


def to_matrix(quaternion: ArrayLike) -> FloatArray:
    """Return the rotation matrices of unit quaternions.

    Parameters
    ----------
    quaternion : array, shape (..., 4)
        Unit quaternions ``(x, y, z, w)``.

    Returns
    -------
    array, shape (..., 3, 3)
        ``R`` with ``R v`` = :func:`rotate` ``(q, v)``.
    """
    q = np.asarray(quaternion, dtype=float)
    # A few array operations whatever the batch: one outer product and one matrix product.
    outer = (q[..., :, None] * q[..., None, :]).reshape(*q.shape[:-1], 16)
    return (outer @ _TO_MATRIX).reshape(*q.shape[:-1], 3, 3)


def from_matrix(matrix: ArrayLike) -> FloatArray:
    """Return the canonical unit quaternions of rotation matrices (Shepperd's method).

    Parameters
    ----------
    matrix : array, shape (..., 3, 3)
        Rotation matrices (orthonormal, determinant 1, to rounding).

    Returns
    -------
    array, shape (..., 4)
        Unit quaternions ``(x, y, z, w)`` with ``w >= 0`` (:func:`normalized`).
    """
    r = np.asarray(matrix, dtype=float)
    batch = r.shape[:-2]
    entries = r.reshape(-1, 9)
    # Four forms proportional to q; the one built on the largest of x, y, z, w is accurate.
    forms = (entries @ _FROM_MATRIX + _FROM_MATRIX_CONSTANT).reshape(-1, 4, 4)
    largest = np.argmax(entries @ _FROM_MATRIX_CHOICE, axis=1)
    chosen = forms[np.arange(len(forms)), largest]
    return normalized(chosen.reshape(*batch, 4))


def slerp(first: ArrayLike, second: ArrayLike, fraction: ArrayLike) -> FloatArray:
    """Interpolate spherically between unit quaternions, the short way round.

    Parameters
    ----------
    first, second : array, shape (n, 4)
        Unit quaternions at fraction 0 and 1.
    fraction : array, shape (n,)
        Where to interpolate, in [0, 1].

    Returns
    -------
    array, shape (n, 4)
        Unit quaternions.
    """
    q0 = np.asarray(first, dtype=float)
    q1 = np.asarray(second, dtype=float)
    t = np.asarray(fraction, dtype=float)
    dot = np.sum(q0 * q1, axis=-1)
    # q and -q are the same rotation: take the short way round.
    q1 = np.where(dot[:, None] < 0.0, -q1, q1)
    theta = np.arccos(np.clip(np.abs(dot), -1.0, 1.0))
    sin_theta = np.sin(theta)
    near = sin_theta < 1e-9
    safe = np.where(near, 1.0, sin_theta)
    w0 = np.where(near, 1.0 - t, np.sin((1.0 - t) * theta) / safe)
    w1 = np.where(near, t, np.sin(t * theta) / safe)
    return normalized(w0[:, None] * q0 + w1[:, None] * q1)


def log_map(quaternion: ArrayLike) -> FloatArray:
    """Return the rotation vector of a unit quaternion (shortest rotation, angle in [0, pi]).

    Parameters
    ----------
    quaternion : array, shape (4,)
        Unit quaternion ``(x, y, z, w)``.

    Returns
    -------
    array, shape (3,)
        Axis times angle in radians.
    """
    q = normalized(quaternion)
    vector = q[:3]
    sin_half = float(np.linalg.norm(vector))
    if sin_half < _SMALL_ANGLE:
        return 2.0 * vector
    angle = 2.0 * math.atan2(sin_half, float(q[3]))
    return vector * (angle / sin_half)


def exp_map(rotation_vector: ArrayLike) -> FloatArray:
    """Return the unit quaternion of a rotation vector (inverse of :func:`log_map`).

    Parameters
    ----------
    rotation_vector : array, shape (3,)
        Axis times angle in radians.

    Returns
    -------
    array, shape (4,)
        Unit quaternion ``(x, y, z, w)``.
    """
    r = np.asarray(rotation_vector, dtype=float)
    angle = float(np.linalg.norm(r))
    if angle < _SMALL_ANGLE:
        return normalized(np.array([0.5 * r[0], 0.5 * r[1], 0.5 * r[2], 1.0]))
    axis_scale = math.sin(0.5 * angle) / angle
    return np.array([r[0] * axis_scale, r[1] * axis_scale, r[2] * axis_scale,
                     math.cos(0.5 * angle)])


def relative_rotation(goal: ArrayLike, orientation: ArrayLike) -> FloatArray:
    """Return ``r = log(goal^-1 q)``: the rotation vector of q seen from goal (|r| <= pi).

    The pose-space coordinates of an orientation (trainer, generator and tests share them).

    Parameters
    ----------
    goal : array, shape (4,)
    orientation : array, shape (4,) or (n, 4)

    Returns
    -------
    array, shape (3,) or (n, 3)
    """
    product = multiply(conjugate(goal), orientation)
    return log_map(product) if product.ndim == 1 else rotation_vectors(product)


def rotation_vectors(quaternions: ArrayLike) -> FloatArray:
    """:func:`log_map` of many unit quaternions.

    Parameters
    ----------
    quaternions : array, shape (n, 4)
        Unit quaternions ``(x, y, z, w)``; q and -q give the same (shortest) rotation vector.

    Returns
    -------
    array, shape (n, 3)
        Axis times angle, angles in [0, pi].
    """
    q = normalized(np.asarray(quaternions, dtype=float).reshape(-1, 4))
    sin_half = np.linalg.norm(q[:, :3], axis=1)
    angle = 2.0 * np.arctan2(sin_half, q[:, 3])
    small = sin_half < _SMALL_ANGLE
    scale = np.where(small, 2.0, angle / np.where(small, 1.0, sin_half))
    return q[:, :3] * scale[:, None]


def hemisphere_continuous(quaternions: ArrayLike) -> FloatArray:
    """Flip signs along a sequence so that consecutive quaternions have a non-negative dot.

    Recorders may publish q or -q (the same rotation) at will; interpolating between such
    neighbours component-wise would pass through zero. This picks one continuous sign.

    Parameters
    ----------
    quaternions : array, shape (n, 4)
        Quaternions ``(x, y, z, w)`` in time order.

    Returns
    -------
    array, shape (n, 4)
        The same rotations, signs continuous from the first one.
    """
    q = np.array(quaternions, dtype=float).reshape(-1, 4)
    if q.shape[0] < 2:
        return q
    flips = np.cumsum(np.sum(q[1:] * q[:-1], axis=1) < 0.0) % 2
    q[1:][flips == 1] *= -1.0
    return q


def right_jacobian(rotation_vector: ArrayLike) -> FloatArray:
    """Return the SO(3) right Jacobian J_r(r) (body angular velocity = J_r(r) r_dot).

    For ``q(t) = q_0 * exp(r(t))`` the angular velocity in the body frame of q is
    ``J_r(r) dr/dt`` and in the world frame ``R(q) J_r(r) dr/dt``, with
    ``J_r(r) = I - (1 - cos t) / t^2 [r]x + (t - sin t) / t^3 [r]x^2`` and ``t = |r|``.

    Parameters
    ----------
    rotation_vector : array, shape (3,)
        Axis times angle (radians).

    Returns
    -------
    array, shape (3, 3)
    """
    r = np.asarray(rotation_vector, dtype=float).reshape(3)
    angle = float(np.linalg.norm(r))
    skew = np.array([[0.0, -r[2], r[1]], [r[2], 0.0, -r[0]], [-r[1], r[0], 0.0]])
    if angle < 1e-4:  # series: the closed form loses digits near 0
        a, b = 0.5 - angle * angle / 24.0, 1.0 / 6.0 - angle * angle / 120.0
    else:
        a = (1.0 - math.cos(angle)) / (angle * angle)
        b = (angle - math.sin(angle)) / angle**3
    return np.eye(3) - a * skew + b * (skew @ skew)


def world_error(current: ArrayLike, goal: ArrayLike) -> FloatArray:
    """Return the rotation vector that takes ``goal`` to ``current``, in the world frame.

    This is ``log(current * goal^-1)``, equal to ``R(goal) log(goal^-1 * current)``.

    Parameters
    ----------
    current, goal : array, shape (4,)
        Unit quaternions ``(x, y, z, w)`` in the same frame.

    Returns
    -------
    array, shape (3,)
        Rotation vector (radians) expressed in the frame the quaternions are given in.
    """
    c = np.asarray(current, dtype=float)
    g = np.asarray(goal, dtype=float)
    return np.array(world_error_scalar(float(c[0]), float(c[1]), float(c[2]), float(c[3]),
                                       float(g[0]), float(g[1]), float(g[2]), float(g[3])),
                    dtype=float)


def world_error_scalar(cx: float, cy: float, cz: float, cw: float,
                       gx: float, gy: float, gz: float, gw: float) -> tuple[float, float, float]:
    """:func:`world_error` on plain floats (the generator's per-tick path, no allocation).

    Parameters
    ----------
    cx, cy, cz, cw : float
        Current unit quaternion.
    gx, gy, gz, gw : float
        Goal unit quaternion.

    Returns
    -------
    tuple of 3 float
        Rotation vector of ``current * goal^-1`` (shortest rotation).
    """
    # current * conjugate(goal), Hamilton product with (-gx, -gy, -gz, gw).
    rx = -cw * gx + cx * gw - cy * gz + cz * gy
    ry = -cw * gy + cx * gz + cy * gw - cz * gx
    rz = -cw * gz - cx * gy + cy * gx + cz * gw
    rw = cw * gw + cx * gx + cy * gy + cz * gz
    if rw < 0.0:  # q and -q are one rotation: take the short way
        rx, ry, rz, rw = -rx, -ry, -rz, -rw
    sin_half = math.sqrt(rx * rx + ry * ry + rz * rz)
    if sin_half < _SMALL_ANGLE:
        return 2.0 * rx, 2.0 * ry, 2.0 * rz
    scale = 2.0 * math.atan2(sin_half, rw) / sin_half
    return rx * scale, ry * scale, rz * scale


def converge(current: ArrayLike, goal: ArrayLike, decay: float) -> FloatArray:
    """Return the orientation after the first-order law has shrunk the error to ``decay``.

    With ``omega = -k log(q q_goal^-1)`` the error angle decays as ``exp(-k t)`` about a fixed
    axis, so the state after ``t`` is ``exp(decay * log(q q_goal^-1)) q_goal`` with
    ``decay = exp(-k t)``.

    Parameters
    ----------
    current, goal : array, shape (4,)
        Unit quaternions ``(x, y, z, w)``.
    decay : float
        Remaining fraction of the error angle, in [0, 1] (1 keeps ``current``).

    Returns
    -------
    array, shape (4,)
        Unit quaternion between ``goal`` (decay 0) and ``current`` (decay 1).
    """
    return normalized(multiply(exp_map(decay * world_error(current, goal)), goal))
