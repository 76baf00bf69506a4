"""The Lyapunov candidates behind one interface, and their model-file form (numpy only).

Every candidate offers what the constraint builder and the certificate need:

* ``kind`` -- ``'quadratic'``, ``'neural'`` or ``'wsaqf'``; ``goal`` -- x*, shape (d,);
* ``value(x)`` shape (n,) and ``gradient(x)`` shape (n, d), batched over points (n, d);
* ``P`` -- the Hessian of L at x* (symmetric positive definite): the Jacobian rows at x* and
  the certificate's ball closure use it;
* ``gradient_enclosure(centres, half_widths) -> (mid, rad)``, shape (N, d) each: a sound
  enclosure of grad L over every box ``c +- h``;
* ``hessian_enclosure(centres, half_widths) -> (mid, rad)``, shape (N, d, d) each: a sound
  enclosure of the Hessian of L over every box;
* ``third_derivative_bound(low, high)`` -- K3 with ``||grad L(x) - P e|| <= K3 ||e||^2 / 2``
  (e = x - x*) for every x of the box Omega = [low, high] (which contains x*; the segment from
  x* to x stays in it, so a bound of the Hessian's Lipschitz constant on Omega suffices);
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

KINDS = ('quadratic', 'neural', 'wsaqf')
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

    def third_derivative_bound(self, low: NDArray[np.float64],
                               high: NDArray[np.float64]) -> float:
        """K3 >= sup ||D^3 L|| over the box [low, high] (operator norm), shape (d,) each."""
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

    def third_derivative_bound(self, low: NDArray[np.float64],
                               high: NDArray[np.float64]) -> float:
        """Zero on any box: grad L = P e exactly."""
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

    def third_derivative_bound(self, low: NDArray[np.float64],
                               high: NDArray[np.float64]) -> float:
        """``sum_j |c_j| |a_j|^3 / 8`` (|sigma'''| <= 1/8), valid on all of R^d (any box)."""
        norms = np.linalg.norm(self.A, axis=1)
        return float(np.sum(np.abs(self.c) * norms**3) / 8.0)

    def to_content(self) -> dict[str, Any]:
        """Return the model file's ``lyapunov`` object (the goal is the model's)."""
        return dict(to_plain({'type': 'neural', 'eps': self.eps, 'input_weights': self.A,
                              'biases': self.b, 'output_weights': self.c}))

    def describe(self) -> str:
        """Name for statements."""
        return f'neural L (Neumann et al. 2013, {self.n_neurons} neurons)'


WSAQF_K3_BOXES = 1024
"""Sub-boxes of Omega (at most) over which :meth:`WsaqfLyapunov.third_derivative_bound` takes
the largest per-box bound: one box over all of Omega would overestimate the hinge's range."""


def _hinge_ranges(centres: NDArray[np.float64], half_widths: NDArray[np.float64],
                  s_matrix: NDArray[np.float64], w_vector: NDArray[np.float64], offset: float
                  ) -> tuple[NDArray[np.float64], ...]:
    """Sound ranges of ``f = u^T S u - w . u - offset`` and ``g = 2 S u - w`` over boxes.

    Centred form, exact for a quadratic: ``f(c + t) = f(c) + g(c) . t + t^T S t`` with
    ``0 <= t^T S t <= h^T |S| h`` (S positive semidefinite) and ``g(c + t) = g(c) + 2 S t``.

    Returns
    -------
    f_lo, f_hi : ndarray, shape (N,)
    g_lo, g_hi : ndarray, shape (N, d)
    """
    from stable_vf_ros.core.certificate.bounds import ROUNDOFF_RELATIVE_SLACK

    su = centres @ s_matrix
    g_c = 2.0 * su - w_vector
    f_c = np.sum(su * centres, axis=1) - centres @ w_vector - offset
    linear = np.sum(np.abs(g_c) * half_widths, axis=1)
    quadratic = np.sum((half_widths @ np.abs(s_matrix)) * half_widths, axis=1)
    f_slack = ROUNDOFF_RELATIVE_SLACK * (np.sum(np.abs(su * centres), axis=1)
                                         + np.abs(centres) @ np.abs(w_vector) + linear
                                         + quadratic + offset)
    g_rad = 2.0 * half_widths @ np.abs(s_matrix)
    g_rad = g_rad + ROUNDOFF_RELATIVE_SLACK * (np.abs(g_c) + g_rad + np.abs(w_vector))
    return (f_c - linear - f_slack, f_c + linear + quadratic + f_slack,
            g_c - g_rad, g_c + g_rad)


@dataclass(eq=False)
class WsaqfLyapunov:
    """Weighted sum of asymmetric quadratic functions (Khansari-Zadeh & Billard, RAS 2014), C².

    On ``u = (x - x*) / l`` (l: the largest distance from x* to a face of the training
    workspace, so the terms are of order one there)::

        L(x) = u^T P0 u + sum_k max(0, f_k(u))^3,    f_k(u) = u^T P_k (u - mu_k) - delta_k.

    CLF-DM squares the hinge and has delta_k = 0; at x* its bracket is then 0 with the non-zero
    linear part ``-u^T P_k mu_k``, so the squared hinge's Hessian jumps across a hyperplane
    through x* itself and the linearisation at x* that closes the certificate's ball has no
    Hessian to use. Two changes make it certifiable:

    * the cube makes L C² with ``D^2 L(x*) = 2 sym(P0) / l^2`` (``P``) for any delta_k >= 0
      and a Hessian that is Lipschitz on bounded sets (below);
    * an offset delta_k > 0 switches every term off around x* (f_k(0) = -delta_k < 0): there
      L is exactly the quadratic u^T P0 u, K3 of a small ball vanishes and the ball closes as
      for L_P. With delta_k = 0 the cubed terms start at x* and, for steep brackets, leave a
      ball too small for the cover (the linearisation dominates only within
      ``~ lambda_min(P0) / |P_k mu_k|^3``).

    With ``g_k = grad f_k``,
    ``D^2 [max(0, f)^3] = 6 max(0, f) g g^T + 6 max(0, f)^2 S`` (S = sym(P_k), D^2 f = 2 S) and
    ``D^3 [max(0, f)^3] = 6 [f > 0] g⊗g⊗g + 12 max(0, f) (S⊗g + g⊗S + ...)`` (three terms) away
    from f = 0, with a jump of D^3 (not of D^2) on it; so along any segment
    ``||D^2 L(y) - D^2 L(z)|| <= K3 |y - z|`` with ``K3 = sum_k sup (6 |g_k|^3 + 36 max(0, f_k)
    ||S_k|| |g_k|) / l^3`` over a box holding the segment; :meth:`third_derivative_bound`
    evaluates it from interval ranges of f_k and g_k over sub-boxes of Omega.

    Validity for every parameter set with sym(P0) positive definite and every sym(P_k)
    positive semidefinite (checked here, so also on load): ``u . grad_u f_k = u^T S_k u + f_k
    >= f_k``, so ``u . grad_u L = 2 u^T P0 u + sum_k 3 max(0, f_k)^2 (u^T S_k u + f_k)
    >= 2 u^T P0 u > 0`` for u != 0: L strictly increases along every ray from x*, x* is its
    unique minimum (L(x*) = 0) and L is radially unbounded. (With the offset,
    ``u . grad_u f_k = u^T S_k u + f_k + delta_k``: the same bound for delta_k >= 0.)

    Parameters
    ----------
    P0 : ndarray, shape (d, d)
    components : ndarray, shape (n_components, d, d)
        P_k (the file's ``P``; the attribute ``P`` is the Hessian at x*, as for every
        candidate).
    mu : ndarray, shape (n_components, d)
        Centres of the asymmetric terms, in units of l.
    offset : ndarray, shape (n_components,)
        delta_k >= 0.
    goal : ndarray, shape (d,)
    scale : float
        l, in the data's length unit.
    """

    P0: NDArray[np.float64]
    components: NDArray[np.float64]
    mu: NDArray[np.float64]
    offset: NDArray[np.float64]
    goal: NDArray[np.float64]
    scale: float
    kind = 'wsaqf'
    P: NDArray[np.float64] = field(init=False)

    def __post_init__(self) -> None:
        self.goal = np.array(self.goal, dtype=float).reshape(-1)
        d = self.goal.size
        self.P0 = np.array(self.P0, dtype=float)
        self.components = np.array(self.components, dtype=float).reshape(-1, d, d)
        self.mu = np.array(self.mu, dtype=float).reshape(-1, d)
        self.offset = np.array(self.offset, dtype=float).reshape(-1)
        self.scale = float(self.scale)
        n = self.components.shape[0]
        if self.P0.shape != (d, d) or self.mu.shape != (n, d) or self.offset.shape != (n,):
            raise ValueError(f'wsaqf candidate: P0 {self.P0.shape}, P {self.components.shape}, '
                             f'mu {self.mu.shape}, offset {self.offset.shape} do not fit {d} '
                             'dimensions')
        for name, array in (('P0', self.P0), ('P', self.components), ('mu', self.mu),
                            ('offset', self.offset), ('goal', self.goal)):
            if not np.all(np.isfinite(array)):
                raise ValueError(f'wsaqf candidate: {name} has non-finite entries')
        if not (math.isfinite(self.scale) and self.scale > 0):
            raise ValueError(f'wsaqf candidate: scale must be positive, got {self.scale!r}')
        if np.any(self.offset < 0):
            raise ValueError('wsaqf candidate: offset must be >= 0')
        self._s0 = 0.5 * (self.P0 + self.P0.T)
        if np.linalg.eigvalsh(self._s0)[0] <= 0:
            raise ValueError('wsaqf candidate: sym(P0) is not positive definite')
        self._s = 0.5 * (self.components + np.swapaxes(self.components, 1, 2))
        for k in range(n):
            if np.linalg.eigvalsh(self._s[k])[0] < 0:
                raise ValueError(f'wsaqf candidate: sym(P[{k}]) is not positive semidefinite')
        self._w = np.einsum('kij,kj->ki', self.components, self.mu)
        self.P = 2.0 * self._s0 / self.scale**2

    @property
    def n_components(self) -> int:
        """Asymmetric terms of the candidate."""
        return int(self.components.shape[0])

    def _brackets(self, u: NDArray[np.float64]
                  ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """f_k(u) shape (n, K) and grad f_k(u) shape (n, K, d)."""
        su = np.einsum('ni,kij->nkj', u, self._s)
        f = np.einsum('nkj,nj->nk', su, u) - u @ self._w.T - self.offset
        return f, 2.0 * su - self._w[None]

    def value(self, x: ArrayLike) -> NDArray[np.float64]:
        """L(x) for points of shape (n, d); returns shape (n,)."""
        u = (np.asarray(x, dtype=float) - self.goal) / self.scale
        f, _ = self._brackets(u)
        return np.einsum('ni,ij,nj->n', u, self._s0, u) + np.sum(np.maximum(f, 0.0)**3, axis=1)

    def gradient(self, x: ArrayLike) -> NDArray[np.float64]:
        """Grad L for points of shape (n, d); returns shape (n, d)."""
        u = (np.asarray(x, dtype=float) - self.goal) / self.scale
        f, g = self._brackets(u)
        hinge = 3.0 * np.maximum(f, 0.0)**2
        return (2.0 * u @ self._s0 + np.einsum('nk,nkj->nj', hinge, g)) / self.scale

    def gradient_enclosure(self, centres: NDArray[np.float64],
                           half_widths: NDArray[np.float64]) -> _Pair:
        """Interval enclosure of grad L over boxes: ``3 [max(0, f)]^2 [g]`` per term."""
        from stable_vf_ros.core.certificate.bounds import (
            ROUNDOFF_RELATIVE_SLACK,
            product_with_nonnegative,
        )

        c = (centres - self.goal) / self.scale
        h = half_widths / self.scale
        lo = hi = 2.0 * c @ self._s0
        spread = 2.0 * h @ np.abs(self._s0)
        lo, hi = lo - spread, hi + spread
        size = np.abs(lo) + np.abs(hi)  # of the summed terms: round-off scales with it
        for s_matrix, w_vector, offset in zip(self._s, self._w, self.offset, strict=True):
            f_lo, f_hi, g_lo, g_hi = _hinge_ranges(c, h, s_matrix, w_vector, offset)
            weight_lo = 3.0 * np.maximum(f_lo, 0.0)[:, None]**2
            weight_hi = 3.0 * np.maximum(f_hi, 0.0)[:, None]**2
            t_lo, t_hi = product_with_nonnegative(g_lo, g_hi, weight_lo, weight_hi)
            lo, hi = lo + t_lo, hi + t_hi
            size += np.abs(t_lo) + np.abs(t_hi)
        rad = 0.5 * (hi - lo) + ROUNDOFF_RELATIVE_SLACK * size
        return 0.5 * (hi + lo) / self.scale, rad / self.scale

    def hessian_enclosure(self, centres: NDArray[np.float64],
                          half_widths: NDArray[np.float64]) -> _Pair:
        """Interval enclosure of ``2 P0 + sum_k 6 [f+] [g g^T] + 6 [f+]^2 S_k`` over boxes."""
        from stable_vf_ros.core.certificate.bounds import (
            ROUNDOFF_RELATIVE_SLACK,
            interval_product,
            product_with_nonnegative,
        )

        c = (centres - self.goal) / self.scale
        h = half_widths / self.scale
        d = self.goal.size
        lo = np.broadcast_to(2.0 * self._s0, (c.shape[0], d, d)).copy()
        hi = lo.copy()
        size = 2.0 * np.abs(lo)  # of the summed terms: round-off scales with it
        diagonal = np.eye(d, dtype=bool)
        for s_matrix, w_vector, offset in zip(self._s, self._w, self.offset, strict=True):
            f_lo, f_hi, g_lo, g_hi = _hinge_ranges(c, h, s_matrix, w_vector, offset)
            fp_lo, fp_hi = np.maximum(f_lo, 0.0), np.maximum(f_hi, 0.0)
            gg_lo, gg_hi = interval_product(g_lo[:, :, None], g_hi[:, :, None],
                                            g_lo[:, None, :], g_hi[:, None, :])
            # a square is >= 0: tighter on the diagonal
            straddles = (g_lo <= 0.0) & (g_hi >= 0.0)
            square_lo = np.where(straddles, 0.0, np.minimum(g_lo**2, g_hi**2))
            gg_lo[:, diagonal] = square_lo
            outer_lo, outer_hi = product_with_nonnegative(
                gg_lo, gg_hi, 6.0 * fp_lo[:, None, None], 6.0 * fp_hi[:, None, None])
            curved_lo, curved_hi = product_with_nonnegative(
                s_matrix[None], s_matrix[None], 6.0 * fp_lo[:, None, None]**2,
                6.0 * fp_hi[:, None, None]**2)
            lo, hi = lo + outer_lo + curved_lo, hi + outer_hi + curved_hi
            size += (np.abs(outer_lo) + np.abs(outer_hi) + np.abs(curved_lo)
                     + np.abs(curved_hi))
        rad = 0.5 * (hi - lo) + ROUNDOFF_RELATIVE_SLACK * size
        return 0.5 * (hi + lo) / self.scale**2, rad / self.scale**2

    def third_derivative_bound(self, low: NDArray[np.float64],
                               high: NDArray[np.float64]) -> float:
        """K3 on the box [low, high]: the class docstring's bound, largest over sub-boxes."""
        from stable_vf_ros.core.certificate.bounds import ROUNDOFF_RELATIVE_SLACK

        u_low = (np.asarray(low, dtype=float) - self.goal) / self.scale
        u_high = (np.asarray(high, dtype=float) - self.goal) / self.scale
        d = self.goal.size
        per_axis = max(1, int(WSAQF_K3_BOXES ** (1.0 / d)))
        edges = [np.linspace(lo, hi, per_axis + 1) for lo, hi in zip(u_low, u_high,
                                                                     strict=True)]
        mids = [0.5 * (e[1:] + e[:-1]) for e in edges]
        halves = [0.5 * (e[1:] - e[:-1]) for e in edges]
        centres = np.stack(np.meshgrid(*mids, indexing='ij'), -1).reshape(-1, d)
        half_widths = np.stack(np.meshgrid(*halves, indexing='ij'), -1).reshape(-1, d)
        total = np.zeros(centres.shape[0])
        for s_matrix, w_vector, offset in zip(self._s, self._w, self.offset, strict=True):
            _, f_hi, g_lo, g_hi = _hinge_ranges(centres, half_widths, s_matrix, w_vector,
                                                offset)
            g_max = np.linalg.norm(np.maximum(np.abs(g_lo), np.abs(g_hi)), axis=1)
            s_norm = float(np.linalg.eigvalsh(s_matrix)[-1])
            term = 6.0 * g_max**3 + 36.0 * np.maximum(f_hi, 0.0) * s_norm * g_max
            total += np.where(f_hi > 0.0, term, 0.0)
        bound = float(total.max()) if total.size else 0.0
        return bound * (1.0 + 1e3 * ROUNDOFF_RELATIVE_SLACK) / self.scale**3

    def to_content(self) -> dict[str, Any]:
        """Return the model file's ``lyapunov`` object (the goal is the model's)."""
        return dict(to_plain({'type': 'wsaqf', 'scale': self.scale, 'P0': self.P0,
                              'P': self.components, 'mu': self.mu, 'offset': self.offset}))

    def describe(self) -> str:
        """Name for statements."""
        return (f'WSAQF L (Khansari-Zadeh & Billard 2014, cubed offset hinge, '
                f'{self.n_components} asymmetric terms)')


def _component_arrays(content: dict[str, Any], d: int) -> tuple[NDArray[np.float64], ...]:
    """Return ``P`` (n, d, d), ``mu`` (n, d) and ``offset`` (n,) of a wsaqf object, checked."""
    stored = content['P']
    if not isinstance(stored, list):
        raise ValueError(f'field lyapunov.P must be a list of {d}x{d} matrices')
    n = len(stored)
    if n == 0:
        if content['mu'] != [] or content['offset'] != []:
            raise ValueError('fields lyapunov.mu and lyapunov.offset must be empty when '
                             'lyapunov.P is')
        return np.zeros((0, d, d)), np.zeros((0, d)), np.zeros(0)
    return (checked_array(stored, (n, d, d), 'lyapunov.P'),
            checked_array(content['mu'], (n, d), 'lyapunov.mu'),
            checked_array(content['offset'], (n,), 'lyapunov.offset'))


CandidateKind = QuadraticLyapunov | NeuralLyapunov | WsaqfLyapunov
"""Any candidate a model file may hold."""


_CONTENT_FIELDS = {'quadratic': {'type', 'P'},
                   'neural': {'type', 'eps', 'input_weights', 'biases', 'output_weights'},
                   'wsaqf': {'type', 'scale', 'P0', 'P', 'mu', 'offset'}}
"""Fields of each candidate's ``lyapunov`` object (what ``to_content`` writes)."""


def candidate_from_content(content: Any, goal: ArrayLike) -> CandidateKind:
    """Rebuild a candidate from a model file's ``lyapunov`` object.

    Raises
    ------
    ValueError
        Unknown type, missing or malformed fields (named).
    """
    if not isinstance(content, dict):
        raise ValueError(f'lyapunov must be an object, got {type(content).__name__}')
    kind = content.get('type')
    unknown = sorted(set(content) - _CONTENT_FIELDS.get(str(kind), set(content)))
    if unknown:  # nothing in a model file is ignored
        raise ValueError(f'lyapunov ({kind}): unknown field(s) {unknown}')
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
        if kind == 'wsaqf':
            components, mu, offset = _component_arrays(content, d)
            return WsaqfLyapunov(checked_array(content['P0'], (d, d), 'lyapunov.P0'),
                                 components, mu, offset, target,
                                 checked_scale(content['scale'], 'lyapunov.scale'))
    except KeyError as error:
        raise ValueError(f'lyapunov: missing field {error}') from None
    except TypeError as error:
        raise ValueError(f'lyapunov: {error}') from None
    raise ValueError(f'lyapunov.type must be one of {KINDS}, got {kind!r}')


