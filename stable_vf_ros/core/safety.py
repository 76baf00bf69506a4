"""Run-time safety filter: the executed field is stable by construction, in any dimension.

With a Lyapunov candidate L that increases along every ray from x* (``e . grad L(x) > 0`` for
e = x - x* != 0: the quadratic ``L_P = 1/2 e^T P e`` with P symmetric positive definite, where
``e . grad L = 2 L``, and the WSAQF candidate, where ``e . grad L >= 2 u^T P0 u > 0``, see
:class:`~stable_vf_ros.core.lyapunov.candidates.WsaqfLyapunov`; both hold for every parameter
set the candidates accept, so also for every loaded file) and Omega the box ``[low, high]``
with x* strictly inside, the executed field is

    v_safe(x) = argmin_u ||u - v0(x)||^2
                s.t.  grad L(x)^T u <= -kappa/2 e . grad L(x)      (decay row)
                      -gamma (x_k - low_k) <= u_k <= gamma (high_k - x_k)   (barrier box)

with ``v0(x) = v(x) - v(x*)`` (the learned field shifted so that x* is its equilibrium),
``kappa > 0`` the decay rate and ``gamma > kappa / 2`` the barrier rate. For L_P the decay row
is ``grad L^T u <= -kappa L``.

Why this is a proof (the statement :func:`filter_statement` gives):

* **Never empty.** ``u = -gamma e`` meets every row: ``-gamma (x_k - low_k) <= -gamma e_k <=
  gamma (high_k - x_k)`` because ``low <= x* <= high``, and ``grad L^T u = -gamma e . grad L
  <= -kappa/2 e . grad L`` as ``e . grad L >= 0``. With ``kappa/2 < gamma' < gamma``,
  ``-gamma' e`` meets every row strictly for x != x* (Slater: ``e . grad L > 0`` there), so
  the projection is continuous in x (locally Lipschitz, as grad L is); at x*,
  ``|v_safe| <= 2|v0| + gamma |e| -> 0``. The candidate's radial property is what replaces a
  grid: it gives the feasible direction -e at every point of Omega, its border included (-e
  points into Omega at every face and corner because x* lies inside).
* **Invariance.** Along any solution, ``d/dt (high_k - x_k) >= -gamma (high_k - x_k)``, so the
  distance to each face never reaches below ``s_k(0) exp(-gamma t) >= 0``: Omega is positively
  invariant (and the field points inward or along every face).
* **Convergence.** ``dL/dt <= -kappa/2 e . grad L(x) < 0`` on Omega minus x*, a continuous
  bound that vanishes only at x*; L is positive definite (its only zero and minimum is x*), so
  x* is asymptotically stable and, Omega being compact and invariant, every start in Omega
  converges to it (LaSalle); v_safe vanishes only at x*. For L_P the bound is ``-kappa L``:
  ``L(x(t)) <= L(x(0)) exp(-kappa t)``, exponential convergence.

No grid is needed, so this holds in every dimension. Scaling v_safe by a positive factor (the
generator's ``speed_scale`` and speed clip) keeps every row's sign, hence the guarantee (at a
scaled rate).

The projection onto a box intersected with one half-space is exact and closed form: clip to the
box; if the decay row is violated, ``u(mu) = clip(v0 - mu g, lo, hi)`` with the unique
``mu > 0`` such that ``g^T u(mu) = -kappa L``, found on the sorted breakpoints of the piecewise
linear ``g^T u(mu)`` (the KKT conditions of the projection).
"""

from __future__ import annotations

import math
import operator
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from stable_vf_ros.core.content import checked_array, checked_scale
from stable_vf_ros.core.files import to_plain

FloatArray = NDArray[np.float64]

DECAY_QUANTILE = 1e-3
"""Design: kappa is half this quantile of ``-dL/dt / L`` of the learned field on the design
points, so the decay row is inactive on all but a few of them."""
BARRIER_QUANTILE = 1.0 - 1e-3
"""Design: gamma is twice this quantile of ``(outward speed) / (distance to the face)``."""
DECAY_FLOOR = 1e-3
"""Smallest kappa, as a fraction of ``speed / size`` of Omega (a rate in 1/s)."""
BARRIER_FLOOR = 1.0
"""Smallest gamma, as a multiple of ``speed / size`` of Omega."""


