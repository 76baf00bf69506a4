"""Constrained read-out (Eq. 7) as a well-conditioned projection, solved exactly by DAQP.

``||W H - V||^2 + eps ||W||^2`` has, for every output row w_i, the Hessian ``G = H H^T + eps I``
(cond ~ 5e8 on LASA). With the Cholesky factor ``G = L L^T`` and ``y_i = L^T w_i`` the objective
becomes ``||y - y_ridge||^2`` up to a constant: a Euclidean projection of the ridge solution onto
the constraint polyhedron. A constraint ``g^T W h <= c`` turns into ``kron(g, L^-1 h) . y <= c``;
rows are scaled to unit norm.

The default solver is DAQP (Arnström et al. 2022), a dense dual active-set method: it ends on
the exact optimum (up to round-off) of this small, dense, strictly convex QP, typically ~10x
faster than OSQP here. ``'nnls'`` solves the dual by Lawson-Hanson NNLS (also exact), ``'osqp'``
is ADMM with polishing; OSQP is also the fallback whenever DAQP or NNLS fails. Whatever the
solver, an answer is only accepted when, in the original variables, every inequality holds
with its full margin and every equality to ``EQUALITY_TOLERANCE``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import daqp
import numpy as np
import osqp
import scipy.sparse as sp
from numpy.typing import NDArray
from scipy.linalg import cho_solve, solve_triangular
from scipy.optimize import nnls

from stable_vf_ros.core.constraints import ConstraintSet, constraint_rows

TIGHTENING = 1e-8
"""Every inequality is imposed this much (on its unit-norm projected row) inside its bound, so
the accepted solution meets the FULL margin despite the solvers' round-off."""

EQUALITY_TOLERANCE = 1e-8
"""Largest accepted |g^T W h| on an equality row (dimensionless speed)."""

DAQP_PRIMAL_TOLERANCE = 1e-11
"""DAQP's primal feasibility tolerance (its default 1e-6 would let rows be violated by it)."""

SOLVERS = ('daqp', 'osqp', 'nnls')
"""Read-out QP solvers; 'daqp' is the default, 'osqp' the fallback of the other two."""


class ReadoutError(ValueError):
    """The constrained read-out has no (verified) solution."""


@dataclass
class SolveInfo:
    """Diagnostics of one constrained solve."""

    status: str
    iterations: int
    seconds: float
    eps: float
    worst_inequality_slack: float
    worst_equality_residual: float
    attempts: int
    extra: dict[str, Any] = field(default_factory=dict)
    solver: str = 'none'
    """The solver whose answer was accepted ('daqp', 'nnls', 'osqp', or 'ridge')."""


