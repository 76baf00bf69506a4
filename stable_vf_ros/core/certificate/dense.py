"""The dense check: L-dot and n.v sampled on random points (the statistical companion)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from stable_vf_ros.core.certificate.result import finite_or_none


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
                n_border_points: int | None = None,
                gradient_fn: Callable[[NDArray[np.float64]], ArrayLike] | None = None
                ) -> dict[str, Any]:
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
    gradient_fn : callable, optional
        ``grad L(x)``: array (n, d) -> array (n, d) of a non-quadratic candidate; default
        ``P (x - x*)``.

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
    gradient = (errors @ p_matrix if gradient_fn is None
                else np.asarray(gradient_fn(x), dtype=float))
    rate = np.sum(gradient * _evaluate(velocity_fn, x), axis=1)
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
        'worst_lyapunov_rate': finite_or_none(float(rate_checked[worst])),
        'worst_lyapunov_point': [float(v) for v in x[worst]],
        'n_border_points': n_border,
        'border_violations': border_violations,
        'worst_border_normal_velocity': (float(normal_velocity[worst_border])
                                         if n_border else None),
        'worst_border_point': [float(v) for v in border[worst_border]] if n_border else [],
    }