_INSIDE = 1.0 - 1e-12
"""Scaled barrier rows below this are inactive on the fused path (round-off goes exact)."""


RADIAL_KINDS = ('quadratic', 'wsaqf')
"""Candidates with ``e . grad L > 0`` for every accepted parameter set: the filter proves them."""


class SafetyFilterError(ValueError):
    """The filter's parameters do not give the proof (named which)."""


@dataclass(frozen=True, eq=False)
class SafetyFilter:
    """The projection that makes the executed field stable (see the module docstring).

    Parameters
    ----------
    P : ndarray, shape (d, d)
        The candidate's Hessian at x* (symmetric positive definite; for L_P its matrix).
    goal, low, high : ndarray, shape (d,)
        x* and Omega; ``low < x* < high``.
    decay_rate : float
        kappa > 0, 1/s.
    barrier_rate : float
        gamma > kappa / 2, 1/s.
    goal_velocity : ndarray, shape (d,)
        v(x*) of the learned field, subtracted everywhere.
    candidate : object, optional
        The Lyapunov candidate, of a kind in :data:`RADIAL_KINDS`, with ``value`` and
        ``gradient`` (None: L_P with the matrix P).
    """

    P: FloatArray
    goal: FloatArray
    low: FloatArray
    high: FloatArray
    decay_rate: float
    barrier_rate: float
    goal_velocity: FloatArray
    candidate: Any = None

    def __post_init__(self) -> None:
        if self.candidate is not None:
            kind = getattr(self.candidate, 'kind', None)
            if kind not in RADIAL_KINDS:
                raise SafetyFilterError(f'the filter proves the candidates {RADIAL_KINDS} '
                                        f'(L rises along every ray from x*), not {kind!r}')
            if not np.array_equal(self.candidate.goal, self.goal):
                raise SafetyFilterError('the candidate is centred elsewhere than the goal')
        d = self.goal.size
        for name in ('goal', 'low', 'high', 'goal_velocity'):
            value = getattr(self, name)
            if value.shape != (d,) or not np.all(np.isfinite(value)):
                raise SafetyFilterError(f'safety_filter.{name} must be {d} finite values')
        if self.P.shape != (d, d) or not np.all(np.isfinite(self.P)):
            raise SafetyFilterError(f'the candidate matrix must be {d}x{d} and finite')
        if np.linalg.eigvalsh(0.5 * (self.P + self.P.T)).min() <= 0:
            raise SafetyFilterError('the candidate matrix is not positive definite')
        if not (np.all(self.low < self.goal) and np.all(self.goal < self.high)):
            raise SafetyFilterError('the goal must lie strictly inside Omega')
        if not (math.isfinite(self.decay_rate) and self.decay_rate > 0):
            raise SafetyFilterError(f'safety_filter.decay_rate must be > 0, got '
                                    f'{self.decay_rate!r}')
        if not (math.isfinite(self.barrier_rate) and 2.0 * self.barrier_rate > self.decay_rate):
            raise SafetyFilterError('safety_filter.barrier_rate must exceed decay_rate / 2 (got '
                                    f'{self.barrier_rate!r} and {self.decay_rate!r})')

    # --- evaluation ---------------------------------------------------------------------
    def apply(self, x: ArrayLike, v: ArrayLike) -> FloatArray:
        """v_safe at points, given the learned field there.

        Parameters
        ----------
        x, v : array_like, shape (n, d)
            Points (inside Omega) and v(x) of the learned field.

        Returns
        -------
        ndarray, shape (n, d)
        """
        points = np.atleast_2d(np.asarray(x, dtype=float))
        shifted = np.atleast_2d(np.asarray(v, dtype=float)) - self.goal_velocity
        error = points - self.goal
        gradient = self.gradient(points)
        bound = -0.5 * self.decay_rate * np.einsum('ij,ij->i', gradient, error)
        lower = -self.barrier_rate * (points - self.low)
        upper = self.barrier_rate * (self.high - points)
        return _project(shifted, gradient, bound, lower, upper)

    def gradient(self, points: FloatArray) -> FloatArray:
        """Grad L at points (n, d), shape (n, d): ``P e`` for L_P, else the candidate's."""
        if self.candidate is None or self.candidate.kind == 'quadratic':
            return (points - self.goal) @ self.P.T
        return np.asarray(self.candidate.gradient(points), dtype=float)

    def activity(self, x: ArrayLike, v: ArrayLike) -> dict[str, Any]:
        """How often, and how much, the filter changes the learned field at these points.

        Returns
        -------
        dict
            ``points``, ``active`` (count where ``|v_safe - v| > 1e-9 |v|``),
            ``active_fraction``, ``largest_change`` (in the field's units/s),
            ``largest_relative_change`` (over ``max(|v|, 1e-12)``).
        """
        velocities = np.atleast_2d(np.asarray(v, dtype=float))
        change = np.linalg.norm(self.apply(x, velocities) - velocities, axis=1)
        speed = np.linalg.norm(velocities, axis=1)
        shift = float(np.linalg.norm(self.goal_velocity))
        # The constant shift by v(x*) is not a correction of the filter.
        active = change > shift + 1e-9 * np.maximum(speed, 1e-12)
        n = int(change.size)
        return to_plain({
            'points': n, 'active': int(np.count_nonzero(active)),
            'active_fraction': float(np.count_nonzero(active)) / max(n, 1),
            'largest_change': float(change.max()) if n else 0.0,
            'largest_relative_change': float((change / np.maximum(speed, 1e-12)).max())
            if n else 0.0,
        })

    # --- file ---------------------------------------------------------------------------
    def to_content(self) -> dict[str, Any]:
        """Return the model file's ``safety_filter`` object (P, goal, Omega: the model's)."""
        return dict(to_plain({'decay_rate': self.decay_rate,
                              'barrier_rate': self.barrier_rate,
                              'goal_velocity': self.goal_velocity}))

    @classmethod
    def from_content(cls, content: Any, matrix: FloatArray, goal: FloatArray,
                     low: FloatArray, high: FloatArray,
                     candidate: Any = None) -> SafetyFilter:
        """Rebuild from :meth:`to_content` and the model's candidate, goal and Omega.

        Raises
        ------
        ValueError
            Malformed content (the field named) or parameters that give no proof.
        """
        if not isinstance(content, dict):
            raise ValueError('safety_filter must be an object')
        return cls(P=np.array(matrix, dtype=float), goal=np.array(goal, dtype=float),
                   low=np.array(low, dtype=float), high=np.array(high, dtype=float),
                   decay_rate=checked_scale(content.get('decay_rate'),
                                            'safety_filter.decay_rate'),
                   barrier_rate=checked_scale(content.get('barrier_rate'),
                                              'safety_filter.barrier_rate'),
                   goal_velocity=checked_array(content.get('goal_velocity'), goal.shape,
                                               'safety_filter.goal_velocity'),
                   candidate=candidate)


