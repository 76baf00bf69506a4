"""Fit of the WSAQF candidate (Khansari-Zadeh & Billard, RAS 2014) to the demonstrations.

On ``u = (x - x*) / l`` (l: the largest distance from x* to a face of Omega) the parameters
are ``P0 = L0 L0^T + alpha I`` and ``P_k = L_k L_k^T + PSD_FLOOR I`` (so sym(P0) > 0 and
sym(P_k) >= 0 by construction: every parameter set is a valid candidate, see
:class:`~stable_vf_ros.core.lyapunov.candidates.WsaqfLyapunov`) and the centres mu_k; the
offsets are fixed (:data:`HINGE_OFFSET`). The
loss is CLF-DM's angle loss with a margin: with ``psi_i = cos(grad L(x_i), xdot_i)``,

    J = mean_i max(0, psi_i + margin)^2 + weight_decay |theta|^2,

zero when L decreases along every demonstrated velocity with a cosine below -margin (the
constrained read-out then only has to keep the demonstrations' directions). It is invariant
to the scale of L, so the decay term only keeps the parameters bounded. L-BFGS-B with the
analytic gradient from a few seeded starts; the start with the smallest J wins.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import minimize

from stable_vf_ros.core.lyapunov.candidates import QuadraticLyapunov, WsaqfLyapunov
from stable_vf_ros.core.lyapunov.quadratic import violation

PSD_FLOOR = 1e-6
"""Added to every L_k L_k^T: sym(P_k) stays positive semidefinite under round-off."""
ANGLE_MARGIN = 0.15
"""Cosine margin of the loss: L should fall clearly along the data, not just barely, since
the read-out must also meet its decay margin there (held-out DTWD on 26 LASA shapes x 3 seeds
for 0, 0.05, 0.15, 0.3: 1362, 1323, 1282, 1297 mm)."""
WEIGHT_DECAY = 1e-4
"""Weight of |theta|^2 in the loss."""
HINGE_OFFSET = 0.02
"""delta_k of every term (u units): the terms are off within about delta_k / |P_k mu_k| of
x*, where L is the quadratic u^T P0 u and the certificate's ball closes as for L_P."""
COARSE_ITERATIONS = 40
"""L-BFGS-B iterations of every start before the best one is refined."""


def _unpack(theta: NDArray[np.float64], d: int, n_components: int, alpha: float
            ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64],
                       NDArray[np.float64], NDArray[np.float64]]:
    """L0 (d, d), L_k (K, d, d), mu (K, d) and the matrices P0 (d, d), P_k (K, d, d)."""
    l0 = theta[:d * d].reshape(d, d)
    rest = theta[d * d:].reshape(n_components, d * d + d)
    lk = rest[:, :d * d].reshape(n_components, d, d)
    mu = rest[:, d * d:]
    p0 = l0 @ l0.T + alpha * np.eye(d)
    pk = np.einsum('kij,klj->kil', lk, lk) + PSD_FLOOR * np.eye(d)
    return l0, lk, mu, p0, pk


def _loss_and_gradient(theta: NDArray[np.float64], u: NDArray[np.float64],
                       direction: NDArray[np.float64], n_components: int, alpha: float
                       ) -> tuple[float, NDArray[np.float64]]:
    """J(theta) and dJ/dtheta for unit velocities ``direction`` at points u, shape (n, d)."""
    n, d = u.shape
    l0, lk, mu, p0, pk = _unpack(theta, d, n_components, alpha)
    w = [pk[k] @ mu[k] for k in range(n_components)]
    g = [2.0 * (u @ pk[k]) - w[k] for k in range(n_components)]
    # f = u^T P u - w . u - delta = u . (g - w) / 2 - delta
    positive = [np.maximum(0.5 * np.sum(u * (g[k] - w[k]), axis=1) - HINGE_OFFSET, 0.0)
                for k in range(n_components)]
    grad = 2.0 * u @ p0
    for k in range(n_components):
        grad += (3.0 * positive[k]**2)[:, None] * g[k]
    norm = np.maximum(np.sqrt(np.sum(grad * grad, axis=1)), 1e-12)
    along = np.sum(grad * direction, axis=1)
    excess = np.maximum(along / norm + ANGLE_MARGIN, 0.0)
    value = float(excess @ excess / n + WEIGHT_DECAY * theta @ theta)
    d_psi = 2.0 * excess / n
    r = (d_psi / norm)[:, None] * direction - (d_psi * along / norm**3)[:, None] * grad
    m0 = 2.0 * u.T @ r
    gradient = [((m0 + m0.T) @ l0).reshape(-1)]
    for k in range(n_components):
        c = 6.0 * positive[k] * np.sum(r * g[k], axis=1)
        r_hinge = (3.0 * positive[k]**2)[:, None] * r
        m = (u * c[:, None]).T @ u + 2.0 * r_hinge.T @ u
        dw = -(c @ u) - r_hinge.sum(axis=0)
        m += np.outer(dw, mu[k])
        gradient += [((m + m.T) @ lk[k]).reshape(-1), pk[k] @ dw]
    return value, np.concatenate(gradient) + 2.0 * WEIGHT_DECAY * theta


