"""Tests of ``fit`` (Alg. 1), the workspace, scale invariance, 3-D and bad input."""

from __future__ import annotations

import numpy as np
import numpy.testing as npt
import pytest
from lasa_demos import lasa_stacked
from tolerances import relative_difference

import stable_vf_ros
from stable_vf_ros import FitOptions, TrainingError, Workspace, fit
from stable_vf_ros.core.certificate import Certificate


def lasa_shape(name: str, n_demos: int = 3, every: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """Positions and velocities (mm, mm/s) of a LASA shape, goal at the origin."""
    return lasa_stacked(name, range(n_demos), every)


@pytest.fixture(scope='module')
def sshape() -> tuple[np.ndarray, np.ndarray]:
    return lasa_shape('Sshape')


@pytest.fixture(scope='module')
def sshape_model(sshape: tuple[np.ndarray, np.ndarray]) -> stable_vf_ros.StableVectorField:
    x, v = sshape
    # The paper's method: the quadratic candidate (its M figures, the dense check with P).
    return fit(x, v, np.zeros(2), certify=False, seed=0, frame_id='paper', units='mm',
               lyapunov='quadratic')


def spiral_3d(n: int = 300) -> tuple[np.ndarray, np.ndarray]:
    """A descending spiral into the origin, in metres."""
    t = np.linspace(0.0, 1.0, n)[:, None]
    x = 0.3 * np.hstack([np.cos(4 * t) * (1 - t), np.sin(4 * t) * (1 - t), 0.5 * (1 - t)])
    return x, np.gradient(x, t[:, 0], axis=0)


def dense_violations(model: stable_vf_ros.StableVectorField, n_points: int = 20_000) -> tuple[
        int, int]:
    """Counts of L-dot >= 0 (outside the excluded ball) and n.v > 0 on random points."""
    rng = np.random.default_rng(123)
    space = model.workspace
    inside = space.sample_interior(rng, n_points)
    offsets = inside - model.goal
    rate = np.sum((offsets @ model.lyapunov_matrix) * model.velocity(inside), axis=1)
    outside_ball = np.linalg.norm(offsets, axis=1) > model.report['exclusion_radius']
    border, normals = space.sample_border(rng, n_points)
    outward = np.sum(normals * model.velocity(border), axis=1)
    return int(np.count_nonzero(rate[outside_ball] >= 0)), int(np.count_nonzero(outward > 0))


def test_lasa_shape_is_learned_stably_with_a_complete_report(
        sshape: tuple[np.ndarray, np.ndarray],
        sshape_model: stable_vf_ros.StableVectorField) -> None:
    x, _ = sshape
    model, report = sshape_model, sshape_model.report
    assert report['S_over_Ns'] == 1.0
    assert report['convergence']['n_left_workspace'] == 0
    assert dense_violations(model) == (0, 0)
    npt.assert_allclose(model.velocity(model.goal), 0.0, atol=1e-9 * report['speed_scale'])
    eigenvalues = np.linalg.eigvals(model.jacobian(model.goal))
    assert np.all(eigenvalues.real < 0)
    assert report['E_tr'] < 0.3
    assert report['M_fitted'] <= report['M_identity']
    for key in ('n_U1', 'n_U2', 'iterations', 'timings', 'seed', 'options', 'certified'):
        assert key in report
    assert report['n_U1'] > 0 and report['n_U2'] > 0
    assert report['certified'] is False and model.certified is False
    assert (model.frame_id, model.units, model.axes) == ('paper', 'mm', ('x', 'y'))
    assert np.all(model.workspace.contains(x))


def test_same_data_in_millimetres_and_metres_gives_the_same_field(
        sshape: tuple[np.ndarray, np.ndarray],
        sshape_model: stable_vf_ros.StableVectorField) -> None:
    x, v = sshape
    in_metres = fit(x / 1000.0, v / 1000.0, np.zeros(2), certify=False, seed=0,
                    lyapunov='quadratic')
    probe = sshape_model.workspace.sample_interior(np.random.default_rng(4), 500)
    npt.assert_allclose(1000.0 * in_metres.velocity(probe / 1000.0),
                        sshape_model.velocity(probe),
                        rtol=1e-5, atol=1e-6 * sshape_model.report['speed_scale'])
    npt.assert_allclose(in_metres.lyapunov_matrix, sshape_model.lyapunov_matrix, rtol=1e-5,
                        atol=1e-8)
    # The same Alg. 1 choices in both units: measured the same (27, 27) under every
    # OPENBLAS_CORETYPE native/Haswell/SkylakeX/Sandybridge x OPENBLAS_NUM_THREADS 1/2
    # (test/benchmarks/numeric_spread.py), where the fields differ by at most 6.8e-9 relative.
    assert in_metres.report['n_U1'] == sshape_model.report['n_U1']
    assert in_metres.report['n_U2'] == sshape_model.report['n_U2']
    npt.assert_allclose(in_metres.workspace_low * 1000.0, sshape_model.workspace_low)


SEED_REPEAT_TOLERANCE = 1e-6
"""Largest allowed max |W_again - W| / max |W| of the output weights of a fit repeated with
its seed. Measured (test/benchmarks/numeric_spread.py, OPENBLAS_CORETYPE native/Haswell/SkylakeX/
Sandybridge x OPENBLAS_NUM_THREADS 1/2): 0 within one process in every setting, 1.6e-8 between
settings; 1e-6 is 60x the latter, while another seed draws another network (W differs by O(1))."""


def test_training_is_reproducible_from_the_seed(
        sshape: tuple[np.ndarray, np.ndarray],
        sshape_model: stable_vf_ros.StableVectorField) -> None:
    x, v = sshape
    again = fit(x, v, np.zeros(2), certify=False, seed=0, evaluation_starts=0,
                lyapunov='quadratic')
    # the same Alg. 1 choices (the same constraints) and the same weights up to rounding
    assert [again.report[key] for key in ('n_U1', 'n_U2', 'iterations')] == [
        sshape_model.report[key] for key in ('n_U1', 'n_U2', 'iterations')]
    # drawn from the seeded generator, no BLAS work: the same bits
    npt.assert_array_equal(again.elm.input_weights, sshape_model.elm.input_weights)
    assert relative_difference(again.elm.output_weights,
                               sshape_model.elm.output_weights) <= SEED_REPEAT_TOLERANCE
    other = fit(x, v, np.zeros(2), certify=False, seed=1, evaluation_starts=0,
                lyapunov='quadratic')
    assert not np.array_equal(other.elm.input_weights, sshape_model.elm.input_weights)


def test_three_dimensional_data() -> None:
    x, v = spiral_3d()
    model = fit(x, v, np.zeros(3), certify=False, seed=2, frame_id='base_link',
                goal_orientation=[0.0, 0.0, 0.0, 1.0])
    assert model.n_dims == 3
    assert model.axes == ('x', 'y', 'z')
    assert model.report['S_over_Ns'] == 1.0
    assert dense_violations(model, 5_000) == (0, 0)
    npt.assert_array_equal(model.goal_orientation, [0.0, 0.0, 0.0, 1.0])


def test_given_workspace_is_used() -> None:
    x, v = spiral_3d()
    space = Workspace([-0.5, -0.5, -0.2], [0.5, 0.5, 0.4])
    model = fit(x, v, np.zeros(3), workspace=space, certify=False, evaluation_starts=0)
    npt.assert_array_equal(model.workspace_low, space.low)
    npt.assert_array_equal(model.workspace_high, space.high)


def test_certificate_is_attached_and_decides_certified(
        sshape: tuple[np.ndarray, np.ndarray]) -> None:
    x, v = sshape
    model = fit(x, v, np.zeros(2), seed=0, certify=True, evaluation_starts=0,
                dense_check_points=20_000)
    assert isinstance(model.certificate, Certificate)
    # the S-shape at the defaults is provable: the proof went through for this very field
    assert model.certified, model.certificate_statement()
    assert model.certificate is not None and model.certificate.certified is True
    assert model.certificate.field_digest == model.field_digest()
    assert model.certificate.statement.startswith('certified')
    assert model.report['certified'] is True
    assert 'dense_check' in model.report
    assert model.report['dense_check']['lyapunov_violations'] == 0


def bad_case(name: str) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict]:
    x, v = spiral_3d(60)
    goal = np.zeros(3)
    cases = {
        'too few': (x[:5], v[:5], goal, {}),
        'nan': (np.where(np.arange(60)[:, None] == 3, np.nan, x), v, goal, {}),
        'inf velocity': (x, np.where(np.arange(60)[:, None] == 7, np.inf, v), goal, {}),
        'zero velocity': (x, np.zeros_like(v), goal, {}),
        'goal outside': (x, v, goal, {'workspace': Workspace([0.01, -1, -1], [1, 1, 1])}),
        'goal dimension': (x, v, np.zeros(2), {}),
        'v dimension': (x, v[:, :2], goal, {}),
        'workspace dimension': (x, v, goal, {'workspace': Workspace([-1, -1], [1, 1])}),
        'unknown option': (x, v, goal, {'hidden_nurons': 10}),
        'bad option': (x, v, goal, {'regularization': -1.0}),
        'infeasible': (x, v, goal, {'hidden_neurons': 1}),
        'axes': (x, v, goal, {'axes': ('x', 'y')}),
        'orientation': (x, v, goal, {'goal_orientation': [0.0, 0.0, 0.0, 0.0]}),
    }
    return cases[name]