class FusedFilter:
    """v_safe at one point, fused with the network's read-out (the generator's per-tick path).

    One matrix product on ``z = [h, x, 1]`` (h the hidden layer) gives ``v0``, ``P e``,
    ``v0 + kappa/2 e`` and the barrier rows scaled to [-1, 1]; the common case (no row active:
    ``P e . (v0 + kappa/2 e) <= 0`` and every scaled barrier row strictly inside) then costs
    a few vector operations more than the network alone, otherwise the exact projection runs.

    Parameters
    ----------
    safety : SafetyFilter
    c_matrix : ndarray, shape (d, n_hidden)
    c_offset : ndarray, shape (d,)
        The read-out ``v(x) = c_matrix h + c_offset``.
    """

    def __init__(self, safety: SafetyFilter, c_matrix: FloatArray, c_offset: FloatArray) -> None:
        d, n_hidden = c_matrix.shape
        gamma, kappa = safety.barrier_rate, safety.decay_rate
        middle, half = 0.5 * (safety.low + safety.high), 0.5 * (safety.high - safety.low)
        scale = 1.0 / (gamma * half)
        base = c_offset - safety.goal_velocity
        rows = np.zeros((4 * d, n_hidden + d + 1))
        rows[:d, :n_hidden], rows[:d, -1] = c_matrix, base
        rows[d:2 * d, n_hidden:-1], rows[d:2 * d, -1] = safety.P, -safety.P @ safety.goal
        rows[2 * d:3 * d, :n_hidden] = c_matrix
        rows[2 * d:3 * d, n_hidden:-1] = 0.5 * kappa * np.eye(d)
        rows[2 * d:3 * d, -1] = base - 0.5 * kappa * safety.goal
        rows[3 * d:, :n_hidden] = c_matrix * scale[:, None]
        rows[3 * d:, n_hidden:-1] = np.diag(gamma * scale)
        rows[3 * d:, -1] = (base - gamma * middle) * scale
        self.safety = safety
        self.rows = np.ascontiguousarray(rows)
        self.inputs = np.zeros(n_hidden + d + 1)
        self.inputs[-1] = 1.0
        self.hidden = self.inputs[:n_hidden]
        """Write the hidden layer here, then call with the point."""
        self._point = self.inputs[n_hidden:-1]
        # Views into one output buffer, made once: slicing costs as much as the arithmetic.
        self._out = np.empty(4 * d)
        self._shifted, self._gradient = self._out[:d], self._out[d:2 * d]
        self._d = d

    def __call__(self, point: FloatArray) -> FloatArray:
        """v_safe at ``point`` (shape (d,)), the hidden layer already in :attr:`hidden`."""
        self._point[:] = point
        np.dot(self.rows, self.inputs, out=self._out)
        # Plain floats for the test: numpy's reductions cost ~1 us each on d numbers.
        values = self._out.tolist()
        d = self._d
        if (sum(map(operator.mul, values[d:2 * d], values[2 * d:3 * d])) <= 0.0
                and max(map(abs, values[3 * d:])) < _INSIDE):
            return self._shifted.copy()
        safety = self.safety
        gradient = self._gradient.copy()
        return _project(self._shifted[None], gradient[None],
                        np.array([-0.5 * safety.decay_rate * float(
                            gradient @ (point - safety.goal))]),
                        (safety.barrier_rate * (safety.low - point))[None],
                        (safety.barrier_rate * (safety.high - point))[None])[0]