class ConstrainedReadout:
    """Solves Eq. 7 for a fixed training set, for changing constraint sets.

    Parameters
    ----------
    hidden : ndarray, shape (n_samples, n_hidden)
        Hidden states of the training inputs.
    targets : ndarray, shape (n_samples, n_dims)
        Dimensionless target velocities.
    regularization : float
        epsilon > 0.
    eps : float
        OSQP absolute and relative tolerance of the first attempt.
    solver : {'daqp', 'osqp', 'nnls'}
        ``'daqp'``: dense dual active set, exact (default); ``'nnls'``: the projection's dual
        solved by Lawson-Hanson NNLS (least-distance programming, finite active set);
        ``'osqp'``: OSQP with polishing (eps tightened until the answer verifies). All solve
        the same problem, are verified the same way, and fall back to OSQP on failure.
    """

    def __init__(self, hidden: NDArray[np.float64], targets: NDArray[np.float64],
                 regularization: float, *, eps: float = 1e-4, solver: str = 'daqp') -> None:
        if solver not in SOLVERS:
            raise ValueError(f'unknown read-out solver {solver!r}; choose one of {SOLVERS}')
        self.solver = solver
        n_hidden = hidden.shape[1]
        gram = hidden.T @ hidden + regularization * np.eye(n_hidden)
        self.factor = np.linalg.cholesky(gram)
        self.ridge_weights = cho_solve((self.factor, True), hidden.T @ targets).T
        self.ridge_target = self.ridge_weights @ self.factor  # rows y_i = L^T w_i
        self.n_dims, self.n_hidden = self.ridge_weights.shape
        self.eps = float(eps)
        self._warm: tuple[NDArray[np.float64], NDArray[np.float64], int, int] | None = None
        self._active: NDArray[np.bool_] | None = None  # DAQP's last active inequality rows

    def weights_from_projection(self, y: NDArray[np.float64]) -> NDArray[np.float64]:
        """Read-out W of shape (n_dims, n_hidden) from the stacked variable y."""
        rows = y.reshape(self.n_dims, self.n_hidden)
        return solve_triangular(self.factor, rows.T, lower=True, trans='T').T

    def _projected_rows(self, constraints: ConstraintSet) -> tuple[NDArray[np.float64],
                                                                   NDArray[np.float64]]:
        features = solve_triangular(self.factor, constraints.features.T, lower=True).T
        rows = constraint_rows(constraints.directions, features)
        norms = np.linalg.norm(rows, axis=1)
        norms[norms == 0] = 1.0
        return rows / norms[:, None], constraints.bounds / norms - TIGHTENING

    def solve(self, inequalities: ConstraintSet, equalities: ConstraintSet) -> tuple[
            NDArray[np.float64], SolveInfo]:
        """Minimise Eq. 7 subject to the given rows, verified in the original variables.

        The chosen solver is warm-started from the previous solve (DAQP with its last active
        set, OSQP with its last primal/dual pair); if DAQP or NNLS fails or its answer does not
        verify, OSQP solves the problem (``info.extra['fallback_from']`` says why).

        Returns
        -------
        weights : ndarray, shape (n_dims, n_hidden)
        info : SolveInfo

        Raises
        ------
        ReadoutError
            If the problem is infeasible or no solver's answer passes the verification.
        """
        started = time.perf_counter()
        n_eq, n_ineq = len(equalities), len(inequalities)
        if n_eq + n_ineq == 0:
            return self.ridge_weights.copy(), SolveInfo('ridge', 0, 0.0, 0.0, np.inf, 0.0, 0,
                                                        solver='ridge')
        eq_rows, eq_bounds = self._projected_rows(equalities)
        eq_bounds = eq_bounds + TIGHTENING  # equalities are not tightened
        in_rows, in_bounds = self._projected_rows(inequalities)
        failures: list[str] = []
        if self.solver in ('daqp', 'nnls'):
            solve_exact = self._solve_daqp if self.solver == 'daqp' else self._solve_nnls
            try:
                return solve_exact(eq_rows, eq_bounds, in_rows, in_bounds, inequalities,
                                   equalities, started)
            except ReadoutError as error:
                failures.append(str(error))
        weights, info = self._solve_osqp(eq_rows, eq_bounds, in_rows, in_bounds, inequalities,
                                         equalities, started)
        if failures:
            info.extra['fallback_from'] = {'solver': self.solver, 'reason': failures[0]}
        return weights, info

    def _solve_daqp(self, eq_rows: NDArray[np.float64], eq_bounds: NDArray[np.float64],
                    in_rows: NDArray[np.float64], in_bounds: NDArray[np.float64],
                    inequalities: ConstraintSet, equalities: ConstraintSet,
                    started: float) -> tuple[NDArray[np.float64], SolveInfo]:
        """``min 0.5 |y|^2 - y_ridge . y`` by DAQP, warm-started with the last active set."""
        n_eq, n_ineq = eq_rows.shape[0], in_rows.shape[0]
        matrix = np.ascontiguousarray(np.vstack([eq_rows, in_rows]))
        upper = np.concatenate([eq_bounds, in_bounds])
        lower = np.concatenate([eq_bounds, np.full(n_ineq, -1e30)])
        sense = np.zeros(n_eq + n_ineq, dtype=np.int32)
        sense[:n_eq] = 5
        if self._active is not None and self._active.size <= n_ineq:
            sense[n_eq:n_eq + self._active.size][self._active] = 1
        n_vars = self.n_dims * self.n_hidden
        x, _, exitflag, info = daqp.solve(
            np.eye(n_vars), -self.ridge_target.reshape(-1), matrix, upper, lower, sense,
            primal_tol=DAQP_PRIMAL_TOLERANCE, iter_limit=100 * (n_vars + n_eq + n_ineq))
        if exitflag != 1 or not np.all(np.isfinite(x)):
            raise ReadoutError(f'DAQP exit flag {exitflag} with {n_ineq} inequality and {n_eq} '
                               'equality constraints')
        weights = self.weights_from_projection(np.asarray(x, dtype=float))
        slack_in, residual_eq = self._verify(weights, inequalities, equalities)
        if slack_in < 0 or residual_eq > EQUALITY_TOLERANCE:
            raise ReadoutError(f'DAQP solution fails verification (worst slack {slack_in:.3g}, '
                               f'equality residual {residual_eq:.3g})')
        multipliers = np.asarray(info['lam'], dtype=float)[n_eq:]
        self._active = multipliers != 0
        return weights, SolveInfo('solved (daqp)', int(info['iterations']),
                                  time.perf_counter() - started, 0.0, slack_in, residual_eq, 1,
                                  extra={'active_rows': int(np.count_nonzero(self._active))},
                                  solver='daqp')

    def _solve_osqp(self, eq_rows: NDArray[np.float64], eq_bounds: NDArray[np.float64],
                    in_rows: NDArray[np.float64], in_bounds: NDArray[np.float64],
                    inequalities: ConstraintSet, equalities: ConstraintSet,
                    started: float) -> tuple[NDArray[np.float64], SolveInfo]:
        """OSQP with polishing, eps tightened 100-fold down to 1e-12 until it verifies."""
        n_eq, n_ineq = eq_rows.shape[0], in_rows.shape[0]
        matrix = sp.csc_matrix(np.vstack([eq_rows, in_rows]))
        lower = np.concatenate([eq_bounds, np.full(n_ineq, -np.inf)])
        upper = np.concatenate([eq_bounds, in_bounds])
        n_vars = self.n_dims * self.n_hidden
        linear = -self.ridge_target.reshape(-1)
        eps, attempts, status, iterations = self.eps, 0, 'not solved', 0
        while True:
            attempts += 1
            solver = osqp.OSQP()
            solver.setup(P=sp.identity(n_vars, format='csc'), q=linear, A=matrix, l=lower,
                         u=upper, eps_abs=eps, eps_rel=eps, max_iter=20000, polishing=True,
                         verbose=False, adaptive_rho=True)
            self._warm_start(solver, n_eq, n_ineq)
            result = solver.solve(raise_error=False)
            status, iterations = str(result.info.status), int(result.info.iter)
            if 'infeasible' in status:
                raise ReadoutError(f'the constrained read-out is infeasible ({status}) with '
                                   f'{n_ineq} inequality and {n_eq} equality constraints')
            if result.x is not None and np.all(np.isfinite(result.x)):
                weights = self.weights_from_projection(result.x)
                slack_in, residual_eq = self._verify(weights, inequalities, equalities)
                if slack_in >= 0 and residual_eq <= EQUALITY_TOLERANCE:
                    self._warm = (result.x, result.y, n_eq, n_ineq)
                    return weights, SolveInfo(
                        status, iterations, time.perf_counter() - started, eps, slack_in,
                        residual_eq, attempts,
                        extra={'polish_status': int(result.info.status_polish)},
                        solver='osqp')
            if eps <= 1e-12:
                raise ReadoutError(
                    f'OSQP ({status}) did not meet the constraints after {attempts} attempts '
                    f'down to eps={eps:g}')
            eps = max(eps * 1e-2, 1e-12)

    def _solve_nnls(self, eq_rows: NDArray[np.float64], eq_bounds: NDArray[np.float64],
                    in_rows: NDArray[np.float64], in_bounds: NDArray[np.float64],
                    inequalities: ConstraintSet, equalities: ConstraintSet,
                    started: float) -> tuple[NDArray[np.float64], SolveInfo]:
        """Least-distance programming: min ||z|| s.t. G z >= h via NNLS (Lawson & Hanson).

        With z = y - y_ridge the rows ``a.y <= c`` read ``-a.z >= a.y_ridge - c``; each
        equality is a pair of opposite inequalities. NNLS of ``[G^T; h^T] u = e_last`` gives
        residual r and ``z = -r[:-1] / r[-1]``; ``r[-1] = 0`` means infeasible.
        """
        y_ridge = self.ridge_target.reshape(-1)
        rows = np.vstack([in_rows, eq_rows, -eq_rows])
        bounds = np.concatenate([in_bounds, eq_bounds, -eq_bounds])
        g_matrix, h_vector = -rows, rows @ y_ridge - bounds
        system = np.vstack([g_matrix.T, h_vector[None, :]])
        rhs = np.zeros(system.shape[0])
        rhs[-1] = 1.0
        try:
            multipliers, _ = nnls(system, rhs, maxiter=50 * system.shape[1])
        except RuntimeError as error:
            raise ReadoutError(f'NNLS did not converge: {error}') from None
        residual = system @ multipliers - rhs
        if not abs(residual[-1]) > 1e-12:
            raise ReadoutError(f'the constrained read-out is infeasible with '
                               f'{len(inequalities)} inequality and {len(equalities)} equality '
                               f'constraints')
        projection = y_ridge - residual[:-1] / residual[-1]
        weights = self.weights_from_projection(projection)
        slack_in, residual_eq = self._verify(weights, inequalities, equalities)
        if slack_in < 0 or residual_eq > EQUALITY_TOLERANCE:
            raise ReadoutError(f'NNLS solution fails verification (worst slack '
                               f'{slack_in:.3g}, equality residual {residual_eq:.3g})')
        return weights, SolveInfo('solved (nnls)', int(np.count_nonzero(multipliers)),
                                  time.perf_counter() - started, 0.0, slack_in, residual_eq, 1,
                                  solver='nnls')

    def _warm_start(self, solver: Any, n_eq: int, n_ineq: int) -> None:
        if self._warm is None:
            return
        x, y, old_eq, old_ineq = self._warm
        if old_eq != n_eq or old_ineq > n_ineq or y is None:
            solver.warm_start(x=x)
            return
        duals = np.concatenate([y, np.zeros(n_ineq - old_ineq)])
        solver.warm_start(x=x, y=duals)

    @staticmethod
    def _verify(weights: NDArray[np.float64], inequalities: ConstraintSet,
                equalities: ConstraintSet) -> tuple[float, float]:
        """Smallest slack of the inequalities (full margin) and largest equality residual."""
        slack_in = np.inf
        if len(inequalities):
            slack_in = float(np.min(inequalities.slack(weights)))
        residual_eq = 0.0
        if len(equalities):
            residual_eq = float(np.max(np.abs(equalities.slack(weights))))
        return slack_in, residual_eq