@pytest.mark.parametrize(('name', 'message'), [
    ('too few', 'too few samples'), ('nan', 'x contains 3 NaN/inf'),
    ('inf velocity', 'v contains 3 NaN/inf'), ('zero velocity', 'all velocities are zero'),
    ('goal outside', 'goal .* not strictly inside the workspace'),
    ('goal dimension', r'goal must have shape \(3,\)'), ('v dimension', 'v must have the shape'),
    ('workspace dimension', 'workspace is 2-D'), ('unknown option', 'unknown fit option'),
    ('bad option', 'regularization must be a positive'), ('infeasible', 'infeasible'),
    ('axes', 'axes must be 3 distinct names'), ('orientation', 'non-zero finite quaternion'),
])
def test_bad_input_raises_training_error(name: str, message: str) -> None:
    x, v, goal, kwargs = bad_case(name)
    with pytest.raises(TrainingError, match=message):
        fit(x, v, goal, certify=False, evaluation_starts=0, **kwargs)


def test_iteration_cap_names_the_failing_constraint(
        sshape: tuple[np.ndarray, np.ndarray]) -> None:
    x, v = sshape
    with pytest.raises(TrainingError, match=r'did not converge in 1 iterations: .*violate'):
        fit(x, v, np.zeros(2), certify=False, max_iterations=1, violators_per_iteration=1,
            lyapunov='quadratic')


