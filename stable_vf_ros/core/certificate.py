"""Ex-post stability certificate and dense check of a learned field (Sec. 2.3 / Sec. 4).

The field is a one-hidden-layer sigmoid network in original units,
``v(x) = C @ sigmoid(A @ x + b)``, the Lyapunov candidate is
``L(x) = 1/2 (x - x*)^T P (x - x*)`` and Omega is the box ``[low, high]``.

:func:`certify_field` proves, with sound floating-point-safe bounds, that

1. ``dL/dt = (x - x*)^T P v(x) < 0`` on every cell of an adaptive box cover of Omega outside
   a ball ``B(x*, r)``: each cell's upper bound is the best of an interval, a mean-value and
   two Taylor bounds (:func:`_box_bounds`); undecided cells are bisected, and a cell whose
   centre violates the condition is a counterexample;
2. inside ``B(x*, r)`` the linearisation dominates: with ``J = J(x*)``,
   ``lambda = -lambda_max((P J + J^T P) / 2) > 0`` and a Hessian bound ``H`` of the network,
   ``dL/dt <= ||P v(x*)|| ||e|| - lambda ||e||^2 + 1/2 ||P|| H ||e||^3 < 0`` for
   ``rho_- < ||e|| <= r``, and ``v`` is a contraction in the P-metric for ``||e|| < r_lin``;
3. ``n . v <= 0`` on every (d-1)-dimensional cell of every face of Omega.

Together: Omega is positively invariant, every trajectory starting in Omega enters the
contracting sublevel set around x* and converges to the unique equilibrium there, which lies
within ``rho_-`` (of the order of round-off when v(x*) = 0 is imposed) of x*. The proof
holds for the network as given, in exact arithmetic; every bound carries a relative round-off
slack of :data:`ROUNDOFF_RELATIVE_SLACK`. Nothing is claimed unless every piece holds within
the time budget.

:func:`dense_check` is the cheap statistical companion: L-dot and n . v on 1e5 random points.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.special import expit

from stable_vf_ros.core.files import to_plain

SIGMOID_SECOND_DERIVATIVE_MAX = 1.0 / (6.0 * math.sqrt(3.0))
"""max |sigmoid''|, attained at z = -/+ ln(2 + sqrt(3))."""
_SIGMOID_SECOND_DERIVATIVE_ARGMAX = math.log(2.0 + math.sqrt(3.0))
ROUNDOFF_RELATIVE_SLACK = 1e-12
"""Relative slack added to every floating-point bound (sums of R + d terms err by ~1e-14)."""
_INITIAL_CELLS = 256  # coarse start: refinement goes only where the bound needs it
_CHUNK = 1024  # boxes per vectorised batch; (1024, R) arrays stay in cache
_MAX_LISTED_CELLS = 10


@dataclass(frozen=True)
class _Network:
    """The field ``v(x) = C sigmoid(A x + b)`` in original units."""

    A: NDArray[np.float64]
    b: NDArray[np.float64]
    C: NDArray[np.float64]

    @property
    def n_dims(self) -> int:
        return int(self.A.shape[1])

    @property
    def n_hidden(self) -> int:
        return int(self.A.shape[0])


@dataclass(frozen=True)
class _AffineCoefficients:
    """Scalar function ``f(x) = sum_j w_j(x) sigmoid(z_j(x))`` with ``w(x) = w0 + W (x - x0)``.

    ``dL/dt`` is ``w0 = 0, W = C^T P, x0 = x*``; a border face's ``n . v = s v_k`` is
    ``w0 = s C[k], W = 0``.
    """

    w0: NDArray[np.float64]  # shape (R,)
    W: NDArray[np.float64]
    origin: NDArray[np.float64]  # shape (d,)


@dataclass(frozen=True)
class _BoxBounds:
    """Upper bounds of f over N boxes, each shape (N,), and f at the box centres."""

    centre_value: NDArray[np.float64]
    interval: NDArray[np.float64]
    mean_value: NDArray[np.float64]
    taylor: NDArray[np.float64]
    taylor3: NDArray[np.float64]
    slack: NDArray[np.float64]

    @property
    def upper(self) -> NDArray[np.float64]:
        """Best sound bound: the minimum of the four plus the round-off slack."""
        best = np.minimum(np.minimum(self.interval, self.mean_value),
                          np.minimum(self.taylor, self.taylor3))
        return best + self.slack


def _sigmoid_slope(s: NDArray[np.float64]) -> NDArray[np.float64]:
    return s * (1.0 - s)


def _slope_interval(lo: NDArray[np.float64], hi: NDArray[np.float64],
                    sig_lo: NDArray[np.float64], sig_hi: NDArray[np.float64]
                    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Range of sigmoid' over [lo, hi] (given sigmoid at both ends).

    sigmoid' is unimodal with its peak 1/4 at 0: the maximum is 1/4 if 0 is inside, else the
    larger end value; the minimum is the smaller end value.
    """
    at_lo, at_hi = _sigmoid_slope(sig_lo), _sigmoid_slope(sig_hi)
    peak = np.where((lo <= 0.0) & (hi >= 0.0), 0.25, np.maximum(at_lo, at_hi))
    return np.minimum(at_lo, at_hi), peak


def _curvature_of(s: NDArray[np.float64]) -> NDArray[np.float64]:
    """Return sigmoid'' from sigmoid values s."""
    return s * (1.0 - s) * (1.0 - 2.0 * s)