class WsaqfFusedFilter:
    """:class:`FusedFilter` for the WSAQF candidate (the same function, the same common case).

    On ``u = (x - x*) / l`` and ``t = v0 + kappa/2 e``, ``l grad L . t = 2 S0 u . t + sum_k
    3 f_k+^2 (2 S_k u . t - w_k . t)`` with the hinges ``f_k = (2 S_k u) . u / 2 - w_k . u -
    delta_k``. One matrix product on ``z = [h, x, 1]`` gives every factor that is affine in x
    (``v0``, ``t``, ``2 S0 u``, each ``2 S_k u``, ``u``, the scaled barrier rows, ``w_k . u``
    and ``w_k . t``); the test then costs 1 + 2 K dot products of d floats, and the exact
    projection runs only when a row is active.

    Parameters
    ----------
    safety : SafetyFilter
        With a WSAQF candidate.
    c_matrix : ndarray, shape (d, n_hidden)
    c_offset : ndarray, shape (d,)
    """

    def __init__(self, safety: SafetyFilter, c_matrix: FloatArray, c_offset: FloatArray) -> None:
        candidate = safety.candidate
        d, n_hidden = c_matrix.shape
        gamma, kappa = safety.barrier_rate, safety.decay_rate
        middle, half = 0.5 * (safety.low + safety.high), 0.5 * (safety.high - safety.low)
        scale = 1.0 / (gamma * half)
        base = c_offset - safety.goal_velocity
        n_terms = candidate.n_components
        width = n_hidden + d + 1
        v0 = np.zeros((d, width))
        v0[:, :n_hidden], v0[:, -1] = c_matrix, base
        test = v0.copy()
        test[:, n_hidden:-1] = 0.5 * kappa * np.eye(d)
        test[:, -1] -= 0.5 * kappa * safety.goal

        def linear_in_u(matrix: FloatArray) -> FloatArray:
            """Rows of ``matrix u = matrix (x - x*) / l``."""
            rows = np.zeros((matrix.shape[0], width))
            rows[:, n_hidden:-1] = matrix / candidate.scale
            rows[:, -1] = -matrix @ candidate.goal / candidate.scale
            return rows

        barrier = np.zeros((d, width))
        barrier[:, :n_hidden] = c_matrix * scale[:, None]
        barrier[:, n_hidden:-1] = np.diag(gamma * scale)
        barrier[:, -1] = (base - gamma * middle) * scale
        blocks = [v0, test, linear_in_u(2.0 * candidate._s0),
                  *[linear_in_u(2.0 * matrix) for matrix in candidate._s],
                  linear_in_u(np.eye(d)), barrier,
                  linear_in_u(candidate._w), candidate._w @ test]
        self.safety = safety
        self.rows = np.ascontiguousarray(np.vstack(blocks))
        self.inputs = np.zeros(width)
        self.inputs[-1] = 1.0
        self.hidden = self.inputs[:n_hidden]
        """Write the hidden layer here, then call with the point."""
        self._point = self.inputs[n_hidden:-1]
        self._out = np.empty(self.rows.shape[0])
        self._shifted = self._out[:d]
        self._offsets = candidate.offset.tolist()
        self._d, self._n_terms = d, n_terms

    def __call__(self, point: FloatArray) -> FloatArray:
        """v_safe at ``point`` (shape (d,)), the hidden layer already in :attr:`hidden`."""
        self._point[:] = point
        np.dot(self.rows, self.inputs, out=self._out)
        values = self._out.tolist()
        d, n_terms = self._d, self._n_terms
        test = values[d:2 * d]
        slope = sum(map(operator.mul, values[2 * d:3 * d], test))
        u_start = (3 + n_terms) * d
        u = values[u_start:u_start + d]
        tail = u_start + 2 * d
        for k in range(n_terms):
            su = values[(3 + k) * d:(4 + k) * d]
            hinge = (0.5 * sum(map(operator.mul, su, u)) - values[tail + k]
                     - self._offsets[k])
            if hinge > 0.0:
                slope += 3.0 * hinge * hinge * (sum(map(operator.mul, su, test))
                                                - values[tail + n_terms + k])
        if slope <= 0.0 and max(map(abs, values[u_start + d:tail])) < _INSIDE:
            return self._shifted.copy()
        return self.safety.apply(point[None], (self._shifted + self.safety.goal_velocity)[None])[0]


