"""Measures of a learned field: S/N_s from random starts, final distance, training error E_tr.

Convergence (S/N_s): N_s starts drawn uniformly in Omega are integrated with RK4 (a per-start
step, see :func:`convergence_from_random_starts`); a start counts
as converged when its final distance to x* is below 1 % of Omega's diagonal (the paper's fixed
delta = 1 dm is meaningless once data are in other units) and its trajectory never left Omega.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from stable_vf_ros.core.integrate import VelocityFunction, step
from stable_vf_ros.core.tube import pairwise_distances
from stable_vf_ros.core.workspace import Workspace

CONVERGENCE_FRACTION = 0.01
"""A start has converged when it ends within this fraction of Omega's diagonal from x*."""

BORDER_TOLERANCE_FRACTION = 1e-6
"""Slack (fraction of the diagonal) before a point counts as having left Omega."""


STEP_FRACTION = 0.05
"""Each RK4 step moves a point by at most this fraction of its distance to x* (see below)."""

BORDER_STEP_FRACTION = 0.5
"""...and by at most this fraction of its distance to the border (a coarse step could leave
Omega where the continuous flow does not)."""

EXIT_RETRIES = 10
"""Halvings of a step that would leave Omega before the start counts as having left."""

HORIZON_CROSSINGS = 20.0
"""Time horizon, in times needed to cross Omega's diagonal at the field's median speed."""


def _speed_scale(velocity: VelocityFunction, workspace: Workspace,
                 rng: np.random.Generator, n_probe: int = 500) -> float:
    """Median speed of the field over uniform probe points of Omega."""
    probe = workspace.sample_interior(rng, n_probe)
    speed = float(np.median(np.linalg.norm(velocity(probe), axis=1)))
    if not speed > 0:
        raise ValueError('the field is zero on most of Omega: no time scale to integrate')
    return speed


def convergence_from_random_starts(velocity: VelocityFunction, goal: ArrayLike,
                                   workspace: Workspace, *, n_starts: int = 100, seed: int = 0,
                                   horizon: float | None = None, max_steps: int = 2000,
                                   check_every: int = 5,
                                   settle_fraction: float = 1.0) -> dict[str, Any]:
    """Integrate from uniform random starts in Omega and count the converged ones (S/N_s).

    Each start is integrated by RK4 with its own step ``dt = min(STEP_FRACTION *
    |x - x*|, BORDER_STEP_FRACTION * max(b, r)) / |v(x)|``, capped at
    ``horizon / 100`` (r: the convergence radius, b: distance to the border; a step that
    would leave Omega is halved up to ``EXIT_RETRIES`` times), i.e. a fixed
    fraction of the remaining distance per step: accurate near x* and near the border, fast
    where the field is fast, and a stagnant region is still integrated in time (the cap), so
    it counts as not converged once the start's clock reaches the horizon. Integration ends
    when every start is inside the ball at once, every clock has reached the horizon, or after
    ``max_steps``.

    Parameters
    ----------
    velocity : callable
        Field, batched over (n, n_dims).
    goal : array_like, shape (n_dims,)
    workspace : Workspace
    n_starts : int
        N_s.
    seed : int
        Seeds the starts and the speed probe.
    horizon : float, optional
        Seconds per start; default ``HORIZON_CROSSINGS`` diagonal crossings at the median
        speed of the field over Omega.
    max_steps : int
        Cap on steps.
    check_every : int
        Steps between the early-stop checks.
    settle_fraction : float
        Stop early only once every start is within this fraction of the convergence radius;
        values < 1 keep integrating so the final distances measure the attractor (dist).

    Returns
    -------
    dict
        ``n_starts``, ``n_converged``, ``success_ratio`` (S/N_s), ``n_left_workspace``,
        ``final_distance_mean`` / ``_max`` (data units), ``final_distance_converged_mean``
        (the paper's dist: mean over converged starts), ``convergence_radius``,
        ``horizon`` (seconds), ``steps``, ``max_time`` (largest clock reached), ``seed``.
    """
    target = np.asarray(goal, dtype=float)
    rng = np.random.default_rng(seed)
    points = workspace.sample_interior(rng, n_starts)
    if horizon is None:
        horizon = HORIZON_CROSSINGS * workspace.diagonal / _speed_scale(velocity, workspace, rng)
    radius = CONVERGENCE_FRACTION * workspace.diagonal
    slack = BORDER_TOLERANCE_FRACTION * workspace.diagonal
    left = np.zeros(n_starts, dtype=bool)
    clock = np.zeros(n_starts)
    steps = 0
    while steps < max_steps:
        distance = np.linalg.norm(points - target, axis=1)
        settled = np.all(distance < settle_fraction * radius)
        if steps % check_every == 0 and (settled or np.all(clock >= horizon)):
            break
        slope = velocity(points)
        speed = np.linalg.norm(slope, axis=1)
        border = np.min(np.minimum(points - workspace.low, workspace.high - points), axis=1)
        # Proportional to the distance even inside the ball: dt ~ STEP_FRACTION / |J| there.
        reach = np.minimum(STEP_FRACTION * np.maximum(distance, 1e-6 * radius),
                           BORDER_STEP_FRACTION * np.maximum(border, radius))
        with np.errstate(divide='ignore', invalid='ignore'):
            dt = reach / speed
        dt = np.minimum(np.nan_to_num(dt, nan=0.0, posinf=np.inf), horizon / 100.0)
        dt = np.minimum(dt, np.maximum(horizon - clock, 0.0))
        candidate = step(velocity, points, dt[:, None], slope=slope)
        # A step that leaves Omega is retried with halved steps: only a start that still
        # leaves with a step 2^-EXIT_RETRIES as long counts as having left.
        outside = np.flatnonzero(~workspace.contains(candidate, tolerance=slack) & ~left)
        for _ in range(EXIT_RETRIES):
            if outside.size == 0:
                break
            dt[outside] *= 0.5
            candidate[outside] = step(velocity, points[outside], dt[outside, None],
                                      slope=slope[outside])
            outside = outside[~workspace.contains(candidate[outside], tolerance=slack)]
        points = candidate
        clock += dt
        steps += 1
        left[outside] = True
        if not np.all(np.isfinite(points)):
            break
    distances = np.linalg.norm(points - target, axis=1)
    distances[~np.isfinite(distances)] = np.inf
    converged = (distances < radius) & ~left
    return {
        'n_starts': int(n_starts),
        'n_converged': int(np.count_nonzero(converged)),
        'success_ratio': float(np.count_nonzero(converged) / n_starts),
        'n_left_workspace': int(np.count_nonzero(left)),
        'final_distance_mean': float(np.mean(distances)),
        'final_distance_max': float(np.max(distances)),
        'final_distance_converged_mean': (float(np.mean(distances[converged]))
                                          if np.any(converged) else float('nan')),
        'convergence_radius': float(radius),
        'horizon': float(horizon),
        'steps': int(steps),
        'max_time': float(np.max(clock)),
        'seed': int(seed),
    }