def _curvature_interval(lo: NDArray[np.float64], hi: NDArray[np.float64],
                        sig_lo: NDArray[np.float64] | None = None,
                        sig_hi: NDArray[np.float64] | None = None
                        ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Range of sigmoid'' over [lo, hi].

    sigmoid'' increases up to -z1, decreases on [-z1, z1] and increases after z1
    (z1 = ln(2 + sqrt 3)), so the extremes are at the ends or at -z1 (max) / z1 (min).
    """
    at_lo = _curvature_of(expit(lo) if sig_lo is None else sig_lo)
    at_hi = _curvature_of(expit(hi) if sig_hi is None else sig_hi)
    z1 = _SIGMOID_SECOND_DERIVATIVE_ARGMAX
    top = np.where((lo <= -z1) & (hi >= -z1), SIGMOID_SECOND_DERIVATIVE_MAX,
                   np.maximum(at_lo, at_hi))
    bottom = np.where((lo <= z1) & (hi >= z1), -SIGMOID_SECOND_DERIVATIVE_MAX,
                      np.minimum(at_lo, at_hi))
    return bottom, top


def _interval_product(a_lo: NDArray[np.float64], a_hi: NDArray[np.float64],
                      b_lo: NDArray[np.float64], b_hi: NDArray[np.float64]
                      ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Range of a * b for a in [a_lo, a_hi], b in [b_lo, b_hi] (elementwise)."""
    p1, p2, p3, p4 = a_lo * b_lo, a_lo * b_hi, a_hi * b_lo, a_hi * b_hi
    return (np.minimum(np.minimum(p1, p2), np.minimum(p3, p4)),
            np.maximum(np.maximum(p1, p2), np.maximum(p3, p4)))


def _product_with_nonnegative(a_lo: NDArray[np.float64], a_hi: NDArray[np.float64],
                              b_lo: NDArray[np.float64], b_hi: NDArray[np.float64]
                              ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Range of a * b when 0 <= b_lo <= b_hi: each end of a meets its best end of b."""
    return (np.minimum(a_lo * b_lo, a_lo * b_hi), np.maximum(a_hi * b_lo, a_hi * b_hi))


def _box_bounds(net: _Network, coef: _AffineCoefficients, centres: NDArray[np.float64],
                half_widths: NDArray[np.float64]) -> _BoxBounds:
    """Four sound upper bounds of ``f = sum_j w_j sigma(z_j)`` over boxes ``c +- h``.

    With ``delta = x - c``, ``|delta_k| <= h_k`` and interval enclosures ``[.]`` over the box of
    the pre-activations ``z = A x + b``, of sigma, sigma', sigma'' and of the affine ``w``:

    - interval:   ``f(x) <= sum_j sup([w_j] [sigma_j])``;
    - mean value: ``f(x) <= f(c) + sum_k sup_box |d_k f| h_k`` with
      ``d_k f = sum_j W_jk sigma_j + w_j sigma'_j A_jk``;
    - Taylor:     ``f(x) <= f(c) + sum_k |d_k f(c)| h_k + 1/2 sum_kl H_kl h_k h_l`` where
      ``H_kl >= sup_box |d_kl f|`` off the diagonal and ``H_kk >= max(sup_box d_kk f, 0)``,
      ``d_kl f = sum_j (W_jk A_jl + W_jl A_jk) sigma'_j + w_j sigma''_j A_jk A_jl``;
    - Taylor 3:   ``f(x) <= f(c) + sum_k |d_k f(c)| h_k + 1/2 sum_kl H_kl(c) h_k h_l + R3/6``
      with the exact Hessian at c (same sign rule on the diagonal) and
      ``R3 = sum_j 3 |W_j| h sup|sigma''_j| (|a_j| h)^2 + sup|w_j| sup|sigma'''_j| (|a_j| h)^3``
      bounding ``|D^3 f(xi)[delta, delta, delta]|`` (``D^3 f = 3 W sym sigma'' a a + w
      sigma''' a a a`` per neuron, w being affine).

    Each holds for every x in the box in exact arithmetic (mean-value theorem, Taylor with
    Lagrange remainder); the returned ``slack`` (1e-12 of the magnitudes involved) covers
    the floating-point error.

    Parameters
    ----------
    net : _Network
    coef : _AffineCoefficients
    centres : ndarray, shape (n_boxes, n_dims)
    half_widths : ndarray, shape (n_boxes, n_dims)
        Zero along a fixed coordinate (faces).

    Returns
    -------
    _BoxBounds
    """
    a, abs_a = net.A, np.abs(net.A)
    w_matrix, abs_w = coef.W, np.abs(coef.W)
    z_centre = centres @ a.T + net.b
    z_radius = half_widths @ abs_a.T
    z_lo, z_hi = z_centre - z_radius, z_centre + z_radius

    sig_c = expit(z_centre)
    sig_lo, sig_hi = expit(z_lo), expit(z_hi)
    slope_c = _sigmoid_slope(sig_c)
    slope_lo, slope_hi = _slope_interval(z_lo, z_hi, sig_lo, sig_hi)
    curv_lo, curv_hi = _curvature_interval(z_lo, z_hi, sig_lo, sig_hi)

    w_centre = coef.w0 + (centres - coef.origin) @ w_matrix.T
    w_radius = half_widths @ abs_w.T
    w_lo, w_hi = w_centre - w_radius, w_centre + w_radius

    centre_value = np.sum(w_centre * sig_c, axis=1)
    interval = np.sum(_product_with_nonnegative(w_lo, w_hi, sig_lo, sig_hi)[1], axis=1)

    # Gradient enclosure over the box (mid-radius form of each sum).
    ws_lo, ws_hi = _product_with_nonnegative(w_lo, w_hi, slope_lo, slope_hi)
    grad_mid = 0.5 * (sig_lo + sig_hi) @ w_matrix + 0.5 * (ws_lo + ws_hi) @ a
    grad_rad = 0.5 * (sig_hi - sig_lo) @ abs_w + 0.5 * (ws_hi - ws_lo) @ abs_a
    grad_sup = np.abs(grad_mid) + grad_rad
    mean_value = centre_value + np.sum(grad_sup * half_widths, axis=1)

    grad_centre = sig_c @ w_matrix + (w_centre * slope_c) @ a
    n_dims, n_hidden = net.n_dims, net.n_hidden
    mixed = w_matrix[:, :, None] * a[:, None, :]
    mixed = (mixed + mixed.transpose(0, 2, 1)).reshape(n_hidden, n_dims * n_dims)
    outer = (a[:, :, None] * a[:, None, :]).reshape(n_hidden, n_dims * n_dims)
    wc_lo, wc_hi = _interval_product(w_lo, w_hi, curv_lo, curv_hi)
    hess_mid = (0.5 * (slope_lo + slope_hi) @ mixed + 0.5 * (wc_lo + wc_hi) @ outer)
    hess_rad = (0.5 * (slope_hi - slope_lo) @ np.abs(mixed) + 0.5 * (wc_hi - wc_lo) @ np.abs(outer))
    hess_mid = hess_mid.reshape(-1, n_dims, n_dims)
    hess_rad = hess_rad.reshape(-1, n_dims, n_dims)
    hess_bound = np.abs(hess_mid) + hess_rad
    diagonal = np.arange(n_dims)
    hess_bound[:, diagonal, diagonal] = np.maximum(
        hess_mid[:, diagonal, diagonal] + hess_rad[:, diagonal, diagonal], 0.0)
    quadratic = np.einsum('nk,nkl,nl->n', half_widths, hess_bound, half_widths)
    linear = np.sum(np.abs(grad_centre) * half_widths, axis=1)
    taylor = centre_value + linear + 0.5 * quadratic

    # Third order: exact Hessian at the centre, so cancelling read-out weights only loosen
    # the cubic remainder. |sigma'''| <= min(1/8, sigma') since |1 - 6 s + 6 s^2| <= 1.
    hess_centre = (slope_c @ mixed + (w_centre * _curvature_of(sig_c)) @ outer).reshape(
        -1, n_dims, n_dims)
    hess_centre_bound = np.abs(hess_centre)
    hess_centre_bound[:, diagonal, diagonal] = np.maximum(
        hess_centre[:, diagonal, diagonal], 0.0)
    quadratic_centre = np.einsum('nk,nkl,nl->n', half_widths, hess_centre_bound, half_widths)
    curvature_abs = np.maximum(np.abs(curv_lo), np.abs(curv_hi))
    third_abs = np.minimum(0.125, slope_hi)
    w_abs = np.maximum(np.abs(w_lo), np.abs(w_hi))
    cubic = np.sum(3.0 * w_radius * curvature_abs * z_radius**2
                   + w_abs * third_abs * z_radius**3, axis=1)
    taylor3 = centre_value + linear + 0.5 * quadratic_centre + cubic / 6.0

    # Round-off: of the sums themselves, and of z = A x + b (its error, ~1e-16 of
    # |A| |x| + |b|, moves sigma by at most sigma'_max times that).
    z_magnitude = np.abs(centres) @ abs_a.T + np.abs(net.b) + z_radius
    magnitude = (np.sum(np.abs(w_centre) * sig_c, axis=1)
                 + np.sum(np.abs(w_lo) + np.abs(w_hi), axis=1)
                 + np.sum((np.abs(w_lo) + np.abs(w_hi)) * slope_hi * z_magnitude, axis=1)
                 + np.sum(grad_sup * half_widths, axis=1) + linear + quadratic
                 + quadratic_centre + cubic)
    return _BoxBounds(centre_value=centre_value, interval=interval, mean_value=mean_value,
                      taylor=taylor, taylor3=taylor3, slack=ROUNDOFF_RELATIVE_SLACK * magnitude)


def _chunked_bounds(net: _Network, coef: _AffineCoefficients, centres: NDArray[np.float64],
                    half_widths: NDArray[np.float64], deadline: float
                    ) -> tuple[NDArray[np.float64], NDArray[np.float64]] | None:
    """Upper bound and centre value, shape (n_boxes,) each; None once the deadline passed."""
    upper = np.empty(len(centres))
    centre_value = np.empty(len(centres))
    for start in range(0, len(centres), _CHUNK):
        if time.perf_counter() > deadline:
            return None
        part = slice(start, start + _CHUNK)
        bounds = _box_bounds(net, coef, centres[part], half_widths[part])
        upper[part] = bounds.upper
        centre_value[part] = bounds.centre_value
    return upper, centre_value


@dataclass
class _CoverResult:
    """Outcome of covering one region (interior or one face) by adaptively refined boxes."""

    checked: int = 0
    failed_centres: list[NDArray[np.float64]] = field(default_factory=list)
    failed_half_widths: list[NDArray[np.float64]] = field(default_factory=list)
    failed_bounds: list[NDArray[np.float64]] = field(default_factory=list)
    failed_values: list[NDArray[np.float64]] = field(default_factory=list)
    counterexamples: int = 0
    worst_accepted: float = -math.inf
    unresolved: int = 0
    timed_out: bool = False
    stopped_early: bool = False

    @property
    def n_failed(self) -> int:
        return int(sum(len(c) for c in self.failed_centres))

    def record_failures(self, centres: NDArray[np.float64], half_widths: NDArray[np.float64],
                        upper: NDArray[np.float64], values: NDArray[np.float64]) -> None:
        if len(centres):
            self.failed_centres.append(centres)
            self.failed_half_widths.append(half_widths)
            self.failed_bounds.append(upper)
            self.failed_values.append(values)

    def listed_cells(self, face: str | None = None,
                     normal: NDArray[np.float64] | None = None) -> list[dict[str, Any]]:
        """Return the few most violating failed cells (largest value at the centre first)."""
        if not self.failed_centres:
            return []
        centres = np.concatenate(self.failed_centres)
        half_widths = np.concatenate(self.failed_half_widths)
        bounds = np.concatenate(self.failed_bounds)
        values = np.concatenate(self.failed_values)
        order = np.argsort(-values)[:_MAX_LISTED_CELLS]
        cells = []
        for i in order:
            cell: dict[str, Any] = {
                'low': [float(v) for v in centres[i] - half_widths[i]],
                'high': [float(v) for v in centres[i] + half_widths[i]],
                'upper_bound': float(bounds[i]), 'centre_value': float(values[i])}
            if face is not None:
                cell['face'] = face
            if normal is not None:
                cell['normal'] = [float(v) for v in normal]
            cells.append(cell)
        return cells


def _split(centres: NDArray[np.float64], half_widths: NDArray[np.float64],
           free: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Bisect boxes along every free dimension at least half as wide as the widest one.

    All coordinates share one unit, so comparing widths directly keeps cells near-cubic.

    Parameters
    ----------
    centres, half_widths : ndarray, shape (n_boxes, n_dims)
    free : ndarray, shape (n_dims,)
        1 for a free coordinate, 0 for a face's fixed one.

    Returns
    -------
    centres, half_widths : ndarray, shape (n_children, n_dims)
    """
    scaled = half_widths * free
    along = (scaled >= 0.5 * scaled.max(axis=1, keepdims=True)) & (scaled > 0)
    for k in range(centres.shape[1]):
        mask = along[:, k]
        if not np.any(mask):
            continue
        keep_c, keep_h, keep_a = centres[~mask], half_widths[~mask], along[~mask]
        split_h = half_widths[mask].copy()
        split_h[:, k] *= 0.5
        lower_c, upper_c = centres[mask].copy(), centres[mask].copy()
        lower_c[:, k] -= split_h[:, k]
        upper_c[:, k] += split_h[:, k]
        centres = np.concatenate([keep_c, lower_c, upper_c])
        half_widths = np.concatenate([keep_h, split_h, split_h])
        along = np.concatenate([keep_a, along[mask], along[mask]])
    return centres, half_widths


@dataclass(frozen=True)
class _CoverSettings:
    """How a region is covered: refinement floor, budget and acceptance rule."""

    min_half_width: float
    deadline: float
    max_cells: int
    strict: bool  # dL/dt < 0 (interior) or n . v <= 0 (faces)


def _cover(net: _Network, coef: _AffineCoefficients, centres: NDArray[np.float64],
           half_widths: NDArray[np.float64], free: NDArray[np.float64],
           settings: _CoverSettings, *, skip_centre: NDArray[np.float64] | None = None,
           skip_radius: float = 0.0) -> _CoverResult:
    """Decide every box: accept (bound below 0), refute (centre value violates) or bisect.

    Boxes entirely inside ``B(skip_centre, skip_radius)`` are dropped. Boxes that reach the
    minimum half-width undecided count as failed. After a round that found a counterexample
    the remaining undecided boxes are reported as unresolved instead of refined further:
    the region already cannot be certified.
    """
    result = _CoverResult()
    while len(centres):
        if skip_centre is not None and skip_radius > 0:
            farthest = np.linalg.norm(np.abs(centres - skip_centre) + half_widths, axis=1)
            outside = farthest > skip_radius
            centres, half_widths = centres[outside], half_widths[outside]
            if not len(centres):
                break
        if result.checked + len(centres) > settings.max_cells:
            result.unresolved += len(centres)
            result.stopped_early = True
            break
        evaluated = _chunked_bounds(net, coef, centres, half_widths, settings.deadline)
        if evaluated is None:
            result.unresolved += len(centres)
            result.timed_out = True
            break
        upper, values = evaluated
        result.checked += len(centres)
        accepted = upper < 0.0 if settings.strict else upper <= 0.0
        if np.any(accepted):
            result.worst_accepted = max(result.worst_accepted, float(upper[accepted].max()))
        violated = ~accepted & (values >= 0.0 if settings.strict else values > 0.0)
        if skip_centre is not None:
            # inside the ball dL/dt >= 0 only happens within rho_- of x*: no counterexample
            violated &= np.linalg.norm(centres - skip_centre, axis=1) > skip_radius
        at_floor = np.all((half_widths * free) <= settings.min_half_width, axis=1)
        failed = violated | (~accepted & at_floor)
        result.counterexamples += int(np.count_nonzero(violated))
        result.record_failures(centres[failed], half_widths[failed], upper[failed],
                               values[failed])
        refine = ~accepted & ~failed
        if result.counterexamples and np.any(refine):
            result.unresolved += int(np.count_nonzero(refine))
            result.stopped_early = True
            break
        centres, half_widths = _split(centres[refine], half_widths[refine], free)
    return result


def _grid(low: NDArray[np.float64], high: NDArray[np.float64], free: NDArray[np.float64],
          n_cells: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Near-cubic cells covering the box [low, high] (fixed coordinates where free == 0).

    Returns
    -------
    centres, half_widths : ndarray, shape (n_boxes, n_dims)
    """
    extent = high - low
    n_free = int(np.count_nonzero(free))
    if n_free == 0:
        return low[None, :].copy(), np.zeros((1, low.size))
    side = (np.prod(extent[free > 0]) / n_cells) ** (1.0 / n_free)
    counts = np.where(free > 0, np.maximum(1, np.round(extent / side)), 1).astype(int)
    axes = [low[k] + (np.arange(counts[k]) + 0.5) * extent[k] / counts[k] if free[k] > 0
            else np.array([low[k]]) for k in range(low.size)]
    centres = np.stack(np.meshgrid(*axes, indexing='ij'), axis=-1).reshape(-1, low.size)
    half_widths = np.broadcast_to(0.5 * extent / counts * free, centres.shape).copy()
    return centres, half_widths


@dataclass(frozen=True)
class _BallClosure:
    """Linearisation at x*: decay rate, Hessian bound and the radii derived from them."""

    decay_rate: float
    goal_velocity_norm: float
    hessian_bound: float
    linearisation_radius: float
    ball_radius: float
    equilibrium_radius: float
    reason: str

    @property
    def holds(self) -> bool:
        return not self.reason


def _hessian_bound(net: _Network, goal: NDArray[np.float64], radius: float) -> float:
    """H with ``||D^2 v(x)[e, u]|| <= H ||e|| ||u||`` on ``||x - x*|| <= radius``.

    Hence ``||v(x) - v(x*) - J(x*) e|| <= H ||e||^2 / 2`` and ``||J(x) - J(x*)|| <= H ||e||``.
    The minimum of three bounds: per neuron ``sum_j ||C_j|| ||a_j||^2 m_j``; spectral
    ``||C|| ||A|| max_j m_j ||a_j||`` (``m_j = max |sigma''|`` over neuron j's pre-activation
    range on the ball); and ``||D^2 v(x*)||_F + radius K3`` with the third-derivative bound
    ``K3 = min(sum_j ||C_j|| ||a_j||^3, ||C|| ||A|| max_j ||a_j||^2) / 8``.
    """
    row_norms = np.linalg.norm(net.A, axis=1)
    z_goal = net.A @ goal + net.b
    lo, hi = _curvature_interval(z_goal - row_norms * radius, z_goal + row_norms * radius)
    curvature = np.maximum(np.abs(lo), np.abs(hi))
    column_norms = np.linalg.norm(net.C, axis=0)
    c_norm, a_norm = np.linalg.norm(net.C, 2), np.linalg.norm(net.A, 2)
    per_neuron = float(np.sum(column_norms * row_norms**2 * curvature))
    spectral = float(c_norm * a_norm * np.max(curvature * row_norms))
    # Exact second derivative at x* plus a third-derivative remainder (|sigma'''| <= 1/8):
    # tight when the read-out weights are large and cancel (small regularisation).
    tensor = np.einsum('ij,j,jk,jl->ikl', net.C, _curvature_of(expit(z_goal)), net.A, net.A)
    third = min(float(np.sum(column_norms * row_norms**3)),
                float(c_norm * a_norm * np.max(row_norms**2))) / 8.0
    taylor = float(np.linalg.norm(tensor)) + radius * third
    return (1.0 + ROUNDOFF_RELATIVE_SLACK) * min(per_neuron, spectral, taylor)


def _largest_radius(condition: Callable[[float], bool], r_max: float) -> float:
    """Largest r in (0, r_max] with condition(r), for a condition monotone in r (bisection)."""
    if condition(r_max):
        return r_max
    lo, hi = 0.0, r_max
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if condition(mid):
            lo = mid
        else:
            hi = mid
    return lo


def _close_ball(net: _Network, p_matrix: NDArray[np.float64], goal: NDArray[np.float64],
                r_max: float) -> _BallClosure:
    """Ball around x* on which the linearisation at x* proves dL/dt < 0 and contraction.

    With ``e = x - x*``, ``beta >= ||P v(x*)||``, ``lambda = -lambda_max((P J + J^T P)/2)``
    and H from :func:`_hessian_bound` on ``B(x*, r)``:
    ``dL/dt <= ||e|| (beta - lambda ||e|| + 1/2 ||P|| H ||e||^2)``, negative for
    ``rho_- < ||e|| < rho_+`` (roots of the quadratic); and
    ``P J(x) + J(x)^T P <= -2 (lambda - ||P|| H ||e||) I``, negative definite (v contracts
    in the P-metric) for ``||e|| < r_lin = lambda / (||P|| H)``.
    """
    z_goal = net.A @ goal + net.b
    sig = expit(z_goal)
    v_goal = net.C @ sig
    jac = (net.C * _sigmoid_slope(sig)) @ net.A
    sym = 0.5 * (p_matrix @ jac + jac.T @ p_matrix)
    p_eigs = np.linalg.eigvalsh(p_matrix)
    p_max, p_min = float(p_eigs[-1]), float(p_eigs[0])
    decay = -float(np.linalg.eigvalsh(sym)[-1])
    decay -= ROUNDOFF_RELATIVE_SLACK * float(np.abs(p_matrix).sum() * np.abs(jac).sum())
    v_norm = float(np.linalg.norm(v_goal))
    v_error = ROUNDOFF_RELATIVE_SLACK * float(np.linalg.norm(np.abs(net.C) @ sig))
    beta = p_max * (v_norm + v_error)
    if decay <= 0.0:
        return _BallClosure(decay, v_norm, math.nan, 0.0, 0.0, math.nan,
                            'P J + J^T P is not negative definite at x* '
                            f'(largest eigenvalue of its half {-decay:.3g})')

    def contracting(r: float) -> bool:
        return r * p_max * _hessian_bound(net, goal, r) < decay

    def roots(hessian: float) -> tuple[float, float]:
        if hessian <= 0.0:
            return beta / decay, math.inf
        disc = decay**2 - 2.0 * p_max * hessian * beta
        if disc <= 0.0:
            return math.nan, math.nan
        root = math.sqrt(disc)
        return 2.0 * beta / (decay + root), (decay + root) / (p_max * hessian)

    def decreasing(r: float) -> bool:
        upper = roots(_hessian_bound(net, goal, r))[1]
        return not math.isnan(upper) and r < upper

    r_lin = 0.99 * _largest_radius(contracting, r_max)
    r_ball = max(0.99 * _largest_radius(decreasing, r_max), r_lin)
    hessian = _hessian_bound(net, goal, r_ball)
    rho_minus, _ = roots(hessian)
    reason = ''
    if math.isnan(rho_minus):
        reason = (f'v(x*) = {v_norm:.3g} is too large for the linearisation at x* '
                  f'(decay rate {decay:.3g}, Hessian bound {hessian:.3g})')
    elif rho_minus >= r_lin * math.sqrt(p_min / p_max):
        reason = (f'the offset of the equilibrium allowed by v(x*) = {v_norm:.3g} '
                  f'({rho_minus:.3g}) does not fit inside the contraction ball ({r_lin:.3g})')
    return _BallClosure(decay, v_norm, hessian, r_lin, r_ball, rho_minus, reason)


@dataclass(frozen=True)
class Certificate:
    """Outcome of :func:`certify_field`; ``certified`` only when every piece was proven.

    Attributes
    ----------
    certified : bool
    statement : str
        One line for humans: the claim, or what failed.
    n_dims, hidden_neurons : int
    decay_rate : float
        ``lambda = -lambda_max((P J + J^T P) / 2)`` at x* (NaN-free: may be <= 0).
    goal_velocity_norm : float
        ``||v(x*)||``.
    hessian_bound : float or None
    linearisation_radius : float
        Contraction radius r_lin of the linearisation.
    ball_radius : float
        Radius r of the ball around x* excluded from the cell cover.
    equilibrium_radius : float or None
        rho_-: the equilibrium lies within this distance of x*.
    cells_checked, cells_failed, counterexample_cells, cells_unresolved : int
        Interior cover (cells bounded, undecided at the floor or refuted, refuted, unchecked).
    failing_cells : list of dict
        A few failing interior cells (low, high, upper_bound, centre_value).
    worst_interior_bound : float or None
        Largest upper bound of dL/dt among accepted cells.
    border_cells_checked, border_cells_failed, border_cells_unresolved : int
    failing_border_cells : list of dict
    worst_border_bound : float or None
        Largest upper bound of n . v among accepted face cells.
    faces : dict
        Per face: cells checked, failed, worst bound.
    min_cell_size : float
        Smallest half-width a cell may be bisected to (original units).
    time_s, time_budget_s : float
    timed_out : bool
    """

    certified: bool
    statement: str
    n_dims: int
    hidden_neurons: int
    decay_rate: float
    goal_velocity_norm: float
    hessian_bound: float | None
    linearisation_radius: float
    ball_radius: float
    equilibrium_radius: float | None
    cells_checked: int
    cells_failed: int
    counterexample_cells: int
    cells_unresolved: int
    failing_cells: list[dict[str, Any]]
    worst_interior_bound: float | None
    border_cells_checked: int
    border_cells_failed: int
    border_cells_unresolved: int
    failing_border_cells: list[dict[str, Any]]
    worst_border_bound: float | None
    faces: dict[str, dict[str, Any]]
    min_cell_size: float
    time_s: float
    time_budget_s: float
    timed_out: bool

    def to_dict(self) -> dict[str, Any]:
        """Plain-Python (JSON-ready) copy: floats, ints, bools, str, lists, dicts, None."""
        return dict(to_plain(asdict(self)))


def _finite_or_none(value: float) -> float | None:
    return float(value) if math.isfinite(value) else None


def _validated(a_matrix: ArrayLike, b_vector: ArrayLike, c_matrix: ArrayLike,
               p_matrix: ArrayLike, goal: ArrayLike, low: ArrayLike, high: ArrayLike
               ) -> tuple[_Network, NDArray[np.float64], NDArray[np.float64],
                          NDArray[np.float64], NDArray[np.float64]]:
    """Check shapes, finiteness, P symmetric positive definite and x* strictly inside Omega."""
    arrays = {name: np.asarray(value, dtype=float) for name, value in
              (('A', a_matrix), ('b', b_vector), ('C', c_matrix), ('P', p_matrix),
               ('goal', goal), ('low', low), ('high', high))}
    for name, value in arrays.items():
        if not np.all(np.isfinite(value)):
            raise ValueError(f'certify_field: {name} contains NaN or inf')
    a, b, c, p = arrays['A'], arrays['b'], arrays['C'], arrays['P']
    goal_v, low_v, high_v = arrays['goal'], arrays['low'], arrays['high']
    if a.ndim != 2:
        raise ValueError(f'certify_field: A must have shape (R, d), got {a.shape}')
    n_hidden, n_dims = a.shape
    expected = {'b': (n_hidden,), 'C': (n_dims, n_hidden), 'P': (n_dims, n_dims),
                'goal': (n_dims,), 'low': (n_dims,), 'high': (n_dims,)}
    for name, shape in expected.items():
        if arrays[name].shape != shape:
            raise ValueError(f'certify_field: {name} must have shape {shape} for A of shape '
                             f'{a.shape}, got {arrays[name].shape}')
    if not np.allclose(p, p.T, rtol=0.0, atol=1e-12 * np.abs(p).max()):
        raise ValueError('certify_field: P is not symmetric')
    p = 0.5 * (p + p.T)
    if np.linalg.eigvalsh(p)[0] <= 0.0:
        raise ValueError('certify_field: P is not positive definite')
    if np.any(high_v <= low_v):
        raise ValueError(f'certify_field: empty workspace, low {low_v} high {high_v}')
    if np.any(goal_v <= low_v) or np.any(goal_v >= high_v):
        raise ValueError(f'certify_field: goal {goal_v} is not strictly inside the workspace '
                         f'[{low_v}, {high_v}]')
    return _Network(a, b, c), p, goal_v, low_v, high_v


def certify_field(A: ArrayLike, b: ArrayLike, C: ArrayLike, P: ArrayLike,  # noqa: N803
                  goal: ArrayLike, low: ArrayLike, high: ArrayLike, *,
                  time_budget: float = 10.0, min_cell_fraction: float = 1e-7,
                  max_cells: int = 5_000_000, max_equilibrium_offset: float | None = None,
                  axis_names: Sequence[str] | None = None) -> Certificate:
    """Prove asymptotic stability of every start in Omega, or say where the proof fails.

    Parameters
    ----------
    A : array_like, shape (R, d)
    b : array_like, shape (R,)
    C : array_like, shape (d, R)
        The field ``v(x) = C @ sigmoid(A @ x + b)`` in original units.
    P : array_like, shape (d, d)
        Symmetric positive definite matrix of ``L(x) = 1/2 (x - x*)^T P (x - x*)``.
    goal : array_like, shape (d,)
        x*, strictly inside Omega.
    low, high : array_like, shape (d,)
        Omega = [low, high].
    time_budget : float
        Seconds; when it runs out the result is not certified.
    min_cell_fraction : float
        Cells are not bisected below this fraction of Omega's largest side.
    max_cells : int
        Cap on the number of cells bounded per region.
    max_equilibrium_offset : float, optional
        Largest accepted bound rho_- on the distance of the equilibrium from x* (it is not
        exactly x* when v(x*) != 0); default 1e-4 of Omega's diagonal.
    axis_names : sequence of str, optional
        Names for the faces (``'x_high'``); default ``x0, x1, ...``.

    Returns
    -------
    Certificate

    Raises
    ------
    ValueError
        Inconsistent shapes, non-finite values, P not symmetric positive definite, or the goal
        not strictly inside Omega.

    Notes
    -----
    The claim holds in exact arithmetic for the network as given; bounds carry a relative
    round-off slack of :data:`ROUNDOFF_RELATIVE_SLACK`. See the module docstring for the
    inequalities and :func:`_box_bounds` for the cell bounds.
    """
    start = time.perf_counter()
    deadline = start + float(time_budget)
    net, p_matrix, goal_v, low_v, high_v = _validated(A, b, C, P, goal, low, high)
    n_dims = net.n_dims
    names = list(axis_names) if axis_names is not None else [f'x{k}' for k in range(n_dims)]
    if len(names) != n_dims:
        raise ValueError(f'certify_field: {len(names)} axis names for {n_dims} dimensions')
    extent = high_v - low_v
    min_half_width = float(min_cell_fraction * extent.max())
    r_max = float(np.linalg.norm(np.maximum(goal_v - low_v, high_v - goal_v)))
    ball = _close_ball(net, p_matrix, goal_v, r_max)
    reasons = [ball.reason] if ball.reason else []
    offset_limit = (1e-4 * float(np.linalg.norm(extent)) if max_equilibrium_offset is None
                    else float(max_equilibrium_offset))
    if ball.holds and ball.equilibrium_radius > offset_limit:
        reasons.append(f'v(x*) = {ball.goal_velocity_norm:.3g} allows the equilibrium to be '
                       f'{ball.equilibrium_radius:.3g} away from x* (limit {offset_limit:.3g})')

    faces: dict[str, dict[str, Any]] = {}
    border_failed_cells: list[dict[str, Any]] = []
    border = _CoverResult()
    worst_border = -math.inf
    face_settings = _CoverSettings(min_half_width, deadline, max_cells, strict=False)
    for k in range(n_dims):
        free = np.ones(n_dims)
        free[k] = 0.0
        for side, coordinate, sign in (('low', low_v[k], -1.0), ('high', high_v[k], 1.0)):
            face_low, face_high = low_v.copy(), high_v.copy()
            face_low[k] = face_high[k] = coordinate
            centres, half_widths = _grid(face_low, face_high, free,
                                         max(16, round(_INITIAL_CELLS ** ((n_dims - 1) / n_dims))))
            coef = _AffineCoefficients(sign * net.C[k], np.zeros((net.n_hidden, n_dims)), goal_v)
            result = _cover(net, coef, centres, half_widths, free, face_settings)
            name = f'{names[k]}_{side}'
            faces[name] = {'cells_checked': result.checked, 'cells_failed': result.n_failed,
                           'cells_unresolved': result.unresolved,
                           'worst_bound': _finite_or_none(result.worst_accepted)}
            border.checked += result.checked
            border.unresolved += result.unresolved
            border.timed_out |= result.timed_out
            border.stopped_early |= result.stopped_early
            border.counterexamples += result.counterexamples
            border_failed_cells.extend(result.listed_cells(face=name,
                                                           normal=sign * np.eye(n_dims)[k]))
            worst_border = max(worst_border, result.worst_accepted)
            if result.n_failed:
                reasons.append(f'n.v > 0 possible on face {name} ({result.n_failed} cells, '
                               f'{result.counterexamples} with n.v > 0 at the centre)')
    n_border_failed = sum(face['cells_failed'] for face in faces.values())
    if border.unresolved:
        reasons.append(f'{border.unresolved} face cells left unchecked')
    border_failed_cells.sort(key=lambda cell: -cell['centre_value'])

    free = np.ones(n_dims)
    centres, half_widths = _grid(low_v, high_v, free, _INITIAL_CELLS)
    coef = _AffineCoefficients(np.zeros(net.n_hidden), net.C.T @ p_matrix, goal_v)
    interior = _cover(net, coef, centres, half_widths, free,
                      _CoverSettings(min_half_width, deadline, max_cells, strict=True),
                      skip_centre=goal_v, skip_radius=ball.ball_radius)
    if interior.n_failed:
        reasons.append(f'dL/dt < 0 not proven in {interior.n_failed} cells '
                       f'({interior.counterexamples} with dL/dt >= 0 at the centre)')
    if interior.unresolved:
        reasons.append(f'{interior.unresolved} interior cells left unchecked')
    timed_out = interior.timed_out or border.timed_out
    if timed_out:
        reasons.append(f'time budget of {time_budget:g} s ran out')
    elapsed = time.perf_counter() - start
    certified = not reasons
    if certified:
        statement = (
            f'certified: dL/dt < 0 on Ω outside a ball of radius {ball.ball_radius:.3g} '
            f'around x*, the ball is inside the region where the linearisation '
            f'P J + Jᵀ P < 0 dominates (contraction radius {ball.linearisation_radius:.3g}), '
            f'and n·v <= 0 on ∂Ω: every start in Ω converges to the equilibrium within '
            f'{ball.equilibrium_radius:.2g} of x* ({interior.checked} cells, '
            f'{border.checked} face cells, {elapsed:.2f} s)')
    else:
        statement = 'not certified: ' + '; '.join(reasons)
    return Certificate(
        certified=certified, statement=statement, n_dims=n_dims,
        hidden_neurons=net.n_hidden, decay_rate=ball.decay_rate,
        goal_velocity_norm=ball.goal_velocity_norm,
        hessian_bound=_finite_or_none(ball.hessian_bound),
        linearisation_radius=ball.linearisation_radius, ball_radius=ball.ball_radius,
        equilibrium_radius=_finite_or_none(ball.equilibrium_radius),
        cells_checked=interior.checked, cells_failed=interior.n_failed,
        counterexample_cells=interior.counterexamples, cells_unresolved=interior.unresolved,
        failing_cells=interior.listed_cells(),
        worst_interior_bound=_finite_or_none(interior.worst_accepted),
        border_cells_checked=border.checked, border_cells_failed=n_border_failed,
        border_cells_unresolved=border.unresolved,
        failing_border_cells=border_failed_cells[:_MAX_LISTED_CELLS],
        worst_border_bound=_finite_or_none(worst_border), faces=faces,
        min_cell_size=min_half_width, time_s=elapsed, time_budget_s=float(time_budget),
        timed_out=timed_out)


def _evaluate(velocity_fn: Callable[[NDArray[np.float64]], ArrayLike],
              x: NDArray[np.float64]) -> NDArray[np.float64]:
    """velocity_fn over x, shape (n, d), in chunks; checks the returned shape."""
    parts = []
    for start in range(0, len(x), 20_000):
        chunk = x[start:start + 20_000]
        v = np.asarray(velocity_fn(chunk), dtype=float)
        if v.shape != chunk.shape:
            raise ValueError(f'dense_check: velocity_fn returned shape {v.shape} for input '
                             f'shape {chunk.shape}')
        parts.append(v)
    return np.concatenate(parts) if parts else np.zeros_like(x)


def dense_check(velocity_fn: Callable[[NDArray[np.float64]], ArrayLike], P: ArrayLike,  # noqa: N803
                goal: ArrayLike, low: ArrayLike, high: ArrayLike, *, n_points: int = 100_000,
                seed: int = 0, exclusion_radius: float,
                n_border_points: int | None = None) -> dict[str, Any]:
    """Sample dL/dt < 0 in Omega and n . v <= 0 on its faces.

    Parameters
    ----------
    velocity_fn : callable
        ``v(x)``: array (n, d) -> array (n, d).
    P : array_like, shape (d, d)
    goal : array_like, shape (d,)
    low, high : array_like, shape (d,)
    n_points : int
        Uniform samples in Omega.
    seed : int
        Seed of ``numpy.random.default_rng``.
    exclusion_radius : float
        Samples closer than this to x* are not checked (dL/dt -> 0 there).
    n_border_points : int, optional
        Uniform samples on the boundary (face chosen by area); default ``n_points``.

    Returns
    -------
    dict
        ``passed``; ``lyapunov_violations`` (samples with dL/dt >= 0 outside the ball),
        ``worst_lyapunov_rate`` (max dL/dt there) and its point; ``border_violations``
        (n . v > 0), ``worst_border_normal_velocity`` and its point; counts and settings.
    """
    p_matrix = np.asarray(P, dtype=float)
    goal_v = np.asarray(goal, dtype=float).reshape(-1)
    low_v = np.asarray(low, dtype=float).reshape(-1)
    high_v = np.asarray(high, dtype=float).reshape(-1)
    n_dims = goal_v.size
    if p_matrix.shape != (n_dims, n_dims) or low_v.shape != goal_v.shape \
            or high_v.shape != goal_v.shape:
        raise ValueError(f'dense_check: inconsistent shapes P {p_matrix.shape}, goal '
                         f'{goal_v.shape}, low {low_v.shape}, high {high_v.shape}')
    if n_points < 1:
        raise ValueError(f'dense_check: n_points must be positive, got {n_points}')
    rng = np.random.default_rng(seed)
    x = rng.uniform(low_v, high_v, size=(n_points, n_dims))
    errors = x - goal_v
    rate = np.sum((errors @ p_matrix) * _evaluate(velocity_fn, x), axis=1)
    checked = np.linalg.norm(errors, axis=1) > exclusion_radius
    rate_checked = np.where(checked, rate, -np.inf)
    worst = int(np.argmax(rate_checked))

    n_border = n_points if n_border_points is None else int(n_border_points)
    extent = high_v - low_v
    areas = np.array([np.prod(np.delete(extent, k)) for k in range(n_dims)])
    axis = rng.choice(n_dims, size=n_border, p=areas / areas.sum())
    upper_side = rng.random(n_border) < 0.5
    border = rng.uniform(low_v, high_v, size=(n_border, n_dims))
    rows = np.arange(n_border)
    border[rows, axis] = np.where(upper_side, high_v[axis], low_v[axis])
    normal_velocity = np.where(upper_side, 1.0, -1.0) * _evaluate(velocity_fn, border)[rows, axis]
    worst_border = int(np.argmax(normal_velocity)) if n_border else -1

    lyapunov_violations = int(np.count_nonzero(rate_checked >= 0.0))
    border_violations = int(np.count_nonzero(normal_velocity > 0.0))
    return {
        'passed': lyapunov_violations == 0 and border_violations == 0,
        'seed': int(seed),
        'n_points': int(n_points),
        'exclusion_radius': float(exclusion_radius),
        'n_excluded': int(n_points - np.count_nonzero(checked)),
        'lyapunov_violations': lyapunov_violations,
        'worst_lyapunov_rate': _finite_or_none(float(rate_checked[worst])),
        'worst_lyapunov_point': [float(v) for v in x[worst]],
        'n_border_points': n_border,
        'border_violations': border_violations,
        'worst_border_normal_velocity': (float(normal_velocity[worst_border])
                                         if n_border else None),
        'worst_border_point': [float(v) for v in border[worst_border]] if n_border else [],
    }


def counterexample_points(certificate: Certificate | dict[str, Any]
                          ) -> tuple[NDArray[np.float64], NDArray[np.float64],
                                     NDArray[np.float64]]:
    """Centres of the listed failing cells, e.g. to add them as constraints and refit.

    Parameters
    ----------
    certificate : Certificate or its ``to_dict()``

    Returns
    -------
    interior : ndarray, shape (n_interior, n_dims)
        Where dL/dt < 0 was refuted or not proven.
    border : ndarray, shape (n_border, n_dims)
        Points on faces where n . v <= 0 was refuted or not proven.
    normals : ndarray, shape (n_border, n_dims)
        Outward unit normals of those faces.
    """
    content = certificate.to_dict() if isinstance(certificate, Certificate) else certificate
    n_dims = int(content['n_dims'])

    def centres(cells: list[dict[str, Any]]) -> NDArray[np.float64]:
        if not cells:
            return np.zeros((0, n_dims))
        return np.array([0.5 * (np.asarray(c['low']) + np.asarray(c['high'])) for c in cells])

    border_cells = content['failing_border_cells']
    normals = (np.array([c['normal'] for c in border_cells]) if border_cells
               else np.zeros((0, n_dims)))
    return centres(content['failing_cells']), centres(border_cells), normals
