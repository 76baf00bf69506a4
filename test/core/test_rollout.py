"""Tests of the integrators and of the evaluation measures (S/N_s, E_tr)."""

from __future__ import annotations

import numpy as np
import numpy.testing as npt
import pytest

from stable_vf_ros.core.evaluation import (
    CONVERGENCE_FRACTION,
    convergence_from_random_starts,
    training_error,
)
from stable_vf_ros.core.integrate import rollout
from stable_vf_ros.core.workspace import Workspace


def linear_field(rate: float) -> object:
    """x' = -rate * x, batched."""
    return lambda x: -rate * x


def test_rk4_matches_the_exponential_solution() -> None:
    path = rollout(linear_field(2.0), np.array([1.0, -3.0]), 0.01, 100)
    assert path.shape == (101, 2)
    npt.assert_allclose(path[-1], np.exp(-2.0) * np.array([1.0, -3.0]), rtol=1e-8)
    npt.assert_array_equal(path[0], [1.0, -3.0])


def test_euler_is_first_order_and_rk4_fourth_order() -> None:
    errors = {}
    for method in ('euler', 'rk4'):
        errors[method] = [abs(rollout(linear_field(1.0), np.array([1.0]), 1.0 / n, n,
                                      method=method)[-1, 0] - np.exp(-1.0)) for n in (20, 40)]
    npt.assert_allclose(errors['euler'][0] / errors['euler'][1], 2.0, rtol=0.1)
    npt.assert_allclose(errors['rk4'][0] / errors['rk4'][1], 16.0, rtol=0.1)


def test_batched_starts_and_models_with_velocity() -> None:
    class Model:
        def velocity(self, x: np.ndarray) -> np.ndarray:
            return -x

    starts = np.array([[1.0, 0.0, 0.0], [0.0, 2.0, 0.0]])
    path = rollout(Model(), starts, 0.1, 5)
    assert path.shape == (6, 2, 3)
    npt.assert_allclose(path[:, 1, :], rollout(Model(), starts[1], 0.1, 5))


@pytest.mark.parametrize(('kwargs', 'message'), [
    ({'dt': 0.0}, 'dt'), ({'n_steps': -1}, 'n_steps'), ({'method': 'midpoint'}, 'integrator')])
def test_bad_arguments_are_rejected(kwargs: dict, message: str) -> None:
    arguments = {'dt': 0.1, 'n_steps': 3, 'method': 'rk4'} | kwargs
    with pytest.raises(ValueError, match=message):
        rollout(linear_field(1.0), np.zeros(2), arguments['dt'], arguments['n_steps'],
                method=arguments['method'])


def test_stable_field_converges_from_every_start() -> None:
    space = Workspace([-1.0, -2.0], [3.0, 2.0])
    result = convergence_from_random_starts(linear_field(1.0), np.zeros(2), space, n_starts=50)
    assert result['success_ratio'] == 1.0
    assert result['n_left_workspace'] == 0
    assert result['final_distance_max'] < CONVERGENCE_FRACTION * space.diagonal
    npt.assert_allclose(result['convergence_radius'], 0.01 * space.diagonal)


def test_unstable_and_stalled_fields_are_counted_as_failures() -> None:
    space = Workspace([-1.0, -1.0], [1.0, 1.0])
    diverging = convergence_from_random_starts(lambda x: x, np.zeros(2), space, n_starts=30)
    assert diverging['success_ratio'] == 0.0
    assert diverging['n_left_workspace'] == 30

    def spurious_attractor(x: np.ndarray) -> np.ndarray:
        # Right half flows to (0.5, 0); left half to the goal: half the starts fail.
        target = np.where(x[:, :1] > 0, np.array([0.5, 0.0]), np.zeros(2))
        return target - x

    stalled = convergence_from_random_starts(spurious_attractor, np.zeros(2), space,
                                             n_starts=200, seed=1)
    assert 0.3 < stalled['success_ratio'] < 0.7
    assert stalled['n_left_workspace'] == 0


def test_training_error_is_relative_rms() -> None:
    x = np.random.default_rng(0).normal(size=(100, 2))
    v = -x
    result = training_error(lambda p: -1.1 * p, x, v)
    npt.assert_allclose(result['relative'], 0.1)
    npt.assert_allclose(result['rmse'], 0.1 * np.sqrt(np.mean(np.sum(x**2, axis=1))))
