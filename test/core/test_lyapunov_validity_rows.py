"""The neural LP's optional validity rows, the envelope radius and auto's candidate screen."""

from __future__ import annotations

import numpy as np
import numpy.testing as npt
import pytest

from stable_vf_ros import FitOptions, TrainingError, Workspace
from stable_vf_ros.core.lyapunov import NeuralLyapunov, fit_neural_lyapunov
from stable_vf_ros.core.lyapunov.neural import envelope_radius, reference_directions, remaining_arc
from stable_vf_ros.core.training import _screen_candidate


def outward_demos() -> tuple[np.ndarray, np.ndarray]:
    """Two demonstrations that first move away from the goal, then bend back to it."""
    t = np.linspace(0.0, 1.0, 120)[:, None]
    positions, velocities = [], []
    for offset in (0.0, 0.15):
        angle = np.pi * (1.0 - t)
        radius = (0.5 + offset) * np.sin(np.pi * t) + 0.2 * (1 - t)
        p = np.hstack([radius * np.cos(angle), radius * np.sin(angle)])
        positions.append(p)
        velocities.append(np.gradient(p, t[:, 0], axis=0))
    return np.vstack(positions), np.vstack(velocities)


def test_envelope_radius_is_non_increasing_per_demonstration() -> None:
    x, v = outward_demos()
    rho = envelope_radius(x, v, np.zeros(2))
    radius = np.linalg.norm(x, axis=1)
    assert np.all(rho >= radius - 1e-12)
    for part in (rho[:120], rho[120:]):
        assert np.all(np.diff(part) <= 1e-12)
    straight = np.linspace([1.0, 0.0], [0.0, 0.0], 50)
    npt.assert_allclose(envelope_radius(straight, -np.ones_like(straight) * [1, 0],
                                        np.zeros(2)), np.linalg.norm(straight, axis=1),
                        atol=1e-12)


def test_validity_rows_hold_on_the_grid() -> None:
    x, v = outward_demos()
    space = Workspace.around(x, np.zeros(2), 0.1)
    candidate, info = fit_neural_lyapunov(x, v, np.zeros(2), space.low, space.high, seed=0,
                                          value_bounds=(0.05, 8.0), border_alignment=0.25,
                                          envelope_weight=1.0)
    assert not info['lp_infeasible'] and not info['fallback_to_radial']
    scale = float(np.max(np.maximum(-space.low, space.high)))
    axes = [np.linspace(lo, hi, 25) for lo, hi in zip(space.low, space.high, strict=True)]
    grid = np.stack(np.meshgrid(*axes, indexing='ij'), -1).reshape(-1, 2)
    grid = grid[np.linalg.norm(grid, axis=1) > 1e-9]
    ratio = candidate.value(grid) / np.sum(grid**2, axis=1)
    assert ratio.min() >= 0.05 - 1e-6 and ratio.max() <= 8.0 + 1e-6
    assert _screen_candidate(candidate, space) == ''
    assert scale > 0


def test_screen_names_a_negative_candidate() -> None:
    space = Workspace(np.array([-1.0, -1.0]), np.array([1.0, 1.0]))
    # a deep negative bump away from the goal: L < 0 there
    bad = NeuralLyapunov(np.array([[20.0, 0.0]]), np.array([-14.0]), np.array([-40.0]),
                         np.zeros(2))
    assert 'L <= 0' in _screen_candidate(bad, space)
    assert _screen_candidate(NeuralLyapunov(np.zeros((1, 2)), np.zeros(1), np.zeros(1),
                                            np.zeros(2)), space) == ''


def test_value_bounds_option_is_validated() -> None:
    with pytest.raises(TrainingError, match='lyapunov_value_bounds'):
        FitOptions(lyapunov_value_bounds=(0.5, 0.9))
    with pytest.raises(TrainingError, match='border_alignment'):
        FitOptions(lyapunov_border_alignment=1.5)


def test_reference_directions_descend_the_cost_to_go() -> None:
    x, v = outward_demos()
    speed = np.linalg.norm(v, axis=1)
    u_demo, d_demo = x, v / speed[:, None]
    arc = remaining_arc(x, v)
    assert arc[0] > arc[60] > arc[119] == 0.0 and arc[120] > 0.0
    rng = np.random.default_rng(3)
    u = rng.uniform(-1.0, 1.0, (400, 2))
    cost = 3.0

    def to_go(points: np.ndarray) -> np.ndarray:
        distance = np.linalg.norm(points[:, None, :] - u_demo[None, :, :], axis=2)
        return np.minimum(cost * np.linalg.norm(points, axis=1),
                          np.min(cost * distance + arc, axis=1))

    exact = reference_directions(u, u_demo, d_demo, arc, cost, blend=0.0)
    npt.assert_allclose(np.linalg.norm(exact, axis=1), 1.0, rtol=1e-12)
    # without the blend a small step lowers T everywhere (a descent flow of one function) ...
    assert np.all(to_go(u + 1e-3 * exact) < to_go(u) - 0.9e-3 * cost)
    # ... and with it (along the demonstration near it) almost everywhere on sampled data
    flow = reference_directions(u, u_demo, d_demo, arc, cost)
    assert np.mean(to_go(u + 1e-3 * flow) < to_go(u)) > 0.95


def test_reference_rows_give_a_valid_candidate_that_follows_outward_data() -> None:
    x, v = outward_demos()
    space = Workspace.around(x, np.zeros(2), 0.1)
    candidate, info = fit_neural_lyapunov(x, v, np.zeros(2), space.low, space.high, seed=0,
                                          reference_cost=3.0, positivity=0.1,
                                          soft_fallback=False)
    assert info['shape_rows_hard'] and not info['fallback_to_radial']
    assert _screen_candidate(candidate, space) == ''
    radial = np.sum(x * v, axis=1)
    assert np.mean(radial > 0) > 0.3  # the data do move away from the goal
    assert info['violating_fraction'] < 0.2
    assert info['violation_fitted'] < 0.5 * info['violation_identity']


def test_reference_options_are_validated() -> None:
    with pytest.raises(TrainingError, match='lyapunov_reference_cost'):
        FitOptions(lyapunov_reference_cost=-1.0)
    with pytest.raises(TrainingError, match='lyapunov_refinements'):
        FitOptions(lyapunov_refinements=-1)
