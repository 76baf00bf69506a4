"""Fit of the neural candidate (Neumann, Lemme & Steil, IROS 2013) by one small LP.

On u = (x - x*) / l (l: the largest distance from x* to a face of Omega, so Omega lies in
[-1, 1]^d) the candidate is

    L_u(u) = |u|^2 + sum_j w_j (sigma(a_j.u + b_j) - sigma(b_j) - sigma'(b_j) a_j.u)

with random fixed (a_j, b_j) ~ gain U[-1, 1] and w linear in every condition:

* data (soft, L1 slack): ``grad L(u_k) . xdot_k / |xdot_k| <= -delta |u_k|``, L decreases
  along the demonstrations;
* shape (hard if feasible, else soft): ``grad L(u) . u >= gamma |u|^2`` on a grid of Omega, on
  its faces and corners and on small rings around x* (no other minimum, L radially increasing
  on the grid), except in a tube around demonstration parts that move away from x*, where
  ``grad L(u) . d <= -gamma |u|`` along the nearest demonstration direction d replaces it
  (no radially increasing L lets such a demonstration be followed);
* or, with ``reference_cost`` k > 0, instead of the radial and tube rows on the grid, faces
  and corners: ``grad L(u) . f(u) <= -gamma |u|`` along the descent flow f of the cost-to-go
  ``T(u) = min_p k |u - p| + arc_p`` over the demonstrated points p (arc_p: arc length left
  to x*) and x* itself (:func:`reference_directions`). T has no minimum but x*, so these rows
  never ask L to fall around a cycle, which the radial-plus-tube rows do inside a loop of
  the demonstrations (radially in, out along the tube): that is where the tube fits of the
  spiral shapes (DoubleBendedLine, Leaf_1) kept a second minimum. The rings around x* keep
  the radial rows;
* Hessian at x* ``>= 2 gamma I`` by Gershgorin rows over all sign patterns (hard);
* ``|grad L(u)| >= gamma |u|`` on a finer check grid, by a few rounds of sequential
  linearisation along the current gradient direction;
* cost: slacks plus ``lambda |w|_1``, |w| <= w_max.

The LP (HiGHS via scipy) has 2 R + (number of soft rows) variables.
"""

from __future__ import annotations

import itertools
import time
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import sparse
from scipy.optimize import linprog
from scipy.special import expit

from stable_vf_ros.core.lyapunov.candidates import NeuralLyapunov
from stable_vf_ros.core.tube import nearest_points, pairwise_distances


def _slope(s: NDArray[np.float64]) -> NDArray[np.float64]:
    return s * (1.0 - s)


def _curvature(s: NDArray[np.float64]) -> NDArray[np.float64]:
    return s * (1.0 - s) * (1.0 - 2.0 * s)


def _grid_in_box(low: NDArray[np.float64], high: NDArray[np.float64],
                 n: int) -> NDArray[np.float64]:
    axes = [np.linspace(lo, hi, n) for lo, hi in zip(low, high, strict=True)]
    return np.stack(np.meshgrid(*axes, indexing='ij'), -1).reshape(-1, low.size)


