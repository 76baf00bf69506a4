"""The Lyapunov candidates behind one interface, and their model-file form (numpy only).

Every candidate offers what the constraint builder and the certificate need:

* ``kind`` -- ``'quadratic'`` or ``'neural'``; ``goal`` -- x*, shape (d,);
* ``value(x)`` shape (n,) and ``gradient(x)`` shape (n, d), batched over points (n, d);
* ``P`` -- the Hessian of L at x* (symmetric positive definite): the Jacobian rows at x* and
  the certificate's ball closure use it;
* ``gradient_enclosure(centres, half_widths) -> (mid, rad)``, shape (N, d) each: a sound
  enclosure of grad L over every box ``c +- h``;
* ``hessian_enclosure(centres, half_widths) -> (mid, rad)``, shape (N, d, d) each: a sound
  enclosure of the Hessian of L over every box;
* ``third_derivative_bound()`` -- K3 with ``||grad L(x) - P e|| <= K3 ||e||^2 / 2``
  (e = x - x*) on Omega;
* ``to_content()`` and :func:`candidate_from_content` -- the ``lyapunov`` object of the model
  file (plain JSON types).

Loading a model needs no scipy: the enclosures (used only by the certificate) import the
interval helpers of :mod:`stable_vf_ros.core.certificate.bounds` when called.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from stable_vf_ros.core.content import checked_array, checked_scale
from stable_vf_ros.core.files import to_plain

KINDS = ('quadratic', 'neural')
"""The candidate kinds a model file may name."""

_Pair = tuple[NDArray[np.float64], NDArray[np.float64]]


class LyapunovCandidate(Protocol):
    """What the constraint machinery needs from a Lyapunov candidate L."""

    goal: NDArray[np.float64]

    def value(self, x: ArrayLike) -> NDArray[np.float64]:
        """L(x), shape (n,)."""
        ...

    def gradient(self, x: ArrayLike) -> NDArray[np.float64]:
        """Gradient of L, shape (n, n_dims)."""
        ...


class CertifiableCandidate(LyapunovCandidate, Protocol):
    """A candidate the certificate can reason about (see the module docstring)."""

    kind: str
    P: NDArray[np.float64]

    def gradient_enclosure(self, centres: NDArray[np.float64],
                           half_widths: NDArray[np.float64]) -> _Pair:
        """Mid-radius enclosure of grad L over boxes, shape (N, d) each."""
        ...

    def hessian_enclosure(self, centres: NDArray[np.float64],
                          half_widths: NDArray[np.float64]) -> _Pair:
        """Mid-radius enclosure of the Hessian of L over boxes, shape (N, d, d) each."""
        ...

    def third_derivative_bound(self) -> float:
        """K3 >= sup ||D^3 L|| (operator norm of the third derivative)."""
        ...

    def to_content(self) -> dict[str, Any]:
        """Return the model file's ``lyapunov`` object."""
        ...

    def describe(self) -> str:
        """Return a few words for statements and reports."""
        ...


def _logistic(z: NDArray[np.float64]) -> NDArray[np.float64]:
    """sigma(z) = 1 / (1 + exp(-z)) without scipy (tanh form, no overflow)."""
    return 0.5 + 0.5 * np.tanh(0.5 * z)


def _slope(s: NDArray[np.float64]) -> NDArray[np.float64]:
    return s * (1.0 - s)


def _curvature(s: NDArray[np.float64]) -> NDArray[np.float64]:
    return s * (1.0 - s) * (1.0 - 2.0 * s)