def training_error(velocity: VelocityFunction, x: ArrayLike, v: ArrayLike) -> dict[str, float]:
    """Training error E_tr of a field on its data.

    Parameters
    ----------
    velocity : callable
    x, v : array_like, shape (n_samples, n_dims)

    Returns
    -------
    dict
        ``rmse``: sqrt(mean ||v_hat - v||^2) in data units per second; ``relative``
        (E_tr): the same divided by sqrt(mean ||v||^2), dimensionless.
    """
    targets = np.asarray(v, dtype=float)
    residual: NDArray[np.float64] = velocity(np.asarray(x, dtype=float)) - targets
    rmse = float(np.sqrt(np.mean(np.sum(residual**2, axis=1))))
    speed = float(np.sqrt(np.mean(np.sum(targets**2, axis=1))))
    return {'rmse': rmse, 'relative': rmse / speed if speed > 0 else float('inf')}


# --- trajectory fidelity ------------------------------------------------------------------


def _anti_diagonals(cost: NDArray[np.float64], combine: str) -> float:
    """Dynamic programme over the cost matrix, one anti-diagonal (i + j = k) at a time.

    ``combine='sum'``: D[i, j] = c[i, j] + min(D[i-1, j], D[i, j-1], D[i-1, j-1]) (DTW);
    ``combine='max'``: D[i, j] = max(c[i, j], min(...)) (discrete Frechet).
    """
    n, m = cost.shape
    table = np.full((n + 1, m + 1), np.inf)
    table[0, 0] = 0.0
    for k in range(2, n + m + 1):  # 1-based i + j = k
        i = np.arange(max(1, k - m), min(n, k - 1) + 1)
        j = k - i
        best = np.minimum(np.minimum(table[i - 1, j], table[i, j - 1]), table[i - 1, j - 1])
        local = cost[i - 1, j - 1]
        table[i, j] = local + best if combine == 'sum' else np.maximum(local, best)
    return float(table[n, m])


