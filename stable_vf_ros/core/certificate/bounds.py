"""Sound bounds of the network and its derivatives over boxes (interval, mean-value, Taylor)."""

from __future__ import annotations

import functools
import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.special import expit

SIGMOID_SECOND_DERIVATIVE_MAX = 1.0 / (6.0 * math.sqrt(3.0))
"""max |sigmoid''|, attained at z = -/+ ln(2 + sqrt(3))."""
SIGMOID_SECOND_DERIVATIVE_ARGMAX = math.log(2.0 + math.sqrt(3.0))
ROUNDOFF_RELATIVE_SLACK = 1e-12
"""Relative slack added to every floating-point bound (sums of R + d terms err by ~1e-14)."""
CHUNK = 1024  # boxes per vectorised batch; (1024, R) arrays stay in cache


@dataclass(frozen=True)
class Network:
    """The field ``v(x) = C sigmoid(A x + b)`` in original units."""

    A: NDArray[np.float64]
    b: NDArray[np.float64]
    C: NDArray[np.float64]

    @property
    def n_dims(self) -> int:
        """Input dimension d."""
        return int(self.A.shape[1])

    @property
    def n_hidden(self) -> int:
        """Hidden neurons R."""
        return int(self.A.shape[0])


@dataclass(frozen=True)
class AffineCoefficients:
    """Scalar function ``f(x) = sum_j w_j(x) sigmoid(z_j(x))`` with ``w(x) = w0 + W (x - x0)``.

    ``dL/dt`` is ``w0 = 0, W = C^T P, x0 = x*``; a border face's ``n . v = s v_k`` is
    ``w0 = s C[k], W = 0``.
    """

    w0: NDArray[np.float64]  # shape (R,)
    W: NDArray[np.float64]
    origin: NDArray[np.float64]  # shape (d,)


@dataclass(frozen=True)
class BoxBounds:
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


def sigmoid_slope(s: NDArray[np.float64]) -> NDArray[np.float64]:
    """sigmoid'(z) from s = sigmoid(z)."""
    return s * (1.0 - s)