@dataclass(eq=False)
class QuadraticLyapunov:
    """``L_P(x) = 1/2 (x - x*)^T P (x - x*)`` with P symmetric positive definite (Eq. 11).

    Parameters
    ----------
    P : ndarray, shape (n_dims, n_dims)
    goal : ndarray, shape (n_dims,)
    """

    P: NDArray[np.float64]
    goal: NDArray[np.float64]
    kind = 'quadratic'

    def __post_init__(self) -> None:
        self.P = np.array(self.P, dtype=float)
        self.goal = np.array(self.goal, dtype=float).reshape(-1)
        d = self.goal.size
        if self.P.shape != (d, d):
            raise ValueError(f'P must have shape ({d}, {d}), got {self.P.shape}')
        if not np.all(np.isfinite(self.P)):
            raise ValueError('P has non-finite entries')
        if not np.allclose(self.P, self.P.T, rtol=0, atol=1e-12 * np.abs(self.P).max()):
            raise ValueError('P must be symmetric')
        if np.linalg.eigvalsh(self.P).min() <= 0:
            raise ValueError('P must be positive definite')

    def value(self, x: ArrayLike) -> NDArray[np.float64]:
        """L(x) for points of shape (n, n_dims); returns shape (n,)."""
        e = np.asarray(x, dtype=float) - self.goal
        return 0.5 * np.einsum('ni,ij,nj->n', e, self.P, e)

    def gradient(self, x: ArrayLike) -> NDArray[np.float64]:
        """P (x - x*) for points of shape (n, n_dims); returns shape (n, n_dims)."""
        return (np.asarray(x, dtype=float) - self.goal) @ self.P

    def gradient_enclosure(self, centres: NDArray[np.float64],
                           half_widths: NDArray[np.float64]) -> _Pair:
        """Grad L over ``c +- h`` lies in ``P (c - x*) +- |P| h`` (exact: L is quadratic)."""
        return (centres - self.goal) @ self.P, half_widths @ np.abs(self.P)

    def hessian_enclosure(self, centres: NDArray[np.float64],
                          half_widths: NDArray[np.float64]) -> _Pair:
        """Return the constant Hessian P (zero radius)."""
        n_boxes = centres.shape[0]
        return (np.broadcast_to(self.P, (n_boxes, *self.P.shape)).copy(),
                np.zeros((n_boxes, *self.P.shape)))

    def third_derivative_bound(self) -> float:
        """Zero: grad L = P e exactly."""
        return 0.0

    def to_content(self) -> dict[str, Any]:
        """``{'type': 'quadratic', 'P': ...}`` (the version-1 form, so digests are unchanged)."""
        return dict(to_plain({'type': 'quadratic', 'P': self.P}))

    def describe(self) -> str:
        """Name for statements."""
        return 'quadratic L_P(x) = 1/2 (x - x*)ᵀ P (x - x*)'