def dtw_distance(a: ArrayLike, b: ArrayLike) -> float:
    """Dynamic time warping distance: summed Euclidean step costs, no window, unweighted.

    Parameters
    ----------
    a : array_like, shape (n, d)
    b : array_like, shape (m, d)
    """
    first, second = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return _anti_diagonals(pairwise_distances(first, second), 'sum')


def frechet_distance(a: ArrayLike, b: ArrayLike) -> float:
    """Discrete Frechet distance of two polylines (Eiter & Mannila 1994)."""
    first, second = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return _anti_diagonals(pairwise_distances(first, second), 'max')


def orientation_fidelity(reproduction: ArrayLike, demonstration: ArrayLike,
                         n_points: int = 100) -> dict[str, float]:
    """DTW and Frechet distance of two orientation profiles in angle (degrees).

    The cost of pairing two samples is their geodesic angle ``2 acos |<q_a, q_b>|`` (q and -q
    alike). Both profiles are first taken at ``n_points`` indices evenly spaced in time, so the
    figures do not depend on the sampling rates.

    Parameters
    ----------
    reproduction, demonstration : array_like, shape (n, 4) and (m, 4)
        Unit quaternions ``(x, y, z, w)`` in time order.
    n_points : int
        Samples kept of each profile.

    Returns
    -------
    dict
        ``dtw_per_point_deg`` (the DTW sum over the warping path divided by ``n_points``: a
        mean angle) and ``frechet_deg`` (the largest angle of the best monotone pairing: the
        reproduction stays within it of the demonstrated profile).
    """
    first, second = (np.asarray(q, dtype=float) for q in (reproduction, demonstration))
    picked = [q[np.round(np.linspace(0, len(q) - 1, n_points)).astype(int)]
              for q in (first, second)]
    picked = [q / np.linalg.norm(q, axis=1, keepdims=True) for q in picked]
    cost = np.degrees(2.0 * np.arccos(np.clip(np.abs(picked[0] @ picked[1].T), 0.0, 1.0)))
    return {'dtw_per_point_deg': _anti_diagonals(cost, 'sum') / n_points,
            'frechet_deg': _anti_diagonals(cost, 'max')}


def resample_path(path: ArrayLike, n_points: int = 100) -> NDArray[np.float64]:
    """``n_points`` points evenly spaced in arc length along a polyline, shape (n_points, d)."""
    points = np.asarray(path, dtype=float)
    lengths = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(points, axis=0),
                                                              axis=1))])
    if lengths[-1] <= 0.0:
        return np.repeat(points[:1], n_points, axis=0)
    targets = np.linspace(0.0, lengths[-1], n_points)
    return np.stack([np.interp(targets, lengths, points[:, k])
                     for k in range(points.shape[1])], axis=1)


def euler_reproduction(velocity: VelocityFunction, starts: ArrayLike, *, dt: float = 0.01,
                       max_steps: int = 3000, still_speed: float = 0.1,
                       still_steps: int = 4) -> NDArray[np.float64]:
    """Explicit Euler from all starts together (the LPV-DS DTWD protocol).

    Stops once every velocity component of every start has stayed below ``still_speed`` for
    ``still_steps`` consecutive steps, or after ``max_steps``.

    Returns
    -------
    ndarray, shape (n_starts, n_steps + 1, d)
    """
    x = np.array(starts, dtype=float)
    path = [x.copy()]
    still = 0
    for _ in range(max_steps):
        v = np.asarray(velocity(x), dtype=float)
        still = still + 1 if np.all(np.abs(v) < still_speed) else 0
        if still >= still_steps:
            break
        x = x + dt * v
        path.append(x.copy())
    return np.stack(path, axis=1)


def fidelity(reproduction: ArrayLike, demonstration: ArrayLike) -> dict[str, float]:
    """How well a reproduction follows a demonstration (both polylines in user units).

    Returns
    -------
    dict
        ``dtwd`` (DTW, summed), ``max_deviation`` (largest distance of a demonstration sample
        from the reproduction), ``frechet_100`` and ``dtw_100_per_point`` (discrete Frechet
        and DTW / 100 on both paths resampled to 100 points evenly spaced in arc length).
    """
    path, demo = np.asarray(reproduction, dtype=float), np.asarray(demonstration, dtype=float)
    cost = pairwise_distances(path, demo)  # one matrix for the DTW and the deviation
    path_100, demo_100 = resample_path(path), resample_path(demo)
    return {'dtwd': _anti_diagonals(cost, 'sum'), 'max_deviation': float(cost.min(axis=0).max()),
            'frechet_100': frechet_distance(path_100, demo_100),
            'dtw_100_per_point': dtw_distance(path_100, demo_100) / 100.0}
