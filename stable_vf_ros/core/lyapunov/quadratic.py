"""The fit of the quadratic candidate L_P to the data (Eq. 10/12), and the violation M."""

from __future__ import annotations

import time
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.linalg import expm
from scipy.optimize import minimize
from scipy.special import expit

from stable_vf_ros.core.lyapunov.candidates import LyapunovCandidate, QuadraticLyapunov

SMOOTHING_SCHEDULE = (0.1, 0.02, 0.004)
"""Temperatures of the softplus surrogate of the ramp, in units of the normalised product."""


def violation(lyapunov: LyapunovCandidate, x: ArrayLike, v: ArrayLike) -> float:
    """Mean ramp of grad L(x)^T v over the data: the paper's M (Eq. 10), in data units.

    Parameters
    ----------
    lyapunov : LyapunovCandidate
    x, v : array_like, shape (n_samples, n_dims)
    """
    products = np.einsum('ni,ni->n', lyapunov.gradient(x), np.asarray(v, dtype=float))
    return float(np.mean(np.maximum(products, 0.0)))


def _rotation(angles: NDArray[np.float64], n_dims: int) -> NDArray[np.float64]:
    """Orthogonal matrix exp(S) from the d(d-1)/2 entries of a skew-symmetric S."""
    if n_dims == 2:
        c, s = np.cos(angles[0]), np.sin(angles[0])
        return np.array([[c, -s], [s, c]])
    skew = np.zeros((n_dims, n_dims))
    skew[np.triu_indices(n_dims, 1)] = angles
    return expm(skew - skew.T)


def _metric(params: NDArray[np.float64], n_dims: int, alpha: float) -> NDArray[np.float64]:
    """P = Q diag(1, lambda_2..d) Q^T with lambda_i = alpha + (1 - alpha) sigmoid(s_i).

    The largest eigenvalue is pinned to 1: M is positively homogeneous in P, so without a fixed
    scale the minimiser would only shrink P towards alpha I without changing its shape.
    """
    n_angles = n_dims * (n_dims - 1) // 2
    rotation = _rotation(params[:n_angles], n_dims)
    squashed = alpha + (1.0 - alpha) * expit(params[n_angles:])
    eigenvalues = np.concatenate([[1.0], squashed])
    return (rotation * eigenvalues) @ rotation.T


def _surrogate_and_gradient(params: NDArray[np.float64], e: NDArray[np.float64],
                            w: NDArray[np.float64], alpha: float,
                            temperature: float) -> tuple[float, NDArray[np.float64]]:
    """Softplus-smoothed M and its gradient in the parameters of P.

    The data enter once, through dM/dP = mean(sigmoid(r / tau) e w^T); the parameter gradient
    contracts it with finite differences of the tiny map params -> P.
    """
    n_dims = e.shape[1]
    p_matrix = _metric(params, n_dims, alpha)
    products = np.einsum('ni,ij,nj->n', e, p_matrix, w)
    value = float(np.mean(temperature * np.logaddexp(0.0, products / temperature)))
    d_value_d_p = (expit(products / temperature)[:, None] * e).T @ w / e.shape[0]
    step = 1e-7
    gradient = np.empty_like(params)
    for k in range(params.size):
        shifted = params.copy()
        shifted[k] += step
        gradient[k] = np.sum(d_value_d_p * (_metric(shifted, n_dims, alpha) - p_matrix)) / step
    return value, gradient


