"""Closing the ball around x*: the linearisation dominates inside it (Hessian bound)."""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.special import expit

from stable_vf_ros.core.certificate.bounds import (
    ROUNDOFF_RELATIVE_SLACK,
    Network,
    curvature_interval,
    curvature_of,
    sigmoid_slope,
)


@dataclass(frozen=True)
class BallClosure:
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
        """True when the ball closure was proven."""
        return not self.reason


def hessian_bound(net: Network, goal: NDArray[np.float64], radius: float) -> float:
    """H with ``||D^2 v(x)[e, u]|| <= H ||e|| ||u||`` on ``||x - x*|| <= radius``.

    Hence ``||v(x) - v(x*) - J(x*) e|| <= H ||e||^2 / 2`` and ``||J(x) - J(x*)|| <= H ||e||``.
    The minimum of three bounds: per neuron ``sum_j ||C_j|| ||a_j||^2 m_j``; spectral
    ``||C|| ||A|| max_j m_j ||a_j||`` (``m_j = max |sigma''|`` over neuron j's pre-activation
    range on the ball); and ``||D^2 v(x*)||_F + radius K3`` with the third-derivative bound
    ``K3 = min(sum_j ||C_j|| ||a_j||^3, ||C|| ||A|| max_j ||a_j||^2) / 8``.
    """
    row_norms = np.linalg.norm(net.A, axis=1)
    z_goal = net.A @ goal + net.b
    lo, hi = curvature_interval(z_goal - row_norms * radius, z_goal + row_norms * radius)
    curvature = np.maximum(np.abs(lo), np.abs(hi))
    column_norms = np.linalg.norm(net.C, axis=0)
    c_norm, a_norm = np.linalg.norm(net.C, 2), np.linalg.norm(net.A, 2)
    per_neuron = float(np.sum(column_norms * row_norms**2 * curvature))
    spectral = float(c_norm * a_norm * np.max(curvature * row_norms))
    # Exact second derivative at x* plus a third-derivative remainder (|sigma'''| <= 1/8):
    # tight when the read-out weights are large and cancel (small regularisation).
    tensor = np.einsum('ij,j,jk,jl->ikl', net.C, curvature_of(expit(z_goal)), net.A, net.A)
    third = min(float(np.sum(column_norms * row_norms**3)),
                float(c_norm * a_norm * np.max(row_norms**2))) / 8.0
    taylor = float(np.linalg.norm(tensor)) + radius * third
    return (1.0 + ROUNDOFF_RELATIVE_SLACK) * min(per_neuron, spectral, taylor)


def largest_radius(condition: Callable[[float], bool], r_max: float) -> float:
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


def close_ball(net: Network, p_matrix: NDArray[np.float64], goal: NDArray[np.float64],
                r_max: float) -> BallClosure:
    """Ball around x* on which the linearisation at x* proves dL/dt < 0 and contraction.

    With ``e = x - x*``, ``beta >= ||P v(x*)||``, ``lambda = -lambda_max((P J + J^T P)/2)``
    and H from :func:`hessian_bound` on ``B(x*, r)``:
    ``dL/dt <= ||e|| (beta - lambda ||e|| + 1/2 ||P|| H ||e||^2)``, negative for
    ``rho_- < ||e|| < rho_+`` (roots of the quadratic); and
    ``P J(x) + J(x)^T P <= -2 (lambda - ||P|| H ||e||) I``, negative definite (v contracts
    in the P-metric) for ``||e|| < r_lin = lambda / (||P|| H)``.
    """
    z_goal = net.A @ goal + net.b
    sig = expit(z_goal)
    v_goal = net.C @ sig
    jac = (net.C * sigmoid_slope(sig)) @ net.A
    sym = 0.5 * (p_matrix @ jac + jac.T @ p_matrix)
    p_eigs = np.linalg.eigvalsh(p_matrix)
    p_max, p_min = float(p_eigs[-1]), float(p_eigs[0])
    decay = -float(np.linalg.eigvalsh(sym)[-1])
    decay -= ROUNDOFF_RELATIVE_SLACK * float(np.abs(p_matrix).sum() * np.abs(jac).sum())
    v_norm = float(np.linalg.norm(v_goal))
    v_error = ROUNDOFF_RELATIVE_SLACK * float(np.linalg.norm(np.abs(net.C) @ sig))
    beta = p_max * (v_norm + v_error)
    if decay <= 0.0:
        return BallClosure(decay, v_norm, math.nan, 0.0, 0.0, math.nan,
                            'P J + J^T P is not negative definite at x* '
                            f'(largest eigenvalue of its half {-decay:.3g})')

    def contracting(r: float) -> bool:
        return r * p_max * hessian_bound(net, goal, r) < decay

    def roots(hessian: float) -> tuple[float, float]:
        if hessian <= 0.0:
            return beta / decay, math.inf
        disc = decay**2 - 2.0 * p_max * hessian * beta
        if disc <= 0.0:
            return math.nan, math.nan
        root = math.sqrt(disc)
        return 2.0 * beta / (decay + root), (decay + root) / (p_max * hessian)

    def decreasing(r: float) -> bool:
        upper = roots(hessian_bound(net, goal, r))[1]
        return not math.isnan(upper) and r < upper

    r_lin = 0.99 * largest_radius(contracting, r_max)
    r_ball = max(0.99 * largest_radius(decreasing, r_max), r_lin)
    hessian = hessian_bound(net, goal, r_ball)
    rho_minus, _ = roots(hessian)
    reason = ''
    if math.isnan(rho_minus):
        reason = (f'v(x*) = {v_norm:.3g} is too large for the linearisation at x* '
                  f'(decay rate {decay:.3g}, Hessian bound {hessian:.3g})')
    elif rho_minus >= r_lin * math.sqrt(p_min / p_max):
        reason = (f'the offset of the equilibrium allowed by v(x*) = {v_norm:.3g} '
                  f'({rho_minus:.3g}) does not fit inside the contraction ball ({r_lin:.3g})')
    return BallClosure(decay, v_norm, hessian, r_lin, r_ball, rho_minus, reason)


