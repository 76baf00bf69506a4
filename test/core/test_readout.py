"""Tests of the shared constraint-row builder and the constrained read-out (Eq. 7, Eq. 8)."""

from __future__ import annotations

import numpy as np
import numpy.testing as npt
import pytest

from stable_vf_ros.core.constraints import (
    ConstraintBuilder,
    ConstraintSet,
    constraint_rows,
    initial_jacobian_directions,
)
from stable_vf_ros.core.elm import ExtremeLearningMachine
from stable_vf_ros.core.lyapunov import QuadraticLyapunov
from stable_vf_ros.core.readout import ConstrainedReadout, ReadoutError
from stable_vf_ros.core.workspace import Workspace


def toy_problem(seed: int = 0) -> tuple[ExtremeLearningMachine, np.ndarray, np.ndarray]:
    """An ELM and data of a rotating field that a quadratic L with P = I rejects in part."""
    rng = np.random.default_rng(seed)
    space = Workspace([-1.0, -1.0], [1.0, 1.0])
    elm = ExtremeLearningMachine.initialize(space, 40, rng, input_gain=3.0, output_scale=1.0)
    x = rng.uniform(-1, 1, size=(300, 2))
    v = np.column_stack([-x[:, 1], x[:, 0]]) + 0.2 * x  # outward spiral
    return elm, x, v


def test_rows_are_kron_of_direction_and_features() -> None:
    rng = np.random.default_rng(1)
    directions, features = rng.normal(size=(4, 3)), rng.normal(size=(4, 5))
    weights = rng.normal(size=(3, 5))
    rows = constraint_rows(directions, features)
    npt.assert_allclose(rows @ weights.reshape(-1),
                        np.einsum('ki,ij,kj->k', directions, weights, features))
    npt.assert_allclose(rows[2], np.kron(directions[2], features[2]))
    constraint_set = ConstraintSet(directions, features, np.zeros(4))
    npt.assert_allclose(constraint_set.values(weights), rows @ weights.reshape(-1))


def test_no_constraints_gives_the_ridge_solution() -> None:
    elm, x, v = toy_problem()
    hidden = elm.hidden(x)
    readout = ConstrainedReadout(hidden, v, 1e-4)
    empty = ConstraintSet.empty(2, elm.n_hidden)
    weights, info = readout.solve(empty, empty)
    expected = np.linalg.solve(hidden.T @ hidden + 1e-4 * np.eye(elm.n_hidden), hidden.T @ v).T
    npt.assert_allclose(weights, expected, rtol=1e-6, atol=1e-8)
    assert info.status == 'ridge'


@pytest.mark.parametrize('solver', ['daqp', 'nnls', 'osqp'])
def test_constrained_solution_holds_the_constraints_and_both_solvers_agree(solver: str) -> None:
    elm, x, v = toy_problem()
    builder = ConstraintBuilder(elm, QuadraticLyapunov(np.eye(2), np.zeros(2)),
                                decay_margin=0.05, border_margin=1e-3)
    rng = np.random.default_rng(2)
    points = rng.uniform(-1, 1, size=(40, 2))
    inequalities = builder.lyapunov_decrease(points).concatenate(
        builder.goal_jacobian(initial_jacobian_directions(2)))
    equalities = builder.goal_equilibrium()
    hidden = elm.hidden(x)
    weights, info = ConstrainedReadout(hidden, v, 1e-4, solver=solver).solve(inequalities,
                                                                           equalities)
    # Verified in the original variables: the full margin, and v(x*) = 0.
    assert np.all(inequalities.values(weights) <= inequalities.bounds)
    assert info.solver == solver
    npt.assert_allclose(equalities.values(weights), 0.0, atol=1e-8)
    reference, _ = ConstrainedReadout(hidden, v, 1e-4, solver='nnls').solve(inequalities,
                                                                          equalities)
    npt.assert_allclose(weights, reference, rtol=1e-4, atol=1e-5 * np.abs(reference).max())
    # The constraints bind: the ridge solution violates some of them.
    ridge, _ = ConstrainedReadout(hidden, v, 1e-4).solve(ConstraintSet.empty(2, 40),
                                                         ConstraintSet.empty(2, 40))
    assert np.any(inequalities.values(ridge) > inequalities.bounds)
    assert info.worst_inequality_slack >= 0


def test_constrained_solution_is_optimal_among_feasible_perturbations() -> None:
    elm, x, v = toy_problem(3)
    builder = ConstraintBuilder(elm, QuadraticLyapunov(np.eye(2), np.zeros(2)),
                                decay_margin=0.05, border_margin=1e-3)
    points = np.random.default_rng(4).uniform(-1, 1, size=(20, 2))
    constraints = builder.lyapunov_decrease(points)
    hidden = elm.hidden(x)
    weights, _ = ConstrainedReadout(hidden, v, 1e-4).solve(constraints,
                                                           ConstraintSet.empty(2, 40))

    def objective(w: np.ndarray) -> float:
        return float(np.sum((hidden @ w.T - v) ** 2) + 1e-4 * np.sum(w**2))

    rng = np.random.default_rng(5)
    best = objective(weights)
    for _ in range(200):
        trial = weights + 1e-3 * rng.normal(size=weights.shape)
        if np.all(constraints.values(trial) <= constraints.bounds):
            assert objective(trial) >= best - 1e-9


