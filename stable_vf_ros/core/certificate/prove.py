"""The certificate: faces, interior cover and ball closure put together into one proof."""

from __future__ import annotations

import functools
import math
import time
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from stable_vf_ros.core.certificate.ball import BallClosure, close_ball, close_ball_general
from stable_vf_ros.core.certificate.bounds import (
    AffineCoefficients,
    Network,
    chunked_bounds,
)
from stable_vf_ros.core.certificate.cover import (
    MAX_LISTED_CELLS,
    CellBound,
    CellBudget,
    CoverResult,
    CoverSettings,
    cover,
    grid,
)
from stable_vf_ros.core.certificate.general import chunked_general_bounds
from stable_vf_ros.core.certificate.result import Certificate, finite_or_none
from stable_vf_ros.core.lyapunov.candidates import CertifiableCandidate, QuadraticLyapunov
from stable_vf_ros.core.workspace import Workspace

INITIAL_CELLS = 256  # coarse start: refinement goes only where the bound needs it
DEFAULT_CELL_BUDGET = 500_000
"""Cells (faces and interior together) a proof may bound when no budget is given."""


def _validated(a_matrix: ArrayLike, b_vector: ArrayLike, c_matrix: ArrayLike,
               p_matrix: ArrayLike, goal: ArrayLike, low: ArrayLike, high: ArrayLike
               ) -> tuple[Network, NDArray[np.float64], NDArray[np.float64],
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
    try:
        Workspace(low_v, high_v).require_inside(goal_v)
    except ValueError as error:
        raise ValueError(f'certify_field: {error}') from None
    return Network(a, b, c), p, goal_v, low_v, high_v


def certify_field(A: ArrayLike, b: ArrayLike, C: ArrayLike, P: ArrayLike,  # noqa: N803
                  goal: ArrayLike, low: ArrayLike, high: ArrayLike, *,
                  cell_budget: int = DEFAULT_CELL_BUDGET, time_budget: float | None = None,
                  min_cell_fraction: float = 1e-7,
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
    cell_budget : int
        Cells (faces and interior together) the proof may bound; when they run out the
        result is not certified. Deterministic: the verdict does not depend on the machine.
    time_budget : float, optional
        Additional wall-clock limit in seconds (None: none; machine-dependent verdicts).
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
    inequalities and :func:`box_bounds` for the cell bounds.
    """
    net, p_matrix, goal_v, low_v, high_v = _validated(A, b, C, P, goal, low, high)
    return _prove(net, QuadraticLyapunov(p_matrix, goal_v), low_v, high_v,
                  cell_budget=cell_budget, time_budget=time_budget,
                  min_cell_fraction=min_cell_fraction,
                  max_cells=max_cells, max_equilibrium_offset=max_equilibrium_offset,
                  axis_names=axis_names)


def certify_candidate(A: ArrayLike, b: ArrayLike, C: ArrayLike,  # noqa: N803
                      candidate: CertifiableCandidate, low: ArrayLike, high: ArrayLike, *,
                      cell_budget: int = DEFAULT_CELL_BUDGET, time_budget: float | None = None,
                  min_cell_fraction: float = 1e-7,
                      max_cells: int = 5_000_000, max_equilibrium_offset: float | None = None,
                      axis_names: Sequence[str] | None = None) -> Certificate:
    """:func:`certify_field` for any Lyapunov candidate (quadratic or not).

    The quadratic candidate is proven exactly as by :func:`certify_field`. For any other, the
    faces are unchanged (n . v does not involve L), the interior cells are bounded by
    :func:`~.general.general_box_bounds` and the ball by :func:`~.ball.close_ball_general`.

    The argument needs neither L > 0 away from x* nor radially unbounded level sets: Omega is
    compact and (faces) positively invariant, dL/dt is continuous and negative on the compact
    set Omega minus the open ball B(x*, rho_-), hence at most -delta < 0 there, and L is
    bounded below on Omega; so every trajectory enters B(x*, rho_-), which lies in the region
    where v contracts in the P-metric (P = Hessian of L at x*) around its unique equilibrium.
    """
    net, _, _, low_v, high_v = _validated(A, b, C, candidate.P, candidate.goal, low, high)
    return _prove(net, candidate, low_v, high_v, cell_budget=cell_budget,
                  time_budget=time_budget,
                  min_cell_fraction=min_cell_fraction, max_cells=max_cells,
                  max_equilibrium_offset=max_equilibrium_offset, axis_names=axis_names)


def _prove(net: Network, candidate: CertifiableCandidate, low_v: NDArray[np.float64],
           high_v: NDArray[np.float64], *, cell_budget: int, time_budget: float | None,
           min_cell_fraction: float,
           max_cells: int, max_equilibrium_offset: float | None,
           axis_names: Sequence[str] | None) -> Certificate:
    """Faces, interior cover and ball closure for validated inputs."""
    start = time.perf_counter()
    deadline = math.inf if time_budget is None else start + float(time_budget)
    if not cell_budget > 0:
        raise ValueError(f'certify_field: cell_budget must be positive, got {cell_budget}')
    budget = CellBudget(int(cell_budget))
    p_matrix, goal_v = np.asarray(candidate.P, dtype=float), candidate.goal
    quadratic = candidate.kind == 'quadratic'
    n_dims = net.n_dims
    names = list(axis_names) if axis_names is not None else [f'x{k}' for k in range(n_dims)]
    if len(names) != n_dims:
        raise ValueError(f'certify_field: {len(names)} axis names for {n_dims} dimensions')
    extent = high_v - low_v
    min_half_width = float(min_cell_fraction * extent.max())
    r_max = float(np.linalg.norm(np.maximum(goal_v - low_v, high_v - goal_v)))

    def third_derivative(r: float) -> float:
        # the segment from x* to any x of Omega within r lies in this box
        return candidate.third_derivative_bound(np.maximum(low_v, goal_v - r),
                                                np.minimum(high_v, goal_v + r))

    ball: BallClosure = (close_ball(net, p_matrix, goal_v, r_max) if quadratic else
                         close_ball_general(net, p_matrix, goal_v, third_derivative, r_max))
    reasons = [ball.reason] if ball.reason else []
    offset_limit = (1e-4 * float(np.linalg.norm(extent)) if max_equilibrium_offset is None
                    else float(max_equilibrium_offset))
    if ball.holds and ball.equilibrium_radius > offset_limit:
        reasons.append(f'v(x*) = {ball.goal_velocity_norm:.3g} allows the equilibrium to be '
                       f'{ball.equilibrium_radius:.3g} away from x* (limit {offset_limit:.3g})')

    faces: dict[str, dict[str, Any]] = {}
    border_failed_cells: list[dict[str, Any]] = []
    border = CoverResult()
    worst_border = -math.inf
    face_settings = CoverSettings(min_half_width, deadline, max_cells, strict=False,
                                  budget=budget)
    for k in range(n_dims):
        free = np.ones(n_dims)
        free[k] = 0.0
        for side, coordinate, sign in (('low', low_v[k], -1.0), ('high', high_v[k], 1.0)):
            face_low, face_high = low_v.copy(), high_v.copy()
            face_low[k] = face_high[k] = coordinate
            centres, half_widths = grid(face_low, face_high, free,
                                         max(16, round(INITIAL_CELLS ** ((n_dims - 1) / n_dims))))
            coef = AffineCoefficients(sign * net.C[k], np.zeros((net.n_hidden, n_dims)), goal_v)
            result = cover(functools.partial(chunked_bounds, net, coef), centres,
                           half_widths, free, face_settings)
            name = f'{names[k]}_{side}'
            faces[name] = {'cells_checked': result.checked, 'cells_failed': result.n_failed,
                           'cells_unresolved': result.unresolved,
                           'worst_bound': finite_or_none(result.worst_accepted)}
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
    centres, half_widths = grid(low_v, high_v, free, INITIAL_CELLS)
    interior_bound: CellBound = (
        functools.partial(chunked_bounds, net,
                          AffineCoefficients(np.zeros(net.n_hidden), net.C.T @ p_matrix, goal_v))
        if quadratic else functools.partial(chunked_general_bounds, net, candidate))
    interior = cover(interior_bound, centres, half_widths, free,
                      CoverSettings(min_half_width, deadline, max_cells, strict=True,
                                    budget=budget),
                      skip_centre=goal_v, skip_radius=ball.ball_radius)
    if interior.n_failed:
        reasons.append(f'dL/dt < 0 not proven in {interior.n_failed} cells '
                       f'({interior.counterexamples} with dL/dt >= 0 at the centre)')
    if interior.unresolved:
        reasons.append(f'{interior.unresolved} interior cells left unchecked')
    timed_out = interior.timed_out or border.timed_out
    if timed_out:
        reasons.append(f'time budget of {time_budget:g} s ran out')
    if budget.exhausted:
        reasons.append(f'cell budget of {int(cell_budget)} cells ran out')
    elapsed = time.perf_counter() - start
    certified = not reasons
    if certified:
        statement = (
            f'certified: dL/dt < 0 on Ω outside a ball of radius {ball.ball_radius:.3g} '
            f'around x*, the ball is inside the region where the linearisation '
            f'P J + Jᵀ P < 0 dominates (contraction radius {ball.linearisation_radius:.3g}), '
            f'and n·v <= 0 on ∂Ω: every start in Ω converges to the equilibrium within '
            f'{ball.equilibrium_radius:.2g} of x* ({interior.checked} cells, '
            f'{border.checked} face cells, {elapsed:.2f} s). Lyapunov candidate: '
            f'{candidate.describe()}; Ω is compact and positively invariant, so convergence '
            f'holds whether or not L is radially unbounded')
    else:
        statement = 'not certified: ' + '; '.join(reasons)
    return Certificate(
        certified=certified, statement=statement, n_dims=n_dims,
        hidden_neurons=net.n_hidden, decay_rate=ball.decay_rate,
        goal_velocity_norm=ball.goal_velocity_norm,
        hessian_bound=finite_or_none(ball.hessian_bound),
        linearisation_radius=ball.linearisation_radius, ball_radius=ball.ball_radius,
        equilibrium_radius=finite_or_none(ball.equilibrium_radius),
        cells_checked=interior.checked, cells_failed=interior.n_failed,
        counterexample_cells=interior.counterexamples, cells_unresolved=interior.unresolved,
        failing_cells=interior.listed_cells(),
        worst_interior_bound=finite_or_none(interior.worst_accepted),
        border_cells_checked=border.checked, border_cells_failed=n_border_failed,
        border_cells_unresolved=border.unresolved,
        failing_border_cells=border_failed_cells[:MAX_LISTED_CELLS],
        worst_border_bound=finite_or_none(worst_border), faces=faces,
        min_cell_size=min_half_width, time_s=elapsed,
        time_budget_s=0.0 if time_budget is None else float(time_budget),
        timed_out=timed_out, lyapunov=candidate.kind, cell_budget=int(cell_budget),
        cell_budget_exhausted=budget.exhausted)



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