def _hessian_rows(a_u: NDArray[np.float64], curvature_at_goal: NDArray[np.float64],
                  positivity: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Rows ``r w <= bound`` sufficient for ``H(x*) >= 2 positivity I`` (Gershgorin).

    ``H = 2 I + sum_j w_j sigma''(b_j) a_j a_j^T``; for every row i and sign pattern s of the
    off-diagonal entries: ``H_ii - sum_{k != i} s_k H_ik >= 2 positivity``.
    """
    d = a_u.shape[1]
    rows, bounds = [], []
    for i in range(d):
        others = [k for k in range(d) if k != i]
        for signs in itertools.product((-1.0, 1.0), repeat=len(others)):
            coefficient = curvature_at_goal * a_u[:, i] * a_u[:, i]
            for sign, k in zip(signs, others, strict=True):
                coefficient = coefficient - sign * curvature_at_goal * a_u[:, i] * a_u[:, k]
            rows.append(-coefficient)
            bounds.append(2.0 - 2.0 * positivity)
    return np.array(rows), np.array(bounds)


def demonstration_runs(positions: NDArray[np.float64], velocities: NDArray[np.float64]
                        ) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """Run boundaries of the stacked demonstrations and the step lengths between samples.

    A run ends at a step longer than five times the median step, or against the velocity.
    """
    steps = np.diff(positions, axis=0)
    lengths = np.linalg.norm(steps, axis=1)
    median = float(np.median(lengths)) if lengths.size else 0.0
    jump = (lengths > 5.0 * max(median, 1e-300)) | (np.sum(steps * velocities[:-1], axis=1) < 0)
    starts = np.concatenate([[0], np.flatnonzero(jump) + 1, [positions.shape[0]]])
    return starts, lengths


def remaining_arc(x: ArrayLike, v: ArrayLike) -> NDArray[np.float64]:
    """Arc length from each sample to the end of its demonstration, shape (n,)."""
    positions, velocities = np.asarray(x, dtype=float), np.asarray(v, dtype=float)
    starts, lengths = demonstration_runs(positions, velocities)
    result = np.zeros(positions.shape[0])
    for begin, end in itertools.pairwise(starts):
        result[begin:end] = np.concatenate([np.cumsum(lengths[begin:end - 1][::-1])[::-1],
                                            [0.0]])
    return result


def envelope_radius(x: ArrayLike, v: ArrayLike, goal: ArrayLike,
                    arc_weight: float = 0.1) -> NDArray[np.float64]:
    """Envelope radius rho per sample (a target shape for L, non-increasing in time).

    rho is the future maximum of |x - x*| along the sample's demonstration plus
    ``arc_weight (remaining arc length - |x - x*|)``: non-increasing along every demonstration
    and equal to |x - x*| where it heads straight for x*.

    Demonstrations are the runs of the stacked samples between jumps (a step longer than five
    times the median step, or against the velocity).
    """
    positions, velocities = np.asarray(x, dtype=float), np.asarray(v, dtype=float)
    radius = np.linalg.norm(positions - np.asarray(goal, dtype=float), axis=1)
    starts, _ = demonstration_runs(positions, velocities)
    arc_all = remaining_arc(positions, velocities)
    result = np.empty_like(radius)
    for begin, end in itertools.pairwise(starts):
        r = radius[begin:end]
        future_max = np.maximum.accumulate(r[::-1])[::-1]
        result[begin:end] = future_max + arc_weight * np.maximum(arc_all[begin:end] - r, 0.0)
    return result


def reference_directions(u: NDArray[np.float64], u_demo: NDArray[np.float64],
                         d_demo: NDArray[np.float64], arc: NDArray[np.float64], cost: float,
                         blend: float = 0.05) -> NDArray[np.float64]:
    """Descent directions of the cost-to-go ``T(u) = min_p cost |u - p| + arc_p`` (unit).

    p runs over the demonstrated points (arc_p: their remaining arc length) and x* (u = 0,
    arc 0). T is zero only at x* and falls along ``p* - u`` towards its minimiser p*, or along
    the demonstration at p*, so the returned field ``unit(p* - u + blend d_p*)`` is a descent
    flow of one function: rows asking L to fall along it cannot demand a cycle.

    Parameters
    ----------
    u : ndarray, shape (n, d)
    u_demo, d_demo : ndarray, shape (m, d)
        Demonstrated points and unit directions.
    arc : ndarray, shape (m,)
    cost : float
        Access cost per unit length (> 1: reaching a demonstration costs more than following
        it).

    Returns
    -------
    ndarray, shape (n, d)
    """
    points = np.vstack([u_demo, np.zeros((1, u.shape[1]))])
    directions = np.vstack([d_demo, np.zeros((1, u.shape[1]))])
    to_go = cost * pairwise_distances(u, points)
    best = np.argmin(to_go + np.concatenate([arc, [0.0]]), axis=1)
    flow = points[best] - u + blend * directions[best]
    return flow / np.maximum(np.linalg.norm(flow, axis=1, keepdims=True), 1e-12)


def fit_neural_lyapunov(x: ArrayLike, v: ArrayLike, goal: ArrayLike, low: ArrayLike,
                        high: ArrayLike, *, n_neurons: int = 80, gain: float = 6.0,
                        seed: int = 0, data_margin: float = 0.1, positivity: float = 0.2,
                        weight_decay: float = 1e-4, grid: int = 25, max_samples: int = 600,
                        tube: float = 0.1, w_max: float = 50.0, shape_weight: float = 10.0,
                        check_grid: int = 61, refinements: int = 3,
                        border_points: int = 80, value_bounds: tuple[float, float] | None = None,
                        border_alignment: float = 0.0, envelope_weight: float = 0.0,
                        reference_cost: float = 0.0, soft_fallback: bool = True
                        ) -> tuple[NeuralLyapunov, dict[str, Any]]:
    """Fit the read-out w of the neural candidate (see the module docstring).

    Parameters
    ----------
    x, v : array_like, shape (n_samples, d)
        Demonstrated positions and velocities.
    goal : array_like, shape (d,)
    low, high : array_like, shape (d,)
        Omega.
    n_neurons, gain : int, float
        R and the scale of the random layer on u.
    seed : int
        Seeds the random layer and the subsample.
    data_margin, positivity, tube : float
        delta, gamma and the tube radius (fraction of l) of the module docstring.
    weight_decay, w_max, shape_weight : float
        L1 weight on w, box on w, weight of the shape slacks if the hard LP is infeasible.
    grid, check_grid, refinements, border_points, max_samples : int
        Grid sizes per axis, linearisation rounds, points per face, data rows.
    value_bounds : (float, float), optional
        (c_lo, c_hi): hard rows ``c_lo |u|^2 <= L_u(u) <= c_hi |u|^2`` on the grid and faces.
    border_alignment : float
        beta > 0: hard rows ``grad L_u . n >= 2 beta u . n`` on the faces.
    envelope_weight : float
        Weight of the soft regression ``L_u(u_i) ~ rho_i^2`` (:func:`envelope_radius` / l).
    reference_cost : float
        > 0: replace the radial and tube rows on the grid, faces and corners by descent along
        :func:`reference_directions` with this access cost (radial rows stay on the rings
        around x*); 0: the radial rows with the tube.
    soft_fallback : bool
        If the LP is infeasible with the shape rows hard (and, with value bounds or border
        alignment, with the radial rows hard), solve it with every shape row soft; with False,
        return ``|e|^2`` with ``info['lp_infeasible']`` instead.

    Returns
    -------
    lyapunov : NeuralLyapunov
        In original units; ``|e|^2`` (w = 0) if the LP found nothing usable.
    info : dict
        Violations M of L and of ``|e|^2`` on the data, LP status, rows, ``seconds``.
    """
    started = time.perf_counter()
    positions = np.asarray(x, dtype=float)
    velocities = np.asarray(v, dtype=float)
    target = np.asarray(goal, dtype=float).reshape(-1)
    low_v, high_v = np.asarray(low, dtype=float), np.asarray(high, dtype=float)
    d = target.size
    rng = np.random.default_rng(seed + 7919)
    scale = float(np.max(np.maximum(target - low_v, high_v - target)))
    a_u = gain * rng.uniform(-1.0, 1.0, (n_neurons, d))
    b_u = gain * rng.uniform(-1.0, 1.0, n_neurons)
    slope0 = _slope(expit(b_u))

    def value_rows(u: NDArray[np.float64]) -> NDArray[np.float64]:
        """``L_u(u) = |u|^2 + rows @ w``."""
        return expit(u @ a_u.T + b_u) - expit(b_u) - (u @ a_u.T) * slope0

    def grad_rows(u: NDArray[np.float64], direction: NDArray[np.float64]
                  ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``grad_u L(u) . direction = const + rows @ w``."""
        s = expit(u @ a_u.T + b_u)
        return (_slope(s) - slope0) * (direction @ a_u.T), 2.0 * np.sum(u * direction, axis=1)

    speed = np.linalg.norm(velocities, axis=1)
    moving = speed > 1e-9 * max(float(speed.max()), 1e-300)
    u_all = (positions[moving] - target) / scale
    d_all = velocities[moving] / speed[moving, None]
    u_data, dirs = u_all, d_all
    if u_data.shape[0] > max_samples:
        pick = rng.choice(u_data.shape[0], max_samples, replace=False)
        u_data, dirs = u_data[pick], dirs[pick]
    r_data, c_data = grad_rows(u_data, dirs)
    if envelope_weight > 0:
        rho = envelope_radius(positions, velocities, target) / scale
        pick_env = rng.choice(positions.shape[0], min(max_samples, positions.shape[0]),
                              replace=False)
        u_env = (positions[pick_env] - target) / scale
        phi_env = value_rows(u_env)
        offset_env = rho[pick_env] ** 2 - np.sum(u_env**2, axis=1)
        # |phi w - offset| <= t: two rows per sample, each with its own slack
        r_env = np.vstack([phi_env, -phi_env])
        b_env = np.concatenate([offset_env, -offset_env])
    else:
        r_env, b_env = np.zeros((0, n_neurons)), np.zeros(0)
    bound_data = -data_margin * np.linalg.norm(u_data, axis=1) - c_data

    # Radial positivity on a grid, except in the tube around outward-moving data.
    u_pos = (_grid_in_box(low_v, high_v, grid) - target) / scale
    u_pos = u_pos[np.linalg.norm(u_pos, axis=1) > 1e-9]
    u_grid = u_pos
    outward = np.sum(u_all * d_all, axis=1) > 0.0
    nearest, distance = nearest_points(u_pos, u_all)
    in_tube = (distance < tube) & outward[nearest]
    # The border keeps radial positivity: then v = -(x - x*) is admissible there, compatible
    # with n.v <= 0 and dL/dt < 0 at once.
    centre, half = 0.5 * (low_v + high_v), 0.5 * (high_v - low_v)
    on_border = np.any(np.isclose(np.abs(u_pos * scale + target - centre), half, rtol=0,
                                  atol=1e-9 * scale), axis=1)
    in_tube &= ~on_border
    u_tube, d_tube = u_pos[in_tube], d_all[nearest[in_tube]]
    u_pos = u_pos[~in_tube]
    faces = []
    for k in range(d):
        for side in (low_v[k], high_v[k]):
            points = low_v + (high_v - low_v) * rng.uniform(0, 1, (border_points, d))
            points[:, k] = side
            faces.append(points)
    upper = (np.arange(2**d)[:, None] >> np.arange(d)) & 1
    corners = np.where(upper == 1, high_v, low_v)
    near_corners = [corners + f * (centre - corners) for f in (0.0, 0.005, 0.01, 0.02)]
    u_faces = (np.vstack(faces) - target) / scale
    n_faces = np.repeat(np.vstack([sign * np.eye(d)[k] for k in range(d) for sign in (-1.0, 1.0)]),
                        border_points, axis=0)
    u_pos = np.vstack([u_pos, (np.vstack(faces + near_corners) - target) / scale])
    if reference_cost > 0:
        arc = remaining_arc(positions, velocities)[moving] / scale
        stride = max(1, -(-len(u_all) // max_samples))  # every k-th demonstrated point
        u_tube = np.vstack([u_pos, u_tube])
        d_tube = reference_directions(u_tube, u_all[::stride], d_all[::stride],
                                      arc[::stride], reference_cost)
        u_pos = np.zeros((0, d))
    if d == 2:
        angles = np.linspace(0, 2 * np.pi, 24, endpoint=False)
        ring = np.stack([np.cos(angles), np.sin(angles)], 1)
    else:
        ring = rng.normal(size=(48, d))
        ring /= np.linalg.norm(ring, axis=1, keepdims=True)
    u_pos = np.vstack([u_pos] + [r * ring for r in (0.02, 0.05, 0.1)])
    r_pos, c_pos = grad_rows(u_pos, u_pos)
    r_tube, c_tube = grad_rows(u_tube, d_tube)
    r_hess, b_hess = _hessian_rows(a_u, _curvature(expit(b_u)), positivity)
    # Always-hard validity rows (all hold for w = 0, so the LP stays feasible): value bounds
    # c_lo |u|^2 <= L_u <= c_hi |u|^2 on the grid and on the faces, and grad L . n >=
    # 2 beta (u . n) on the faces (grad L never folds against the outward normal, so a
    # field with n.v <= 0 and dL/dt < 0 exists there with room to spare).
    valid_rows, valid_bounds = [r_hess], [b_hess]
    if value_bounds is not None:
        u_value = np.vstack([u_grid, u_faces])
        phi, norm2 = value_rows(u_value), np.sum(u_value**2, axis=1)
        valid_rows += [-phi, phi]
        valid_bounds += [(1.0 - value_bounds[0]) * norm2, (value_bounds[1] - 1.0) * norm2]
    if border_alignment > 0:
        r_face, c_face = grad_rows(u_faces, n_faces)
        valid_rows.append(-r_face)
        valid_bounds.append(c_face - 2.0 * border_alignment * np.sum(u_faces * n_faces, axis=1))
    r_valid, b_valid = np.vstack(valid_rows), np.concatenate(valid_bounds)
    n_r = n_neurons
    n_data = len(bound_data) + len(b_env)

    def solve(extra_rows: NDArray[np.float64], extra_bounds: NDArray[np.float64]
              ) -> tuple[Any, bool]:
        soft = [(r_data, bound_data, 1.0 / max(len(bound_data), 1)),
                (r_env, b_env, envelope_weight / max(len(b_env), 1)),
                (-r_pos, c_pos - positivity * np.sum(u_pos**2, axis=1),
                 shape_weight / max(len(u_pos), 1)),
                (r_tube, -c_tube - positivity * np.linalg.norm(u_tube, axis=1),
                 shape_weight / max(len(u_tube), 1)),
                (extra_rows, extra_bounds, shape_weight / max(len(extra_bounds), 1))]
        n_soft = sum(len(bound) for _, bound, _ in soft)
        rows_soft = np.vstack([rows for rows, _, _ in soft])
        # Sparse: the slack and |w| blocks are identities (a dense copy was half the fit).
        eye_r = sparse.eye_array(n_r, format='csr')
        blocks: list[list[Any]] = [
            [sparse.csr_array(rows_soft), None, -sparse.eye_array(n_soft, format='csr')],
            [sparse.csr_array(r_valid), sparse.csr_array((len(b_valid), n_r)),
             sparse.csr_array((len(b_valid), n_soft))],
            [eye_r, -eye_r, None],
            [-eye_r, -eye_r, None],
        ]
        a_ub: Any = sparse.bmat(blocks, format='csc')  # linprog's stubs omit sparse input
        b_ub = np.concatenate([np.concatenate([bound for _, bound, _ in soft]), b_valid,
                               np.zeros(2 * n_r)])
        cost = np.concatenate([np.zeros(n_r), np.full(n_r, weight_decay)]
                              + [np.full(len(bound), weight) for _, bound, weight in soft])
        bounds = [(-w_max, w_max)] * n_r + [(0.0, None)] * (n_r + n_soft)
        # First with the shape rows hard (their slacks fixed at 0); if infeasible, with the
        # radial rows hard and the tube and refinement rows soft (with value bounds or border
        # alignment), then all soft.
        hard = list(bounds)
        for k in range(2 * n_r + n_data, 2 * n_r + n_soft):
            hard[k] = (0.0, 0.0)
        # Dual simplex named, not left to HiGHS's choice: the same optima as 'highs' on the
        # LASA LPs (identical auto scores on 4 shapes), 0.12-0.47 s against 0.16-0.74 s with
        # 'highs' and 0.19-0.69 s with 'highs-ipm' (one loaded run; a quieter one: equal).
        result = linprog(cost, A_ub=a_ub, b_ub=b_ub, bounds=hard, method='highs-ds')
        if result.x is not None:
            return result, True
        if value_bounds is not None or border_alignment > 0:
            radial_hard = list(bounds)
            for k in range(2 * n_r + n_data, 2 * n_r + n_data + len(u_pos)):
                radial_hard[k] = (0.0, 0.0)
            result = linprog(cost, A_ub=a_ub, b_ub=b_ub, bounds=radial_hard, method='highs-ds')
            if result.x is not None:
                return result, False
        if not soft_fallback:
            return result, False
        return linprog(cost, A_ub=a_ub, b_ub=b_ub, bounds=bounds, method='highs-ds'), False

    extra_rows, extra_bounds = np.zeros((0, n_r)), np.zeros(0)
    u_check = (_grid_in_box(low_v, high_v, check_grid) - target) / scale
    u_check = u_check[np.linalg.norm(u_check, axis=1) > 0.01]
    norm_check = np.linalg.norm(u_check, axis=1)
    features_check = _slope(expit(u_check @ a_u.T + b_u)) - slope0
    n_refined = 0
    weights = np.zeros(n_r)
    weak = np.zeros(0, dtype=np.int64)
    while True:
        result, is_hard = solve(extra_rows, extra_bounds)
        if result.x is None and not soft_fallback:
            break
        weights = result.x[:n_r] if result.x is not None else np.zeros(n_r)
        gradient = 2.0 * u_check + (features_check * weights) @ a_u
        weak = np.flatnonzero(np.linalg.norm(gradient, axis=1) / norm_check < positivity)
        if weak.size == 0 or n_refined == refinements:
            break
        n_refined += 1
        g0 = gradient[weak] / np.maximum(np.linalg.norm(gradient[weak], axis=1,
                                                        keepdims=True), 1e-12)
        # grad . g0 >= 2 gamma |u|  <=>  -rows w <= const - 2 gamma |u|
        extra_rows = np.vstack([extra_rows, -features_check[weak] * (g0 @ a_u.T)])
        extra_bounds = np.concatenate([extra_bounds, 2.0 * np.sum(u_check[weak] * g0, axis=1)
                                       - 2.0 * positivity * norm_check[weak]])
    infeasible = result.x is None
    fallback = infeasible or not np.all(np.isfinite(weights))
    a_x, b_x = a_u / scale, b_u - (a_u / scale) @ target
    try:
        lyapunov = NeuralLyapunov(a_x, b_x, scale**2 * (0 * weights if fallback else weights),
                                  target)
    except ValueError:  # Hessian at x* not positive definite: fall back to |e|^2
        fallback = True
        lyapunov = NeuralLyapunov(a_x, b_x, np.zeros(n_r), target)
    products = np.sum(lyapunov.gradient(positions) * velocities, axis=1)
    radial = np.sum((positions - target) * velocities, axis=1)
    info = {
        'type': 'neural', 'n_neurons': int(n_neurons), 'gain': float(gain),
        'positivity': float(positivity), 'tube': float(tube),
        'lp_status': str(result.message)[:80], 'shape_rows_hard': bool(is_hard),
        'lp_infeasible': bool(infeasible),
        'tube_points': len(u_tube), 'refinements': n_refined,
        'weak_points_left': int(weak.size), 'fallback_to_radial': bool(fallback),
        'violation_identity': float(np.mean(np.maximum(radial, 0.0))),
        'violation_fitted': float(np.mean(np.maximum(products, 0.0))),
        'violating_fraction': float(np.mean(products > 0)),
        'hessian_eigenvalues': np.linalg.eigvalsh(lyapunov.P).tolist(),
        'seconds': time.perf_counter() - started,
    }
    return lyapunov, info