def test_contradicting_constraints_are_infeasible() -> None:
    elm, x, v = toy_problem()
    point = np.array([[0.5, 0.5]])
    features = elm.hidden(point)
    contradiction = ConstraintSet(np.array([[1.0, 0.0], [-1.0, 0.0]]),
                                  np.vstack([features, features]), np.array([-1.0, -1.0]))
    for solver in ('daqp', 'nnls', 'osqp'):
        with pytest.raises(ReadoutError, match='infeasible'):
            ConstrainedReadout(elm.hidden(x), v, 1e-4, solver=solver).solve(
                contradiction, ConstraintSet.empty(2, elm.n_hidden))


def test_border_and_jacobian_rows_use_the_documented_margins() -> None:
    elm, _, _ = toy_problem()
    metric = np.array([[1.0, 0.2], [0.2, 0.5]])
    builder = ConstraintBuilder(elm, QuadraticLyapunov(metric, np.zeros(2)),
                                decay_margin=0.1, border_margin=0.01)
    border = builder.border(np.array([[1.0, 0.3]]), np.array([[1.0, 0.0]]))
    npt.assert_allclose(border.bounds, [-0.01])
    unit = np.array([[1.0, 0.0]])
    jacobian_rows = builder.goal_jacobian(unit)
    npt.assert_allclose(jacobian_rows.bounds, [-0.1 * 1.0])
    # The Jacobian row evaluates e^T P J~ e with J~ = W dh/dz at the goal.
    weights = np.random.default_rng(6).normal(size=(2, elm.n_hidden))
    slope = elm.hidden_jacobian(np.zeros((1, 2)))[0] * elm.input_scale
    expected = unit[0] @ metric @ (weights @ slope) @ unit[0]
    npt.assert_allclose(jacobian_rows.values(weights), [expected])
    worst, direction = builder.goal_jacobian_worst(weights, 1.0)
    symmetric = 0.5 * (metric @ weights @ slope + (metric @ weights @ slope).T) + 0.1 * metric
    npt.assert_allclose(worst, np.linalg.eigvalsh(symmetric).max())
    npt.assert_allclose(np.linalg.norm(direction), 1.0)


def test_daqp_is_the_exact_optimum_and_matches_a_second_solver_at_scale() -> None:
    """4-D, many active rows: DAQP (default) meets every full margin and is the optimum.

    The reference is NNLS on the dual (an independent exact method); the objective of the
    two agrees to 1e-9 relative and the weights to 1e-6 of their size.
    """
    rng = np.random.default_rng(11)
    space = Workspace(-np.ones(4), np.ones(4))
    elm = ExtremeLearningMachine.initialize(space, 60, rng, input_gain=3.0, output_scale=1.0)
    x = rng.uniform(-1, 1, size=(400, 4))
    v = np.roll(x, 1, axis=1) - np.roll(x, -1, axis=1) + 0.3 * x  # rotating, outward
    builder = ConstraintBuilder(elm, QuadraticLyapunov(np.eye(4), np.zeros(4)),
                                decay_margin=0.05, border_margin=1e-3)
    faces, normals = space.sample_border(rng, 150)
    inequalities = builder.lyapunov_decrease(rng.uniform(-1, 1, size=(150, 4))).concatenate(
        builder.border(faces, normals)).concatenate(
        builder.goal_jacobian(initial_jacobian_directions(4)))
    equalities = builder.goal_equilibrium()
    hidden = elm.hidden(x)
    weights, info = ConstrainedReadout(hidden, v, 1e-4).solve(inequalities, equalities)
    reference, _ = ConstrainedReadout(hidden, v, 1e-4, solver='nnls').solve(inequalities,
                                                                          equalities)
    assert info.solver == 'daqp' and 'fallback_from' not in info.extra
    assert info.extra['active_rows'] > 10
    assert np.all(inequalities.slack(weights) >= 0)
    npt.assert_allclose(equalities.values(weights), 0.0, atol=1e-8)

    def objective(w: np.ndarray) -> float:
        return float(np.sum((hidden @ w.T - v) ** 2) + 1e-4 * np.sum(w**2))

    assert abs(objective(weights) - objective(reference)) <= 1e-9 * objective(reference)
    npt.assert_allclose(weights, reference, atol=1e-6 * np.abs(reference).max())


def test_a_failing_exact_solver_falls_back_to_osqp(monkeypatch: pytest.MonkeyPatch) -> None:
    import stable_vf_ros.core.readout as readout_module

    elm, x, v = toy_problem()
    builder = ConstraintBuilder(elm, QuadraticLyapunov(np.eye(2), np.zeros(2)),
                                decay_margin=0.05, border_margin=1e-3)
    constraints = builder.lyapunov_decrease(np.random.default_rng(4).uniform(-1, 1, (20, 2)))

    def broken(*_: object, **__: object) -> tuple[None, float, int, dict[str, object]]:
        return None, 0.0, -4, {}

    monkeypatch.setattr(readout_module.daqp, 'solve', broken)
    weights, info = ConstrainedReadout(elm.hidden(x), v, 1e-4).solve(
        constraints, ConstraintSet.empty(2, elm.n_hidden))
    assert info.solver == 'osqp' and info.extra['fallback_from']['solver'] == 'daqp'
    assert np.all(constraints.slack(weights) >= 0)