@dataclass(eq=False)
class NeuralLyapunov:
    """The candidate of Neumann, Lemme & Steil (IROS 2013), in original units.

    ``L(x) = eps |e|^2 + sum_j c_j phi_j(x)``, e = x - x*, with
    ``phi_j(x) = sigma(a_j . x + b_j) - sigma(z*_j) - sigma'(z*_j) a_j . e`` and
    ``z*_j = a_j . x* + b_j``: L(x*) = 0 and grad L(x*) = 0 by construction, and the Hessian
    at x* is ``P = 2 eps I + sum_j c_j sigma''(z*_j) a_j a_j^T`` (required positive definite).
    Positivity elsewhere is what :func:`~stable_vf_ros.core.lyapunov.neural.fit_neural_lyapunov`
    imposes on a grid; the certificate does not need it (see
    :mod:`stable_vf_ros.core.certificate`).

    Parameters
    ----------
    A : ndarray, shape (R, d)
        Input weights a_j (original units: 1 / length).
    b : ndarray, shape (R,)
    c : ndarray, shape (R,)
        Read-out weights (length^2).
    goal : ndarray, shape (d,)
    eps : float
        Weight of the quadratic part (> 0).
    """

    A: NDArray[np.float64]
    b: NDArray[np.float64]
    c: NDArray[np.float64]
    goal: NDArray[np.float64]
    eps: float = 1.0
    kind = 'neural'
    P: NDArray[np.float64] = field(init=False)

    def __post_init__(self) -> None:
        self.A = np.array(self.A, dtype=float)
        self.b = np.array(self.b, dtype=float).reshape(-1)
        self.c = np.array(self.c, dtype=float).reshape(-1)
        self.goal = np.array(self.goal, dtype=float).reshape(-1)
        self.eps = float(self.eps)
        d = self.goal.size
        n = self.b.size
        if self.A.shape != (n, d) or self.c.shape != (n,):
            raise ValueError(f'neural candidate: A {self.A.shape}, b {self.b.shape}, c '
                             f'{self.c.shape} do not fit {d} dimensions')
        for name, array in (('A', self.A), ('b', self.b), ('c', self.c), ('goal', self.goal)):
            if not np.all(np.isfinite(array)):
                raise ValueError(f'neural candidate: {name} has non-finite entries')
        if not (math.isfinite(self.eps) and self.eps > 0):
            raise ValueError(f'neural candidate: eps must be positive, got {self.eps!r}')
        s_goal = _logistic(self.A @ self.goal + self.b)
        self._sigma_goal = s_goal
        self._slope_goal = _slope(s_goal)
        hessian = (2.0 * self.eps * np.eye(d)
                   + (self.A.T * (self.c * _curvature(s_goal))) @ self.A)
        self.P = 0.5 * (hessian + hessian.T)
        if np.linalg.eigvalsh(self.P)[0] <= 0:
            raise ValueError('neural candidate: the Hessian at the goal is not positive definite')

    @property
    def n_neurons(self) -> int:
        """R, neurons of the candidate."""
        return int(self.c.size)

    def value(self, x: ArrayLike) -> NDArray[np.float64]:
        """L(x) for points of shape (n, d); returns shape (n,)."""
        points = np.asarray(x, dtype=float)
        e = points - self.goal
        phi = (_logistic(points @ self.A.T + self.b) - self._sigma_goal
               - (e @ self.A.T) * self._slope_goal)
        return self.eps * np.sum(e * e, axis=1) + phi @ self.c

    def gradient(self, x: ArrayLike) -> NDArray[np.float64]:
        """Grad L for points of shape (n, d); returns shape (n, d)."""
        points = np.asarray(x, dtype=float)
        s = _logistic(points @ self.A.T + self.b)
        return (2.0 * self.eps * (points - self.goal)
                + ((_slope(s) - self._slope_goal) * self.c) @ self.A)

    def gradient_enclosure(self, centres: NDArray[np.float64],
                           half_widths: NDArray[np.float64]) -> _Pair:
        """Interval enclosure of grad L over boxes (sigma' ranges per neuron)."""
        from stable_vf_ros.core.certificate.bounds import slope_interval

        z_centre = centres @ self.A.T + self.b
        z_radius = half_widths @ np.abs(self.A).T
        lo, hi = z_centre - z_radius, z_centre + z_radius
        d_lo, d_hi = slope_interval(lo, hi, _logistic(lo), _logistic(hi))
        mid = 0.5 * (d_lo + d_hi) - self._slope_goal
        rad = 0.5 * (d_hi - d_lo)
        g_mid = 2.0 * self.eps * (centres - self.goal) + (mid * self.c) @ self.A
        g_rad = 2.0 * self.eps * half_widths + (rad * np.abs(self.c)) @ np.abs(self.A)
        return g_mid, g_rad

    def hessian_enclosure(self, centres: NDArray[np.float64],
                          half_widths: NDArray[np.float64]) -> _Pair:
        """Interval enclosure of ``2 eps I + sum_j c_j sigma''_j a_j a_j^T`` over boxes."""
        from stable_vf_ros.core.certificate.bounds import curvature_interval

        z_centre = centres @ self.A.T + self.b
        z_radius = half_widths @ np.abs(self.A).T
        k_lo, k_hi = curvature_interval(z_centre - z_radius, z_centre + z_radius)
        ck_lo = np.minimum(self.c * k_lo, self.c * k_hi)
        ck_hi = np.maximum(self.c * k_lo, self.c * k_hi)
        d = self.goal.size
        outer = (self.A[:, :, None] * self.A[:, None, :]).reshape(-1, d * d)
        h_mid = (0.5 * (ck_lo + ck_hi) @ outer).reshape(-1, d, d) + 2.0 * self.eps * np.eye(d)
        h_rad = (0.5 * (ck_hi - ck_lo) @ np.abs(outer)).reshape(-1, d, d)
        return h_mid, h_rad

    def third_derivative_bound(self) -> float:
        """``sum_j |c_j| |a_j|^3 / 8`` (|sigma'''| <= 1/8), valid on all of R^d."""
        norms = np.linalg.norm(self.A, axis=1)
        return float(np.sum(np.abs(self.c) * norms**3) / 8.0)

    def to_content(self) -> dict[str, Any]:
        """Return the model file's ``lyapunov`` object (the goal is the model's)."""
        return dict(to_plain({'type': 'neural', 'eps': self.eps, 'input_weights': self.A,
                              'biases': self.b, 'output_weights': self.c}))

    def describe(self) -> str:
        """Name for statements."""
        return f'neural L (Neumann et al. 2013, {self.n_neurons} neurons)'


def candidate_from_content(content: Any, goal: ArrayLike) -> QuadraticLyapunov | NeuralLyapunov:
    """Rebuild a candidate from a model file's ``lyapunov`` object.

    Raises
    ------
    ValueError
        Unknown type, missing or malformed fields (named).
    """
    if not isinstance(content, dict):
        raise ValueError(f'lyapunov must be an object, got {type(content).__name__}')
    kind = content.get('type')
    target = np.asarray(goal, dtype=float).reshape(-1)
    d = target.size
    try:
        if kind == 'quadratic':
            return QuadraticLyapunov(checked_array(content['P'], (d, d), 'lyapunov.P'), target)
        if kind == 'neural':
            weights = np.array(content['input_weights'], dtype=float)
            n = weights.shape[0] if weights.ndim == 2 else -1
            return NeuralLyapunov(checked_array(content['input_weights'], (n, d),
                                         'lyapunov.input_weights'),
                                  checked_array(content['biases'], (n,), 'lyapunov.biases'),
                                  checked_array(content['output_weights'], (n,),
                                         'lyapunov.output_weights'),
                                  target, checked_scale(content['eps'], 'lyapunov.eps'))
    except KeyError as error:
        raise ValueError(f'lyapunov: missing field {error}') from None
    except TypeError as error:
        raise ValueError(f'lyapunov: {error}') from None
    raise ValueError(f'lyapunov.type must be one of {KINDS}, got {kind!r}')