def fit_quadratic_lyapunov(x: ArrayLike, v: ArrayLike, goal: ArrayLike, alpha: float = 0.1, *,
                           n_restarts: int = 3, seed: int = 0,
                           max_samples: int = 1000) -> tuple[QuadraticLyapunov, dict[str, Any]]:
    """Choose P minimising the violation M (Eq. 12), eigenvalues in [alpha, 1].

    A softplus surrogate of the ramp with decreasing temperature is minimised by L-BFGS from
    P = I and ``n_restarts`` random starts; the candidate with the smallest true M wins (P = I
    itself included, so the fit never does worse than the identity).

    Parameters
    ----------
    x, v : array_like, shape (n_samples, n_dims)
        Demonstrated positions and velocities.
    goal : array_like, shape (n_dims,)
    alpha : float
        Lower eigenvalue bound, 0 < alpha <= 1.
    n_restarts : int
        Random starts besides P = I.
    seed : int
        Seeds the restarts and the subsample.
    max_samples : int
        The fit uses at most this many samples (seeded subsample); M is reported on all.

    Returns
    -------
    lyapunov : QuadraticLyapunov
    info : dict
        ``violation_identity`` (M for P = I), ``violation_fitted`` (M for P), both in data
        units (length * speed), their dimensionless ``*_normalised`` versions, the
        ``eigenvalues`` of P and ``seconds``.
    """
    started = time.perf_counter()
    positions = np.asarray(x, dtype=float)
    velocities = np.asarray(v, dtype=float)
    target = np.asarray(goal, dtype=float)
    n_samples, n_dims = positions.shape
    if not 0 < alpha <= 1:
        raise ValueError(f'alpha must be in (0, 1], got {alpha}')
    rng = np.random.default_rng(seed)
    offsets = positions - target
    # Normalise both factors so the surrogate's temperature means the same at every scale.
    length = float(np.sqrt(np.mean(np.sum(offsets**2, axis=1)))) or 1.0
    speed = float(np.sqrt(np.mean(np.sum(velocities**2, axis=1)))) or 1.0
    unit = length * speed
    pick = (rng.choice(n_samples, max_samples, replace=False) if n_samples > max_samples
            else np.arange(n_samples))
    e_fit, v_fit = offsets[pick] / length, velocities[pick] / speed

    def true_violation(p_matrix: NDArray[np.float64], e: NDArray[np.float64],
                       w: NDArray[np.float64]) -> float:
        return float(np.mean(np.maximum(np.einsum('ni,ij,nj->n', e, p_matrix, w), 0.0)))

    n_angles = n_dims * (n_dims - 1) // 2
    n_params = n_angles + n_dims - 1
    identity = np.eye(n_dims)
    best_matrix, best_value = identity, true_violation(identity, e_fit, v_fit)
    if n_params > 0 and best_value > 0:
        starts = [np.concatenate([np.zeros(n_angles), np.full(n_dims - 1, 3.0)])]
        starts += [np.concatenate([rng.uniform(-np.pi, np.pi, n_angles),
                                   rng.normal(0.0, 1.5, n_dims - 1)])
                   for _ in range(n_restarts)]
        # Every start at the coarsest temperature; only the best one is refined further.
        coarse = [minimize(_surrogate_and_gradient, start, jac=True, method='L-BFGS-B',
                           args=(e_fit, v_fit, alpha, SMOOTHING_SCHEDULE[0]),
                           options={'maxiter': 100}) for start in starts]
        params = min(coarse, key=lambda result: result.fun).x
        for temperature in SMOOTHING_SCHEDULE[1:]:
            params = minimize(_surrogate_and_gradient, params, jac=True, method='L-BFGS-B',
                              args=(e_fit, v_fit, alpha, temperature),
                              options={'maxiter': 100}).x
        candidate = _metric(params, n_dims, alpha)
        value = true_violation(candidate, e_fit, v_fit)
        if value < best_value:
            best_matrix, best_value = candidate, value
    best_matrix = 0.5 * (best_matrix + best_matrix.T)
    lyapunov = QuadraticLyapunov(best_matrix, target)
    m_identity = violation(QuadraticLyapunov(identity, target), positions, velocities)
    m_fitted = violation(lyapunov, positions, velocities)
    info = {
        'violation_identity': m_identity,
        'violation_fitted': m_fitted,
        'violation_identity_normalised': m_identity / unit,
        'violation_fitted_normalised': m_fitted / unit,
        'eigenvalues': np.linalg.eigvalsh(best_matrix).tolist(),
        'alpha': alpha,
        'seconds': time.perf_counter() - started,
    }
    return lyapunov, info