def test_fit_options_defaults_are_the_documented_ones() -> None:
    options = FitOptions()
    assert options.hidden_neurons == 100
    assert options.n_candidates == 1000
    assert options.success_fraction == 1.0
    assert TrainingError.__mro__[1] is ValueError


def test_workspace_around_data_and_border_sampling() -> None:
    x = np.array([[0.0, 0.0, 0.0], [4.0, 1.0, 0.0]])
    space = Workspace.around(x, np.array([1.0, 0.5, 0.0]), margin=0.1)
    npt.assert_allclose(space.low, [-0.4, -0.4, -0.4])  # flat z still gets a width
    npt.assert_allclose(space.high, [4.4, 1.4, 0.4])
    npt.assert_allclose(space.diagonal, np.linalg.norm([4.8, 1.8, 0.8]))
    rng = np.random.default_rng(0)
    points, normals = space.sample_border(rng, 40_000)
    npt.assert_allclose(np.linalg.norm(normals, axis=1), 1.0)
    on_face = np.isclose(points, np.where(normals > 0, space.high, space.low))
    assert np.all(np.sum(on_face & (normals != 0), axis=1) == 1)
    assert np.all(space.contains(points, tolerance=1e-12))
    # Uniform over the surface: each face gets its share of the total area.
    dims = np.argmax(np.abs(normals), axis=1)
    areas = space.face_areas().reshape(-1, 2).sum(axis=1)
    npt.assert_allclose(np.bincount(dims, minlength=3) / 40_000, areas / areas.sum(), atol=0.01)
    inside = space.sample_interior(rng, 1000)
    assert np.all(space.contains(inside))
    with pytest.raises(ValueError, match='low < high'):
        Workspace([0.0, 1.0], [1.0, 1.0])


