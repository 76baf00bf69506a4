"""Tube samples of the read-out's regression: geometry, targets, effect on a fit."""

from __future__ import annotations

import numpy as np
import numpy.testing as npt
import pytest
from lasa_demos import lasa_demos, lasa_stacked
from scipy.spatial.distance import cdist

from stable_vf_ros import TrainingError, Workspace, fit
from stable_vf_ros.core.evaluation import euler_reproduction, fidelity
from stable_vf_ros.core.tube import pairwise_distances, tube_samples


def arc_demonstrations(n_demos: int = 3, n_points: int = 200) -> tuple[np.ndarray, np.ndarray]:
    """Quarter circles of radius 1, 1.05, ... around (-r, 0), ending at rest at the origin."""
    t = np.linspace(0.0, 1.0, n_points)[:, None]
    angle = 0.5 * np.pi * (1.0 - t) ** 2
    positions, velocities = [], []
    for k in range(n_demos):
        radius = 1.0 + 0.05 * k
        positions.append(radius * np.hstack([np.cos(angle) - 1.0, np.sin(angle)]))
        velocities.append(radius * np.pi * (1.0 - t) * np.hstack([np.sin(angle),
                                                                  -np.cos(angle)]))
    return np.vstack(positions), np.vstack(velocities)


def test_pairwise_distances_match_scipy() -> None:
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=(37, 3)), rng.normal(size=(11, 3))
    npt.assert_allclose(pairwise_distances(a, b), cdist(a, b), rtol=1e-12, atol=1e-12)


def test_samples_lie_across_the_demonstrations_and_return_to_them() -> None:
    x, v = arc_demonstrations()
    space = Workspace.around(x, np.zeros(2))
    radius, pull = 0.2, 1.5
    points, targets = tube_samples(x, v, space, 3000, radius, pull, np.random.default_rng(1))
    assert 0 < len(points) <= 3000 and points.shape == targets.shape
    assert np.all(space.contains(points))
    scale = 0.5 * float(np.max(space.extent))
    distances = pairwise_distances(points, x)
    nearest = np.argmin(distances, axis=1)
    assert distances.min(axis=1).max() <= radius * scale * (1 + 1e-12)
    # spread across the demonstrations, not along them: offsets reach most of the radius
    assert np.quantile(distances.min(axis=1), 0.9) > 0.5 * radius * scale
    back = x[nearest] - points
    expected = v[nearest] + pull * np.linalg.norm(v[nearest], axis=1)[:, None] * back / (
        radius * scale)
    npt.assert_allclose(targets, expected, rtol=1e-12, atol=1e-12)
    # the return component points at the nearest demonstrated point
    assert np.all(np.sum((targets - v[nearest]) * back, axis=1) >= 0)


def test_samples_are_seeded_and_none_without_motion() -> None:
    x, v = arc_demonstrations(1)
    space = Workspace.around(x, np.zeros(2))
    first = tube_samples(x, v, space, 100, 0.1, 1.0, np.random.default_rng(4))
    second = tube_samples(x, v, space, 100, 0.1, 1.0, np.random.default_rng(4))
    npt.assert_array_equal(first[0], second[0])
    still, targets = tube_samples(x, np.zeros_like(v), space, 100, 0.1, 1.0,
                                  np.random.default_rng(4))
    assert still.shape == targets.shape == (0, 2)
    line = Workspace.around(x[:, :1], np.zeros(1))
    across, _ = tube_samples(x[:, :1], v[:, :1], line, 100, 0.1, 1.0, np.random.default_rng(4))
    assert across.shape == (0, 1)  # 1-D: nothing lies across a demonstration


def test_numpy_numbers_are_accepted_as_tube_options() -> None:
    from stable_vf_ros import FitOptions

    options = FitOptions(tube_samples=np.int64(10), tube_radius=np.float32(0.5))
    assert options.tube_samples == 10