def fit_wsaqf_lyapunov(x: ArrayLike, v: ArrayLike, goal: ArrayLike, low: ArrayLike,
                       high: ArrayLike, *, n_components: int = 2, alpha: float = 0.1,
                       n_restarts: int = 2, seed: int = 0, max_samples: int = 500,
                       max_iterations: int = 200) -> tuple[WsaqfLyapunov, dict[str, Any]]:
    """Fit L = u^T P0 u + sum_k max(0, u^T P_k (u - mu_k) - delta)^3 to the demonstrations.

    Parameters
    ----------
    x : array_like, shape (n_samples, d)
        Demonstrated positions (stacked demonstrations).
    v : array_like, shape (n_samples, d)
        Their velocities.
    goal : array_like, shape (d,)
        x*.
    low, high : array_like, shape (d,)
        Omega; l is the largest distance from x* to one of its faces.
    n_components : int
        Asymmetric terms K (>= 1).
    alpha : float
        Floor of P0's eigenvalues (> 0), in units of the unit-scale start P0 ~ I.
    n_restarts : int
        Random starts besides the default one.
    seed : int
        Seeds the starts and the subsample.
    max_samples : int
        The fit uses at most this many samples (seeded subsample); M is reported on all.
    max_iterations : int
        L-BFGS-B iterations of the refinement of the best start.

    Returns
    -------
    lyapunov : WsaqfLyapunov
    info : dict
        ``violation_identity`` (M for L = |x - x*|^2 / 2) and ``violation_fitted`` (M for the
        fit, both in data units: length^2 / time for the quadratic, L-units / time here),
        ``violating_fraction_identity`` / ``violating_fraction_fitted`` (share of samples with
        grad L . xdot >= 0), the ``loss`` of every start and last of the refined one, ``scale`` l
        and ``seconds``.
    """
    started = time.perf_counter()
    positions = np.asarray(x, dtype=float)
    velocities = np.asarray(v, dtype=float)
    target = np.asarray(goal, dtype=float).reshape(-1)
    low_v, high_v = np.asarray(low, dtype=float), np.asarray(high, dtype=float)
    if n_components < 1:
        raise ValueError(f'n_components must be >= 1, got {n_components}')
    if not alpha > 0:
        raise ValueError(f'alpha must be positive, got {alpha}')
    d = positions.shape[1]
    scale = float(np.max(np.maximum(target - low_v, high_v - target)))
    rng = np.random.default_rng(seed)
    u_all = (positions - target) / scale
    speed = np.linalg.norm(velocities, axis=1)
    usable = np.flatnonzero((speed > 1e-9 * max(float(speed.max()), 1e-300))
                            & (np.linalg.norm(u_all, axis=1) > 1e-3))
    if usable.size > max_samples:
        usable = np.sort(rng.choice(usable, max_samples, replace=False))
    u = u_all[usable]
    direction = velocities[usable] / speed[usable, None]

    def start(spread: float) -> NDArray[np.float64]:
        l0 = np.sqrt(max(1.0 - alpha, 0.0)) * np.eye(d) + spread * rng.normal(0, 0.3, (d, d))
        parts = [l0.reshape(-1)]
        for _ in range(n_components):
            # a mirrored data point: the term starts active there, f = 2 u^T P_k u - delta
            centre = -u[rng.integers(u.shape[0])] if u.shape[0] else np.zeros(d)
            parts += [rng.normal(0.0, 0.5 + spread, d * d), centre]
        return np.concatenate(parts)

    arguments = (u, direction, n_components, alpha)
    losses: list[float] = []
    best_theta = start(0.0)
    if u.shape[0]:
        # Every start briefly; only the best one is run to convergence.
        coarse = [minimize(_loss_and_gradient, start(0.0 if attempt == 0 else 1.0), jac=True,
                           method='L-BFGS-B', args=arguments,
                           options={'maxiter': COARSE_ITERATIONS})
                  for attempt in range(n_restarts + 1)]
        losses = [float(result.fun) for result in coarse]
        best = coarse[int(np.argmin(losses))]
        refined = minimize(_loss_and_gradient, best.x, jac=True, method='L-BFGS-B',
                           args=arguments, options={'maxiter': max_iterations})
        best_theta = refined.x if refined.fun <= best.fun else best.x
        losses.append(float(min(refined.fun, best.fun)))
    _, _, mu, p0, pk = _unpack(best_theta, d, n_components, alpha)
    lyapunov = WsaqfLyapunov(0.5 * (p0 + p0.T), 0.5 * (pk + np.swapaxes(pk, 1, 2)), mu,
                             np.full(n_components, HINGE_OFFSET), target, scale)
    identity = QuadraticLyapunov(np.eye(d), target)

    def violating(candidate: WsaqfLyapunov | QuadraticLyapunov) -> float:
        products = np.sum(candidate.gradient(positions) * velocities, axis=1)
        return float(np.mean(products >= 0.0))

    info = {
        'violation_identity': violation(identity, positions, velocities),
        'violation_fitted': violation(lyapunov, positions, velocities),
        'violating_fraction_identity': violating(identity),
        'violating_fraction_fitted': violating(lyapunov),
        'loss': losses, 'scale': scale, 'n_components': int(n_components),
        'seconds': time.perf_counter() - started,
    }
    return lyapunov, info