def _constant(value: float, _radius: float) -> float:
    return value


def close_ball_general(net: Network, p_matrix: NDArray[np.float64], goal: NDArray[np.float64],
                       third_derivative: float | Callable[[float], float],
                       r_max: float) -> BallClosure:
    """:func:`close_ball` for a candidate with Hessian P at x* and ``sup ||D^3 L|| <= K3``.

    ``third_derivative`` is K3, or a function r -> K3(r) valid for ``|e| <= r`` (a candidate
    whose third derivative grows away from x*, such as the WSAQF one): the radius found by
    bisection is one where the condition below held with K3(r), and the proof uses that K3.

    ``grad L(x) = P e + r(x)`` with ``|r| <= K3 |e|^2 / 2`` (grad L(x*) = 0), and
    ``v = v(x*) + J e + q``, ``|q| <= H |e|^2 / 2``; so on ``|e| <= r``
    ``dL/dt <= |e| beta' + |e|^2 (-lambda + c2 |e| + c3 |e|^2)`` with
    ``beta' = beta + K3 |v(x*)| r / 2``, ``c2 = ||P|| H / 2 + K3 ||J|| / 2`` and
    ``c3 = K3 H / 4``. On the largest r with ``-lambda + c2 r + c3 r^2 <= -lambda / 2``:
    dL/dt < 0 for ``rho_- = 2 beta' / lambda < |e| <= r``. The contraction radius (P-metric,
    needs only P and v) is that of :func:`close_ball`. With K3 = 0 this is a (slightly more
    conservative) version of :func:`close_ball`.
    """
    base = close_ball(net, p_matrix, goal, r_max)
    if base.decay_rate <= 0.0:
        return base
    sig = expit(net.A @ goal + net.b)
    v_goal = net.C @ sig
    jac = (net.C * sigmoid_slope(sig)) @ net.A
    p_eigs = np.linalg.eigvalsh(p_matrix)
    p_max, p_min = float(p_eigs[-1]), float(p_eigs[0])
    decay = base.decay_rate
    v_norm = float(np.linalg.norm(v_goal))
    v_bound = v_norm + ROUNDOFF_RELATIVE_SLACK * float(np.linalg.norm(np.abs(net.C) @ sig))
    k3_of: Callable[[float], float] = (
        third_derivative if callable(third_derivative)
        else functools.partial(_constant, float(third_derivative)))

    def k3_on(r: float) -> float:
        return float(k3_of(r)) * (1.0 + 1e-9)

    j_norm = float(np.linalg.norm(jac, 2)) * (1.0 + 1e-9)

    def dominated(r: float) -> bool:
        h = hessian_bound(net, goal, r)
        k3 = k3_on(r)
        c2 = 0.5 * p_max * h + 0.5 * k3 * j_norm
        c3 = 0.25 * k3 * h
        return -decay + c2 * r + c3 * r * r <= -0.5 * decay

    # The bisection's radius satisfied the condition (or is 0): its K3 holds on the smaller
    # ball of radius r_ball, where the condition holds a fortiori (non-negative coefficients).
    r_found = largest_radius(dominated, r_max)
    k3 = k3_on(r_found)
    r_ball = 0.99 * r_found
    beta = p_max * v_bound + 0.5 * k3 * v_bound * r_ball
    rho_minus = 2.0 * beta / decay * (1.0 + 1e-9)
    r_lin = base.linearisation_radius
    reason = ''
    if r_ball <= 0.0:
        reason = 'ball closure failed (no radius on which the linearisation dominates)'
    elif rho_minus >= min(r_ball, r_lin * math.sqrt(p_min / p_max)):
        reason = (f'the offset of the equilibrium allowed by v(x*) = {v_norm:.3g} '
                  f'({rho_minus:.3g}) does not fit inside the contraction ball ({r_lin:.3g})')
    return BallClosure(decay, v_norm, hessian_bound(net, goal, r_ball), r_lin, r_ball,
                       rho_minus, reason)