def test_a_fit_with_tube_samples_pulls_back_to_the_demonstrations() -> None:
    """Off the demonstrated arcs, the field heads back towards them; still certified."""
    x, v = arc_demonstrations()
    kwargs = {'seed': 0, 'evaluation_starts': 0, 'lyapunov': 'quadratic'}
    with_tube = fit(x, v, np.zeros(2), tube_samples=1000, tube_pull=1.0, **kwargs)
    assert with_tube.certified, with_tube.certificate_statement()
    assert with_tube.report['n_tube_samples'] > 900
    plain = fit(x, v, np.zeros(2), **kwargs)
    assert plain.report['n_tube_samples'] == 0
    # points 0.1 outside the outermost arc, away from its ends: the radial velocity
    angle = np.linspace(0.15, 0.35, 9) * np.pi
    outer = 1.1 + 0.1
    probe = np.stack([outer * np.cos(angle) - 1.1, outer * np.sin(angle)], 1)
    centre = np.array([-1.1, 0.0])

    def inward(model: object) -> np.ndarray:
        radial = (probe - centre) / np.linalg.norm(probe - centre, axis=1)[:, None]
        return -np.sum(model.velocity(probe) * radial, axis=1)  # type: ignore[attr-defined]

    # measured: 1.1-1.5 with the tube, 0.3-0.4 (the quadratic candidate's pull) without
    assert np.all(inward(with_tube) > inward(plain) + 0.4)


@pytest.mark.parametrize('options', [{'tube_samples': -1}, {'tube_samples': 2.5},
                                     {'tube_samples': True}, {'tube_samples': 10**9},
                                     {'tube_radius': 0.0}, {'tube_radius': 1.5},
                                     {'tube_radius': '0.5'}, {'tube_pull': -0.1},
                                     {'tube_pull': float('inf')}, {'tube_weight': 0.0},
                                     {'tube_weight': float('nan')}])
def test_bad_tube_options_are_refused_by_name(options: dict[str, float]) -> None:
    x, v = arc_demonstrations(1)
    with pytest.raises(TrainingError, match='tube_'):
        fit(x, v, np.zeros(2), **options)


def test_snake_follows_its_held_out_demonstrations_thanks_to_the_tube() -> None:
    """Snake's held-out starts lie beside the training ones: without tube samples the
    reproduction slips onto the opposite branch (3371 mm, seed 0); with auto's default it
    follows (1980 mm)."""
    x, v = lasa_stacked('Snake')
    held_out = [p for p, _ in lasa_demos('Snake', (4, 5, 6))]

    def held_out_dtwd(**options: int) -> float:
        model = fit(x, v, np.zeros(2), seed=0, evaluation_starts=0, **options)
        assert model.certified, model.certificate_statement()
        paths = euler_reproduction(model.velocity, np.stack([demo[20] for demo in held_out]))
        return float(np.mean([fidelity(paths[k], demo)['dtwd']
                              for k, demo in enumerate(held_out)]))

    default = held_out_dtwd()
    assert default < 2500.0
    assert held_out_dtwd(tube_samples=0) > default + 500.0


def test_nearest_points_match_the_full_distance_matrix_in_chunks(
        monkeypatch: pytest.MonkeyPatch) -> None:
    import stable_vf_ros.core.tube as tube

    rng = np.random.default_rng(2)
    a, b = rng.normal(size=(53, 2)), rng.normal(size=(17, 2))
    b[5] = b[3]  # a tie: the first index wins, as argmin over the whole matrix
    full = cdist(a, b)
    monkeypatch.setattr(tube, 'NEAREST_CHUNK_ENTRIES', 40)  # chunks of 2 rows
    index, distance = tube.nearest_points(a, b)
    npt.assert_array_equal(index, np.argmin(full, axis=1))
    npt.assert_allclose(distance, full.min(axis=1), rtol=1e-12, atol=1e-12)
    assert not np.any(index == 5)
