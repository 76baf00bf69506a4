"""Tests of the extreme learning machine and its ridge read-out (Eq. 3, Eq. 4)."""

from __future__ import annotations

import numpy as np
import numpy.testing as npt
import pytest

from stable_vf_ros.core.elm import ExtremeLearningMachine, ridge_readout
from stable_vf_ros.core.workspace import Workspace


def make_elm(n_dims: int = 2, n_hidden: int = 30, seed: int = 0,
             scale: float = 1.0) -> ExtremeLearningMachine:
    """An ELM on a non-square workspace with random read-out weights."""
    rng = np.random.default_rng(seed)
    low = scale * np.arange(1.0, n_dims + 1.0) * -1.0
    high = scale * np.arange(2.0, n_dims + 2.0)
    elm = ExtremeLearningMachine.initialize(Workspace(low, high), n_hidden, rng,
                                            input_gain=3.0, output_scale=2.5 * scale)
    elm.output_weights = rng.normal(size=(n_dims, n_hidden))
    return elm


@pytest.mark.parametrize('n_dims', [1, 2, 3, 7])
def test_shapes_and_activation_range(n_dims: int) -> None:
    elm = make_elm(n_dims)
    x = np.random.default_rng(1).normal(size=(5, n_dims))
    hidden = elm.hidden(x)
    assert hidden.shape == (5, elm.n_hidden)
    assert np.all((hidden > 0) & (hidden < 1))
    assert elm.velocity(x).shape == (5, n_dims)
    assert elm.jacobian(x).shape == (5, n_dims, n_dims)
    assert elm.hidden_jacobian(x).shape == (5, elm.n_hidden, n_dims)


def test_hidden_is_the_logistic_sigmoid() -> None:
    elm = make_elm()
    x = np.random.default_rng(2).normal(size=(7, 2))
    z = (x - elm.input_offset) / elm.input_scale
    expected = 1.0 / (1.0 + np.exp(-(z @ elm.input_weights.T + elm.biases)))
    npt.assert_allclose(elm.hidden(x), expected, rtol=1e-13, atol=1e-15)


def test_normalisation_is_isotropic_and_maps_workspace_into_unit_cube() -> None:
    space = Workspace([-3.0, 10.0], [5.0, 12.0])
    elm = ExtremeLearningMachine.initialize(space, 10, np.random.default_rng(0),
                                            input_gain=1.0, output_scale=1.0)
    corners = np.array([[-3.0, 10.0], [5.0, 12.0], [-3.0, 12.0]])
    z = elm.normalise(corners)
    assert np.all(np.abs(z) <= 1.0 + 1e-12)
    npt.assert_allclose(np.abs(z[:, 0]), 1.0)  # the long side spans [-1, 1] ...
    npt.assert_allclose(np.abs(z[:, 1]), 0.25)  # ... and the short one keeps its aspect ratio


def test_jacobian_matches_finite_differences() -> None:
    elm = make_elm(3)
    x = np.random.default_rng(3).uniform(-1, 2, size=(4, 3))
    step = 1e-6
    numeric = np.stack([(elm.velocity(x + step * e) - elm.velocity(x - step * e)) / (2 * step)
                        for e in np.eye(3)], axis=-1)
    npt.assert_allclose(elm.jacobian(x), numeric, rtol=1e-6, atol=1e-7)


def test_affine_form_reproduces_the_network_in_original_units() -> None:
    elm = make_elm(3, scale=1000.0)
    a_matrix, b_vector, c_matrix = elm.affine_form()
    x = np.random.default_rng(4).uniform(-1000, 2000, size=(6, 3))
    direct = (c_matrix @ (1.0 / (1.0 + np.exp(-(a_matrix @ x.T + b_vector[:, None]))))).T
    npt.assert_allclose(direct, elm.velocity(x), rtol=1e-12, atol=1e-9)


def test_same_seed_same_network_and_the_gain_scales_weights() -> None:
    space = Workspace([0.0, 0.0], [1.0, 1.0])
    first = ExtremeLearningMachine.initialize(space, 20, np.random.default_rng(7),
                                              input_gain=1.0, output_scale=1.0)
    again = ExtremeLearningMachine.initialize(space, 20, np.random.default_rng(7),
                                              input_gain=1.0, output_scale=1.0)
    steeper = ExtremeLearningMachine.initialize(space, 20, np.random.default_rng(7),
                                                input_gain=4.0, output_scale=1.0)
    npt.assert_array_equal(first.input_weights, again.input_weights)
    npt.assert_array_equal(first.biases, again.biases)
    npt.assert_allclose(steeper.input_weights, 4.0 * first.input_weights)
    assert np.all(np.abs(first.input_weights) <= 1.0)


def test_ridge_readout_is_equation_4_and_fits_a_smooth_field() -> None:
    elm = make_elm(2, n_hidden=60)
    rng = np.random.default_rng(5)
    x = rng.uniform(-1, 3, size=(400, 2))
    targets = np.column_stack([np.sin(x[:, 0]), x[:, 0] * x[:, 1] / 4])
    hidden = elm.hidden(x)
    weights = ridge_readout(hidden, targets, 1e-6)
    expected = np.linalg.solve(hidden.T @ hidden + 1e-6 * np.eye(60), hidden.T @ targets).T
    npt.assert_allclose(weights, expected, rtol=1e-6, atol=1e-6)
    residual = hidden @ weights.T - targets
    assert np.sqrt(np.mean(residual**2)) < 0.05 * np.sqrt(np.mean(targets**2))