def fused_filter(safety: SafetyFilter, c_matrix: FloatArray,
                 c_offset: FloatArray) -> FusedFilter | WsaqfFusedFilter:
    """Return the one-point path of this filter's candidate (see :class:`FusedFilter`)."""
    if safety.candidate is not None and safety.candidate.kind == 'wsaqf':
        return WsaqfFusedFilter(safety, c_matrix, c_offset)
    return FusedFilter(safety, c_matrix, c_offset)


def design_filter(matrix: FloatArray, goal: FloatArray, low: FloatArray, high: FloatArray,
                  velocity: Any, points: FloatArray, candidate: Any = None) -> SafetyFilter:
    """Choose kappa and gamma so that the filter leaves the learned field alone almost everywhere.

    Parameters
    ----------
    matrix, goal, low, high : ndarray
        P, x* and Omega, as :class:`SafetyFilter`.
    candidate : object, optional
        The candidate, as :class:`SafetyFilter` (None: L_P).
    velocity : callable
        The learned field, (n, d) -> (n, d).
    points : ndarray, shape (n, d)
        Design points in Omega (the demonstrations and a uniform sample).

    Returns
    -------
    SafetyFilter
        kappa = half the :data:`DECAY_QUANTILE` quantile of ``-2 dL/dt / (e . grad L)`` (at least
        :data:`DECAY_FLOOR` speed/size), gamma = twice the :data:`BARRIER_QUANTILE` quantile of
        the outward speed over the distance to the face (at least :data:`BARRIER_FLOOR`
        speed/size, and above kappa / 2).
    """
    goal_velocity = np.asarray(velocity(goal[None]), dtype=float)[0]
    shifted = np.asarray(velocity(points), dtype=float) - goal_velocity
    speed = float(np.sqrt(np.mean(np.sum(shifted**2, axis=1))))
    size = float(np.max(high - low))
    rate_unit = max(speed, 1e-12) / size
    error = points - goal
    gradient = (error @ matrix.T if candidate is None or candidate.kind == 'quadratic'
                else np.asarray(candidate.gradient(points), dtype=float))
    # The decay row's scale: e . grad L / 2 (= L for L_P).
    value = 0.5 * np.einsum('ij,ij->i', gradient, error)
    away = value > 1e-12 * float(np.max(value, initial=0.0))
    ratio = -np.einsum('ij,ij->i', gradient, shifted)[away] / value[away]
    quantile = float(np.quantile(ratio, DECAY_QUANTILE)) if ratio.size else 0.0
    decay = max(0.5 * quantile, DECAY_FLOOR * rate_unit)
    with np.errstate(divide='ignore', invalid='ignore'):
        outward = np.concatenate([shifted / np.maximum(high - points, 1e-300),
                                  -shifted / np.maximum(points - low, 1e-300)], axis=1)
    outward = outward[np.isfinite(outward)]
    needed = float(np.quantile(np.maximum(outward, 0.0), BARRIER_QUANTILE)) if outward.size \
        else 0.0
    barrier = max(2.0 * needed, BARRIER_FLOOR * rate_unit, decay)
    return SafetyFilter(P=np.array(matrix, dtype=float), goal=np.array(goal, dtype=float),
                        low=np.array(low, dtype=float), high=np.array(high, dtype=float),
                        decay_rate=decay, barrier_rate=barrier, goal_velocity=goal_velocity,
                        candidate=candidate)