def test_reproduction_score_prefers_the_field_that_follows_the_demonstrations() -> None:
    from stable_vf_ros.core.training import reproduction_score

    t = np.linspace(0.0, 1.0, 100)[:, None]
    runs = [np.hstack([(1.0 - t) * 2.0, (1.0 - t) * offset]) for offset in (0.5, 1.0)]
    x = np.vstack(runs)
    v = np.vstack([np.gradient(run, t[:, 0], axis=0) for run in runs])
    straight = reproduction_score(lambda p: -2.0 * p, x, v)
    rotation = np.array([[0.0, -1.0], [1.0, 0.0]])
    spiral = reproduction_score(lambda p: -2.0 * p + 4.0 * p @ rotation.T, x, v)
    assert 3.0 * straight < spiral
    # in other units the score scales with them
    npt.assert_allclose(reproduction_score(lambda p: -2.0 * p, x * 1000.0, v * 1000.0),
                        straight * 1000.0, rtol=1e-6, atol=1e-9)


def test_the_reproduction_score_reproduces_only_the_longest_runs_of_noisy_data() -> None:
    """Noise can split a recording into thousands of runs; the score takes the longest 32."""
    from stable_vf_ros.core.training import (
        VALIDATION_MAX_RUNS,
        VALIDATION_START,
        reproduction_score,
    )

    rng = np.random.default_rng(0)
    t = np.linspace(0.0, 1.0, 400)[:, None]
    long_runs = [np.hstack([1.0 - t, 0.5 * (1.0 - t)]) * (1.0 + 0.1 * k) for k in range(3)]
    short_runs = [rng.uniform(0.2, 1.0, 2) + np.outer(np.arange(3), [0.01, 0.0])
                  for _ in range(200)]
    positions = np.vstack(long_runs + short_runs)
    # every run moves along its own steps: velocities are the forward differences
    velocities = np.vstack([np.vstack([np.diff(run, axis=0), np.diff(run, axis=0)[-1:]])
                            for run in long_runs + short_runs])
    batches = []

    def field(points: np.ndarray) -> np.ndarray:
        batches.append(points.copy())
        return -points

    score = reproduction_score(field, positions, velocities)
    assert np.isfinite(score) and score >= 0
    assert {len(batch) for batch in batches} == {VALIDATION_MAX_RUNS}
    # the long runs are among those reproduced, from their 20th sample
    for run in long_runs:
        assert np.min(np.linalg.norm(batches[0] - run[VALIDATION_START], axis=1)) == 0.0


def test_an_explicit_neural_candidate_that_alg1_cannot_satisfy_points_to_auto() -> None:
    """BendedLine with the neural candidate's default (tube) options: Alg. 1 cannot satisfy
    it (100 iterations on seeds 0-9 in the benchmark; 30 here, to keep the test short); the
    error says so and names auto."""
    x, v = lasa_stacked('BendedLine')
    with pytest.raises(TrainingError, match=r"Alg\. 1 did not converge.*candidate 'neural'.*"
                                            r"lyapunov='auto'"):
        fit(x, v, np.zeros(2), seed=0, lyapunov='neural', evaluation_starts=0,
            max_iterations=30)