def slope_interval(lo: NDArray[np.float64], hi: NDArray[np.float64],
                    sig_lo: NDArray[np.float64], sig_hi: NDArray[np.float64]
                    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Range of sigmoid' over [lo, hi] (given sigmoid at both ends).

    sigmoid' is unimodal with its peak 1/4 at 0: the maximum is 1/4 if 0 is inside, else the
    larger end value; the minimum is the smaller end value.
    """
    at_lo, at_hi = sigmoid_slope(sig_lo), sigmoid_slope(sig_hi)
    peak = np.where((lo <= 0.0) & (hi >= 0.0), 0.25, np.maximum(at_lo, at_hi))
    return np.minimum(at_lo, at_hi), peak


def curvature_of(s: NDArray[np.float64]) -> NDArray[np.float64]:
    """Return sigmoid'' from sigmoid values s."""
    return s * (1.0 - s) * (1.0 - 2.0 * s)


def curvature_interval(lo: NDArray[np.float64], hi: NDArray[np.float64],
                        sig_lo: NDArray[np.float64] | None = None,
                        sig_hi: NDArray[np.float64] | None = None
                        ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Range of sigmoid'' over [lo, hi].

    sigmoid'' increases up to -z1, decreases on [-z1, z1] and increases after z1
    (z1 = ln(2 + sqrt 3)), so the extremes are at the ends or at -z1 (max) / z1 (min).
    """
    at_lo = curvature_of(expit(lo) if sig_lo is None else sig_lo)
    at_hi = curvature_of(expit(hi) if sig_hi is None else sig_hi)
    z1 = SIGMOID_SECOND_DERIVATIVE_ARGMAX
    top = np.where((lo <= -z1) & (hi >= -z1), SIGMOID_SECOND_DERIVATIVE_MAX,
                   np.maximum(at_lo, at_hi))
    bottom = np.where((lo <= z1) & (hi >= z1), -SIGMOID_SECOND_DERIVATIVE_MAX,
                      np.minimum(at_lo, at_hi))
    return bottom, top


def interval_product(a_lo: NDArray[np.float64], a_hi: NDArray[np.float64],
                      b_lo: NDArray[np.float64], b_hi: NDArray[np.float64]
                      ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Range of a * b for a in [a_lo, a_hi], b in [b_lo, b_hi] (elementwise)."""
    p1, p2, p3, p4 = a_lo * b_lo, a_lo * b_hi, a_hi * b_lo, a_hi * b_hi
    return (np.minimum(np.minimum(p1, p2), np.minimum(p3, p4)),
            np.maximum(np.maximum(p1, p2), np.maximum(p3, p4)))


def product_with_nonnegative(a_lo: NDArray[np.float64], a_hi: NDArray[np.float64],
                              b_lo: NDArray[np.float64], b_hi: NDArray[np.float64]
                              ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Range of a * b when 0 <= b_lo <= b_hi: each end of a meets its best end of b."""
    return (np.minimum(a_lo * b_lo, a_lo * b_hi), np.maximum(a_hi * b_lo, a_hi * b_hi))


def box_bounds(net: Network, coef: AffineCoefficients, centres: NDArray[np.float64],
                half_widths: NDArray[np.float64]) -> BoxBounds:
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
    net : Network
    coef : AffineCoefficients
    centres : ndarray, shape (n_boxes, n_dims)
    half_widths : ndarray, shape (n_boxes, n_dims)
        Zero along a fixed coordinate (faces).

    Returns
    -------
    BoxBounds
    """
    a, w_matrix = net.A, coef.W
    first = _first_order_terms(net, coef, centres, half_widths)
    z_radius, sig_c, slope_hi, w_radius = first.z_radius, first.sig_c, first.slope_hi, \
        first.w_radius
    slope_lo, w_lo, w_hi, w_centre = first.slope_lo, first.w_lo, first.w_hi, first.w_centre
    slope_c = sigmoid_slope(sig_c)
    curv_lo, curv_hi = curvature_interval(first.z_lo, first.z_hi, first.sig_lo, first.sig_hi)
    centre_value = first.centre_value

    grad_centre = sig_c @ w_matrix + (w_centre * slope_c) @ a
    n_dims, n_hidden = net.n_dims, net.n_hidden
    mixed = w_matrix[:, :, None] * a[:, None, :]
    mixed = (mixed + mixed.transpose(0, 2, 1)).reshape(n_hidden, n_dims * n_dims)
    outer = (a[:, :, None] * a[:, None, :]).reshape(n_hidden, n_dims * n_dims)
    wc_lo, wc_hi = interval_product(w_lo, w_hi, curv_lo, curv_hi)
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
    hess_centre = (slope_c @ mixed + (w_centre * curvature_of(sig_c)) @ outer).reshape(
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

    magnitude = first.magnitude + linear + quadratic + quadratic_centre + cubic
    return BoxBounds(centre_value=centre_value, interval=first.interval,
                     mean_value=first.mean_value, taylor=taylor, taylor3=taylor3,
                     slack=ROUNDOFF_RELATIVE_SLACK * magnitude)


@dataclass(frozen=True)
class _FirstOrder:
    """Enclosures over boxes shared by every bound, and the interval and mean-value bounds."""

    z_lo: NDArray[np.float64]
    z_hi: NDArray[np.float64]
    z_radius: NDArray[np.float64]
    sig_c: NDArray[np.float64]
    sig_lo: NDArray[np.float64]
    sig_hi: NDArray[np.float64]
    slope_lo: NDArray[np.float64]
    slope_hi: NDArray[np.float64]
    w_centre: NDArray[np.float64]
    w_radius: NDArray[np.float64]
    w_lo: NDArray[np.float64]
    w_hi: NDArray[np.float64]
    centre_value: NDArray[np.float64]
    interval: NDArray[np.float64]
    mean_value: NDArray[np.float64]
    magnitude: NDArray[np.float64]
    """Magnitude of the terms above, for the round-off slack."""


def _first_order_terms(net: Network, coef: AffineCoefficients, centres: NDArray[np.float64],
                       half_widths: NDArray[np.float64]) -> _FirstOrder:
    """Pre-activation, sigma, sigma' and w enclosures; the interval and mean-value bounds."""
    a, abs_a = net.A, np.abs(net.A)
    w_matrix, abs_w = coef.W, np.abs(coef.W)
    z_centre = centres @ a.T + net.b
    z_radius = half_widths @ abs_a.T
    z_lo, z_hi = z_centre - z_radius, z_centre + z_radius
    sig_c, sig_lo, sig_hi = expit(z_centre), expit(z_lo), expit(z_hi)
    slope_lo, slope_hi = slope_interval(z_lo, z_hi, sig_lo, sig_hi)
    w_centre = coef.w0 + (centres - coef.origin) @ w_matrix.T
    w_radius = half_widths @ abs_w.T
    w_lo, w_hi = w_centre - w_radius, w_centre + w_radius
    centre_value = np.sum(w_centre * sig_c, axis=1)
    interval = np.sum(product_with_nonnegative(w_lo, w_hi, sig_lo, sig_hi)[1], axis=1)
    # Gradient enclosure over the box (mid-radius form of each sum).
    ws_lo, ws_hi = product_with_nonnegative(w_lo, w_hi, slope_lo, slope_hi)
    grad_mid = 0.5 * (sig_lo + sig_hi) @ w_matrix + 0.5 * (ws_lo + ws_hi) @ a
    grad_rad = 0.5 * (sig_hi - sig_lo) @ abs_w + 0.5 * (ws_hi - ws_lo) @ abs_a
    spread = np.sum((np.abs(grad_mid) + grad_rad) * half_widths, axis=1)
    # Round-off: of the sums themselves, and of z = A x + b (its error, ~1e-16 of
    # |A| |x| + |b|, moves sigma by at most sigma'_max times that).
    z_magnitude = np.abs(centres) @ abs_a.T + np.abs(net.b) + z_radius
    w_abs_sum = np.abs(w_lo) + np.abs(w_hi)
    magnitude = (np.sum(np.abs(w_centre) * sig_c, axis=1) + np.sum(w_abs_sum, axis=1)
                 + np.sum(w_abs_sum * slope_hi * z_magnitude, axis=1) + spread)
    return _FirstOrder(z_lo=z_lo, z_hi=z_hi, z_radius=z_radius, sig_c=sig_c, sig_lo=sig_lo,
                       sig_hi=sig_hi, slope_lo=slope_lo, slope_hi=slope_hi, w_centre=w_centre,
                       w_radius=w_radius, w_lo=w_lo, w_hi=w_hi, centre_value=centre_value,
                       interval=interval, mean_value=centre_value + spread,
                       magnitude=magnitude)


def first_order_bounds(net: Network, coef: AffineCoefficients, centres: NDArray[np.float64],
                       half_widths: NDArray[np.float64]
                       ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Return the interval and mean-value bounds of :func:`box_bounds` alone: O(R d) a box.

    The same expressions as there; the round-off slack covers the terms these two bounds
    and the centre value involve (the Taylor terms only enter :func:`box_bounds`'s slack).

    Returns
    -------
    upper, centre_value : ndarray, shape (n_boxes,) each
    """
    first = _first_order_terms(net, coef, centres, half_widths)
    return (np.minimum(first.interval, first.mean_value)
            + ROUNDOFF_RELATIVE_SLACK * first.magnitude, first.centre_value)


BoxBound = Callable[[NDArray[np.float64], NDArray[np.float64]],
                    tuple[NDArray[np.float64], NDArray[np.float64]]]
"""(centres, half_widths) of boxes -> (upper bound, centre value), each shape (n_boxes,)."""


def in_chunks(bound: BoxBound, centres: NDArray[np.float64], half_widths: NDArray[np.float64],
              deadline: float) -> tuple[NDArray[np.float64], NDArray[np.float64]] | None:
    """Apply ``bound`` to the boxes :data:`CHUNK` at a time; None once ``deadline`` passed."""
    upper = np.empty(len(centres))
    centre_value = np.empty(len(centres))
    for start in range(0, len(centres), CHUNK):
        if time.perf_counter() > deadline:
            return None
        part = slice(start, start + CHUNK)
        upper[part], centre_value[part] = bound(centres[part], half_widths[part])
    return upper, centre_value


def two_pass_bounds(net: Network, coef: AffineCoefficients, centres: NDArray[np.float64],
                    half_widths: NDArray[np.float64]
                    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Upper bound and centre value of the boxes, shape (n_boxes,) each.

    The cheap :func:`first_order_bounds` go first; only the boxes they do not prove (upper
    >= 0) get the second- and third-order bounds of :func:`box_bounds` (the O(R d^2) part):
    on a 4-D field half of the cells are decided by the first pass. The minimum of sound
    bounds is sound.
    """
    first, values = first_order_bounds(net, coef, centres, half_widths)
    open_boxes = np.flatnonzero(first >= 0.0)
    if open_boxes.size:
        bounds = box_bounds(net, coef, centres[open_boxes], half_widths[open_boxes])
        first[open_boxes] = np.minimum(first[open_boxes], bounds.upper)
    return first, values


def chunked_bounds(net: Network, coef: AffineCoefficients, centres: NDArray[np.float64],
                   half_widths: NDArray[np.float64], deadline: float
                   ) -> tuple[NDArray[np.float64], NDArray[np.float64]] | None:
    """:func:`two_pass_bounds` in chunks; None once the deadline passed."""
    return in_chunks(functools.partial(two_pass_bounds, net, coef), centres, half_widths,
                     deadline)