def filter_statement(safety: SafetyFilter, grid: str) -> str:
    """One line: what the filter proves, and what became of the grid proof."""
    quadratic = safety.candidate is None or safety.candidate.kind == 'quadratic'
    decay = (f'dL/dt <= -{safety.decay_rate:.3g} L' if quadratic else
             f'dL/dt <= -{0.5 * safety.decay_rate:.3g} (x - x*) . grad L, L the '
             f'{safety.candidate.kind} candidate rising along every ray from x*')
    return (f'certified (run-time filter): the executed field v_safe (v minus v(x*), projected '
            f'so that {decay} and each face distance decays no '
            f'faster than exp(-{safety.barrier_rate:.3g} t)) keeps Omega positively invariant '
            f'and converges {"exponentially " if quadratic else ""}to x* from every start in '
            'Omega, in any dimension and without a grid; grid proof of the learned field: '
            f'{grid}')


def _project(v: FloatArray, g: FloatArray, c: FloatArray, lo: FloatArray,
             hi: FloatArray) -> FloatArray:
    """Exact Euclidean projection of each row of v onto ``{u : lo <= u <= hi, g.u <= c}``.

    Parameters
    ----------
    v, g, lo, hi : ndarray, shape (n, d)
    c : ndarray, shape (n,)
        The set must be non-empty (``lo <= hi`` and ``min over the box of g.u <= c``).
    """
    result = np.clip(v, lo, hi)
    violated = np.einsum('ij,ij->i', g, result) > c
    if not np.any(violated):
        return result
    v, g, c, lo, hi = v[violated], g[violated], c[violated], lo[violated], hi[violated]
    # u_k(mu) = clip(v_k - mu g_k) changes slope where v_k - mu g_k crosses lo_k or hi_k.
    with np.errstate(divide='ignore', invalid='ignore'):
        crossings = np.concatenate([(v - hi) / g, (v - lo) / g], axis=1)
    crossings = np.where(np.isfinite(crossings) & (crossings > 0), crossings, 0.0)
    mus = np.sort(np.concatenate([np.zeros((len(v), 1)), crossings], axis=1), axis=1)
    # phi(mu) = g . clip(v - mu g) is non-increasing: find the bracket where it meets c.
    clipped = np.clip(v[:, None, :] - mus[:, :, None] * g[:, None, :], lo[:, None, :],
                      hi[:, None, :])
    phi = np.einsum('nkd,nd->nk', clipped, g)
    above = phi > c[:, None]
    last = np.minimum(np.sum(above, axis=1), mus.shape[1] - 1)  # first index with phi <= c
    rows = np.arange(len(v))
    mu_hi, phi_hi = mus[rows, last], phi[rows, last]
    mu_lo, phi_lo = mus[rows, last - 1], phi[rows, last - 1]
    drop = phi_lo - phi_hi
    with np.errstate(divide='ignore', invalid='ignore'):
        fraction = np.where(drop > 0, (phi_lo - c) / drop, 1.0)
    mu = mu_lo + np.clip(fraction, 0.0, 1.0) * (mu_hi - mu_lo)
    full = np.clip(v - mu[:, None] * g, lo, hi)
    result[violated] = full
    return result
