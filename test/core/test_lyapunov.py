"""Tests of the quadratic Lyapunov candidate and its fit to the data (Eq. 10-12)."""

from __future__ import annotations

import numpy as np
import numpy.testing as npt
import pytest
from tolerances import relative_difference

from stable_vf_ros.core.lyapunov import QuadraticLyapunov, fit_quadratic_lyapunov, violation


def sheared_linear_data(scale: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Trajectories of x' = -B x with a strong shear: P = I is violated, a rotated P is not."""
    shear = np.array([[1.0, -3.0], [0.0, 1.0]])
    rng = np.random.default_rng(0)
    x = rng.uniform(-1, 1, size=(600, 2))
    return scale * x, scale * (-(x @ shear.T))


def test_value_and_gradient() -> None:
    p_matrix = np.array([[2.0, 0.5], [0.5, 1.0]])
    goal = np.array([1.0, -2.0])
    candidate = QuadraticLyapunov(p_matrix, goal)
    x = np.random.default_rng(1).normal(size=(5, 2))
    e = x - goal
    npt.assert_allclose(candidate.value(x), 0.5 * np.sum((e @ p_matrix) * e, axis=1))
    step = 1e-6
    numeric = np.column_stack([(candidate.value(x + step * d) - candidate.value(x - step * d))
                               / (2 * step) for d in np.eye(2)])
    npt.assert_allclose(candidate.gradient(x), numeric, rtol=1e-7, atol=1e-8)
    npt.assert_allclose(candidate.value(goal[None, :]), [0.0])


@pytest.mark.parametrize('matrix', [np.array([[1.0, 0.0], [0.0, -1.0]]),
                                    np.array([[1.0, 0.3], [0.0, 1.0]])])
def test_rejects_matrices_that_are_not_symmetric_positive_definite(matrix: np.ndarray) -> None:
    with pytest.raises(ValueError, match='P must be'):
        QuadraticLyapunov(matrix, np.zeros(2))


def test_fit_reduces_violation_and_respects_eigenvalue_bounds() -> None:
    x, v = sheared_linear_data()
    candidate, info = fit_quadratic_lyapunov(x, v, np.zeros(2), alpha=0.1)
    assert info['violation_identity'] > 0.05
    assert info['violation_fitted'] < 0.1 * info['violation_identity']
    npt.assert_allclose(info['violation_fitted'], violation(candidate, x, v))
    npt.assert_allclose(info['violation_identity'],
                        violation(QuadraticLyapunov(np.eye(2), np.zeros(2)), x, v))
    eigenvalues = np.linalg.eigvalsh(candidate.P)
    assert eigenvalues.min() >= 0.1 - 1e-9
    npt.assert_allclose(eigenvalues.max(), 1.0, atol=1e-9)


def test_fit_keeps_identity_when_it_is_not_violated() -> None:
    rng = np.random.default_rng(2)
    x = rng.normal(size=(200, 3))
    candidate, info = fit_quadratic_lyapunov(x, -x, np.zeros(3))
    assert info['violation_identity'] == 0.0
    npt.assert_array_equal(candidate.P, np.eye(3))


def test_fit_is_scale_invariant_and_reproducible() -> None:
    x, v = sheared_linear_data()
    small, info_small = fit_quadratic_lyapunov(x, v, np.zeros(2), seed=3)
    large, info_large = fit_quadratic_lyapunov(1000.0 * x, 1000.0 * v, np.zeros(2), seed=3)
    # Equal up to the optimiser's sensitivity to rounding of the normalised data.
    npt.assert_allclose(large.P, small.P, rtol=1e-4, atol=1e-6)
    npt.assert_allclose(info_large['violation_fitted_normalised'],
                        info_small['violation_fitted_normalised'], rtol=1e-4, atol=1e-9)
    npt.assert_allclose(info_large['violation_identity'], 1e6 * info_small['violation_identity'])
    # Repeated with its seed: the same P up to rounding. Measured (test/benchmarks/
    # numeric_spread.py, OPENBLAS_CORETYPE native/Haswell/SkylakeX/Sandybridge x
    # OPENBLAS_NUM_THREADS 1/2): 0 within one process, 6.5e-7 between settings (the optimiser
    # amplifies rounding); 1e-5 is 15x the latter and 30x below what another seed gives
    # (seeds 0, 4, 5: 3e-4 to 1.4e-3).
    again, _ = fit_quadratic_lyapunov(x, v, np.zeros(2), seed=3)
    assert relative_difference(again.P, small.P) <= 1e-5


def test_fit_works_in_seven_dimensions() -> None:
    rng = np.random.default_rng(4)
    mixing = np.linalg.qr(rng.normal(size=(7, 7)))[0]
    stiffness = mixing @ np.diag(np.linspace(0.2, 1.0, 7)) @ mixing.T + 0.5 * np.triu(
        rng.normal(size=(7, 7)), 1)
    x = rng.normal(size=(500, 7))
    v = -x @ stiffness.T
    candidate, info = fit_quadratic_lyapunov(x, v, np.zeros(7))
    assert info['violation_fitted'] <= info['violation_identity']
    assert np.linalg.eigvalsh(candidate.P).min() >= 0.1 - 1e-9
