"""The run-time safety filter: exact projection, the proof's conditions in 7-D, the fit that
uses it where the grid cannot close, and its place in the model file."""

from __future__ import annotations

import json
import pathlib

import daqp
import numpy as np
import numpy.testing as npt
import pytest

from stable_vf_ros import ModelFileError, TrainingError, fit, load_model
from stable_vf_ros.core.integrate import rollout
from stable_vf_ros.core.lyapunov import NeuralLyapunov, WsaqfLyapunov
from stable_vf_ros.core.model import _checksum
from stable_vf_ros.core.safety import (
    FusedFilter,
    SafetyFilter,
    SafetyFilterError,
    WsaqfFusedFilter,
    _project,
    design_filter,
)
from stable_vf_ros.core.training import AUTO_FILTER_STAGES

RNG_SEED = 20261216


def random_filter(rng: np.random.Generator, n_dims: int, field) -> SafetyFilter:
    """A filter on a random box around a random goal with a random P (condition ~ 10)."""
    basis, _ = np.linalg.qr(rng.normal(size=(n_dims, n_dims)))
    matrix = basis @ np.diag(rng.uniform(0.1, 1.0, n_dims)) @ basis.T
    low, high = -rng.uniform(0.5, 2.0, n_dims), rng.uniform(0.5, 2.0, n_dims)
    goal = rng.uniform(0.5 * low, 0.5 * high)
    return SafetyFilter(P=matrix, goal=goal, low=low, high=high, decay_rate=0.3, barrier_rate=2.0,
                        goal_velocity=field(goal[None])[0])


def hostile_field(n_dims: int, rng: np.random.Generator):
    """A smooth field that rotates, pushes outward in places and does not vanish anywhere
    near the goal: the filter has work to do, but not everywhere."""
    skew = rng.normal(size=(n_dims, n_dims))
    skew = skew - skew.T
    push = rng.normal(scale=0.3, size=n_dims)

    def field(x: np.ndarray) -> np.ndarray:
        return -0.5 * x + 0.7 * x @ skew.T + push + 0.5 * np.sin(3.0 * x)

    return field


def test_the_projection_is_exact_against_a_second_solver() -> None:
    rng = np.random.default_rng(RNG_SEED)
    for n_dims in range(1, 8):
        n = 300
        v = rng.normal(scale=3.0, size=(n, n_dims))
        g = rng.normal(size=(n, n_dims))
        g[: n // 10, 0] = 0.0  # zero gradient components: no breakpoint on that axis
        lo, hi = -rng.uniform(0, 2, (n, n_dims)), rng.uniform(0, 2, (n, n_dims))
        c = np.einsum('ij,ij->i', g, np.where(g > 0, lo, hi)) + rng.uniform(0, 2, n)
        projected = _project(v, g, c, lo, hi)
        for i in range(n):
            rows = np.ascontiguousarray(np.vstack([np.eye(n_dims), g[i][None]]))
            x, _, exitflag, _ = daqp.solve(
                np.eye(n_dims), -v[i], rows, np.append(hi[i], c[i]), np.append(lo[i], -1e30),
                np.zeros(n_dims + 1, dtype=np.int32))
            assert exitflag == 1
            npt.assert_allclose(projected[i], x, atol=1e-9)
        assert np.all(np.einsum('ij,ij->i', g, projected) <= c + 1e-12)
        assert np.all((projected >= lo) & (projected <= hi))


@pytest.mark.parametrize('n_dims', [2, 7])
def test_the_filtered_field_meets_every_condition_of_the_proof(n_dims: int) -> None:
    rng = np.random.default_rng([RNG_SEED, n_dims])
    field = hostile_field(n_dims, rng)
    safety = random_filter(rng, n_dims, field)
    x = rng.uniform(safety.low, safety.high, (50_000, n_dims))
    safe = safety.apply(x, field(x))
    error = x - safety.goal
    value = 0.5 * np.einsum('ij,ij->i', error @ safety.P, error)
    decrease = np.einsum('ij,ij->i', error @ safety.P, safe)
    assert np.all(decrease <= -safety.decay_rate * value + 1e-12)
    # The proof's witness -gamma e meets every row wherever x is.
    witness = -safety.barrier_rate * error
    assert np.all(np.einsum('ij,ij->i', error @ safety.P, witness)
                  <= -safety.decay_rate * value)
    assert np.all(witness >= -safety.barrier_rate * (x - safety.low) - 1e-12)
    assert np.all(witness <= safety.barrier_rate * (safety.high - x) + 1e-12)
    # On every face the field points inward or along it.
    for k in range(n_dims):
        for side, outward in ((safety.low[k], -1.0), (safety.high[k], 1.0)):
            on_face = x.copy()
            on_face[:, k] = side
            velocity = safety.apply(on_face, field(on_face))
            assert np.all(outward * velocity[:, k] <= 0.0)
    # It vanishes at x* and nowhere else.
    npt.assert_allclose(safety.apply(safety.goal[None], field(safety.goal[None]))[0], 0.0,
                        atol=1e-12)
    assert np.all(np.linalg.norm(safe, axis=1) > 0)


@pytest.mark.parametrize(('candidate', 'n_dims', 'seed'), [
    ('quadratic', 2, 12), ('quadratic', 7, 17), ('wsaqf', 3, 33), ('wsaqf', 7, 37)])
def test_the_fused_one_point_path_is_the_same_function(candidate: str, n_dims: int,
                                                       seed: int) -> None:
    rng = np.random.default_rng([RNG_SEED, seed])
    n_hidden = 30
    c_matrix = rng.normal(size=(n_dims, n_hidden))
    c_offset = rng.normal(size=n_dims)

    def readout(hidden: np.ndarray) -> np.ndarray:
        return hidden @ c_matrix.T + c_offset

    # The goal velocity must be the read-out at x*: take hidden(x*) = 0.
    make_filter, fused_type = ((random_filter, FusedFilter) if candidate == 'quadratic'
                               else (wsaqf_filter, WsaqfFusedFilter))
    safety = make_filter(rng, n_dims, lambda goal: readout(np.zeros((1, n_hidden))))
    fused = fused_type(safety, c_matrix, c_offset)
    hidden = rng.uniform(-0.3, 0.3, (2000, n_hidden))
    points = rng.uniform(safety.low, safety.high, (2000, n_dims))
    expected = safety.apply(points, readout(hidden))
    active = 0
    for k in range(len(points)):
        fused.hidden[:] = hidden[k]
        npt.assert_allclose(fused(points[k]), expected[k], atol=1e-12)
        active += not np.allclose(expected[k], readout(hidden[k:k + 1])[0]
                                  - safety.goal_velocity)
    assert 0 < active < len(points)  # both branches ran


def test_the_filtered_field_is_continuous_across_where_rows_switch_on() -> None:
    rng = np.random.default_rng([RNG_SEED, 1])
    n_dims = 7
    field = hostile_field(n_dims, rng)
    safety = random_filter(rng, n_dims, field)
    switches = 0
    for _ in range(20):
        start, end = rng.uniform(safety.low, safety.high, (2, n_dims))
        t = np.linspace(0.0, 1.0, 20_001)
        x = start + t[:, None] * (end - start)
        v = field(x)
        safe = safety.apply(x, v)
        active = np.linalg.norm(safe - (v - safety.goal_velocity), axis=1) > 1e-12
        switches += int(np.count_nonzero(active[1:] != active[:-1]))
        step = np.linalg.norm(x[1] - x[0])
        jumps = np.linalg.norm(np.diff(safe, axis=0), axis=1)
        # Lipschitz-like: neighbours 1e-4 of the segment apart differ by O(step).
        assert jumps.max() < 200.0 * step
    assert switches > 10  # the segments did cross switching surfaces
    # Near x* the field goes to zero with the distance.
    direction = rng.normal(size=n_dims)
    for radius in (1e-2, 1e-4, 1e-6):
        point = safety.goal + radius * direction / np.linalg.norm(direction)
        assert np.linalg.norm(safety.apply(point[None], field(point[None]))) < 50 * radius


def test_every_start_stays_in_omega_and_converges_under_the_filter() -> None:
    rng = np.random.default_rng([RNG_SEED, 2])
    n_dims = 7
    field = hostile_field(n_dims, rng)
    safety = random_filter(rng, n_dims, field)
    starts = rng.uniform(safety.low, safety.high, (40, n_dims))
    paths = rollout(lambda x: safety.apply(x, field(x)), starts, dt=0.01, n_steps=4000)
    assert np.all(paths >= safety.low - 1e-9) and np.all(paths <= safety.high + 1e-9)
    error = paths - safety.goal
    value = 0.5 * np.einsum('...i,ij,...j->...', error, safety.P, error)
    # L(t) <= L(0) exp(-kappa t), up to the integrator's error.
    bound = value[0] * np.exp(-safety.decay_rate * 0.01 * np.arange(value.shape[0]))[:, None]
    assert np.all(value <= bound * 1.001 + 1e-12)
    assert np.all(np.linalg.norm(error[-1], axis=1) < 1e-2 * np.linalg.norm(error[0], axis=1))


@pytest.mark.parametrize(('change', 'message'), [
    ({'decay_rate': 0.0}, 'decay_rate must be > 0'),
    ({'barrier_rate': 0.1}, 'barrier_rate must exceed'),
    ({'goal': np.array([5.0, 0.0])}, 'strictly inside'),
    ({'P': -np.eye(2)}, 'not positive definite'),
    ({'goal_velocity': np.array([np.nan, 0.0])}, 'goal_velocity'),
])
def test_parameters_that_give_no_proof_are_refused(change: dict, message: str) -> None:
    values = {'P': np.eye(2), 'goal': np.zeros(2), 'low': -np.ones(2), 'high': np.ones(2),
              'decay_rate': 0.5, 'barrier_rate': 1.0, 'goal_velocity': np.zeros(2)}
    values.update(change)
    with pytest.raises(SafetyFilterError, match=message):
        SafetyFilter(**values)


def test_the_designed_rates_leave_a_good_field_alone() -> None:
    rng = np.random.default_rng([RNG_SEED, 3])
    low, high, goal = -np.ones(3), np.ones(3), np.zeros(3)

    def field(x: np.ndarray) -> np.ndarray:
        return -x

    points = rng.uniform(low, high, (5000, 3))
    safety = design_filter(np.eye(3), goal, low, high, field, points)
    assert 0 < safety.decay_rate < 2 * safety.barrier_rate
    activity = safety.activity(points, field(points))
    assert activity['active'] == 0
    npt.assert_allclose(safety.apply(points, field(points)), field(points))


# ----------------------------------------------------------------------------------- fitting
def reaches(n_dims: int, seed: int = 4) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Three minimum-jerk reaches in n_dims coordinates to the origin (x, v, goal)."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 1.0, 201)
    phase = 10 * t**3 - 15 * t**4 + 6 * t**5
    rate = 30 * t**2 - 60 * t**3 + 30 * t**4
    bend = np.sin(np.pi * t)[:, None]
    x, v = [], []
    for _ in range(3):
        start = rng.uniform(-1.0, 1.0, n_dims)
        side = rng.normal(scale=0.3, size=n_dims)
        x.append(start * (1 - phase)[:, None] + side * bend * (1 - phase)[:, None])
        v.append(-start * rate[:, None] + side * (np.pi * np.cos(np.pi * t)[:, None]
                                                  * (1 - phase)[:, None]
                                                  - bend * rate[:, None]))
    return np.vstack(x), np.vstack(v), np.zeros(n_dims)


@pytest.fixture(scope='module')
def five_d_model():
    x, v, goal = reaches(5)
    return fit(x, v, goal, seed=0), (x, v, goal)


def test_a_5d_fit_is_certified_by_the_filter_and_executes_it(five_d_model) -> None:
    model, (x, _, _) = five_d_model
    assert model.certified
    assert model.certificate.proof == 'filter'
    assert 'run-time filter' in model.certificate_statement()
    assert 'not attempted' in model.certificate_statement()  # d = 5 > GRID_AUTO_MAX_DIMS
    points = np.random.default_rng(0).uniform(model.workspace_low, model.workspace_high,
                                               (1000, 5))
    npt.assert_array_equal(model.velocity(points),
                           model.safety_filter.apply(points, model.learned_velocity(points)))
    npt.assert_allclose(model.velocity_at(points[0]), model.velocity(points[0]), atol=1e-14)
    activity = model.report['safety_filter']
    assert activity['on_demonstrations']['points'] == x.shape[0]
    assert activity['on_omega']['points'] == 100_000
    assert activity['on_omega']['active_fraction'] < 0.05
    assert model.report['dense_check']['passed']
    assert model.report['S_over_Ns'] == 1.0


def test_the_filter_survives_the_file_and_cannot_be_removed(
        five_d_model, tmp_path: pathlib.Path) -> None:
    model, _ = five_d_model
    path = model.save(tmp_path / 'm.json')
    loaded = load_model(path)
    assert loaded.certified and loaded.certificate.proof == 'filter'
    points = np.random.default_rng(1).uniform(model.workspace_low, model.workspace_high,
                                               (200, 5))
    npt.assert_array_equal(loaded.velocity(points), model.velocity(points))

    document = json.loads(path.read_text())
    del document['content']['safety_filter']
    document['sha256'] = _checksum(document['format'], document['version'],
                                   document['content'])
    stripped = tmp_path / 'stripped.json'
    stripped.write_text(json.dumps(document))
    bare = load_model(stripped)
    assert bare.safety_filter is None and not bare.certified
    assert 'another field' in bare.certificate_statement()


@pytest.mark.parametrize(('edit', 'message'), [
    (lambda c: c['safety_filter'].__setitem__('decay_rate', -1.0), 'safety_filter.decay_rate'),
    (lambda c: c['safety_filter'].__setitem__('barrier_rate', 1e-9), 'barrier_rate'),
    (lambda c: c['safety_filter'].__setitem__('goal_velocity', [0.0]), 'goal_velocity'),
    (lambda c: c['safety_filter'].__setitem__('goal_velocity', None), 'goal_velocity'),
    (lambda c: c.__setitem__('safety_filter', [1, 2]), 'safety_filter must be an object'),
    (lambda c: c['safety_filter']['goal_velocity'].__setitem__(0, 1e-3), "not the field's v"),
])
def test_a_hostile_filter_in_a_file_is_refused(five_d_model, tmp_path: pathlib.Path, edit,
                                               message: str) -> None:
    model, _ = five_d_model
    path = model.save(tmp_path / 'm.json')
    document = json.loads(path.read_text())
    edit(document['content'])
    document['sha256'] = _checksum(document['format'], document['version'],
                                   document['content'])
    path.write_text(json.dumps(document))
    with pytest.raises(ModelFileError, match=message):
        load_model(path)


def test_a_version_2_file_cannot_carry_a_filter(five_d_model, tmp_path: pathlib.Path) -> None:
    model, _ = five_d_model
    path = model.save(tmp_path / 'm.json')
    document = json.loads(path.read_text())
    document['version'] = 2
    document['sha256'] = _checksum(document['format'], 2, document['content'])
    path.write_text(json.dumps(document))
    with pytest.raises(ModelFileError, match='version 3'):
        load_model(path)


def test_the_proof_option_chooses_grid_or_filter_in_2d() -> None:
    x, v, goal = reaches(2)
    grid = fit(x, v, goal, seed=0, proof='grid', lyapunov='quadratic')
    assert grid.certified and grid.certificate.proof == 'grid' and grid.safety_filter is None
    forced = fit(x, v, goal, seed=0, proof='filter', lyapunov='quadratic')
    assert forced.certified and forced.certificate.proof == 'filter'
    # The same learned network: only the executed field differs, by the filter.
    npt.assert_array_equal(forced.elm.output_weights, grid.elm.output_weights)
    unchecked = fit(x, v, goal, seed=0, certify=False)
    assert not unchecked.certified and unchecked.safety_filter is None


@pytest.mark.parametrize(('options', 'message'), [
    ({'proof': 'sometimes'}, 'option proof must be one of'),
    ({'proof': 'filter', 'lyapunov': 'neural'}, 'rises along every'),
])
def test_bad_proof_options_are_named(options: dict, message: str) -> None:
    x, v, goal = reaches(2)
    with pytest.raises(TrainingError, match=message):
        fit(x, v, goal, **options)


# ------------------------------------------------------------- candidates rising along rays
def random_wsaqf(rng: np.random.Generator, goal: np.ndarray, n_components: int = 3
                 ) -> WsaqfLyapunov:
    """A WSAQF candidate with strongly asymmetric terms (their brackets active in Omega)."""
    n_dims = goal.size
    root = rng.normal(size=(n_dims, n_dims))
    components = [m @ m.T for m in rng.normal(size=(n_components, n_dims, n_dims))]
    return WsaqfLyapunov(root @ root.T + 0.1 * np.eye(n_dims), np.array(components),
                         rng.normal(size=(n_components, n_dims)), np.full(n_components, 0.02),
                         goal, scale=1.5)


def wsaqf_filter(rng: np.random.Generator, n_dims: int, field) -> SafetyFilter:
    low, high = -rng.uniform(0.5, 2.0, n_dims), rng.uniform(0.5, 2.0, n_dims)
    goal = rng.uniform(0.5 * low, 0.5 * high)
    candidate = random_wsaqf(rng, goal)
    return SafetyFilter(P=candidate.P, goal=goal, low=low, high=high, decay_rate=0.3,
                        barrier_rate=2.0, goal_velocity=field(goal[None])[0],
                        candidate=candidate)


@pytest.mark.parametrize('n_dims', [3, 7])
def test_the_filter_proves_the_wsaqf_candidate_in_every_condition(n_dims: int) -> None:
    rng = np.random.default_rng([RNG_SEED, 20 + n_dims])
    field = hostile_field(n_dims, rng)
    safety = wsaqf_filter(rng, n_dims, field)
    candidate = safety.candidate
    x = rng.uniform(safety.low, safety.high, (50_000, n_dims))
    error = x - safety.goal
    gradient = candidate.gradient(x)
    radial = np.einsum('ij,ij->i', gradient, error)
    assert np.all(radial > 0)  # what the proof rests on, by construction of the candidate
    # the hinge terms are active on much of Omega: this is not the quadratic case
    f, _ = candidate._brackets(error / candidate.scale)
    assert np.mean(np.any(f > 0, axis=1)) > 0.3
    safe = safety.apply(x, field(x))
    decrease = np.einsum('ij,ij->i', gradient, safe)
    assert np.all(decrease <= -0.5 * safety.decay_rate * radial + 1e-9 * np.abs(radial))
    # The proof's witness -gamma e meets every row wherever x is.
    witness = -safety.barrier_rate * error
    assert np.all(np.einsum('ij,ij->i', gradient, witness) <= -0.5 * safety.decay_rate * radial)
    assert np.all(witness >= -safety.barrier_rate * (x - safety.low) - 1e-12)
    assert np.all(witness <= safety.barrier_rate * (safety.high - x) + 1e-12)
    # the filter acted (the field is hostile), and on every face the field points inward
    assert np.mean(np.linalg.norm(safe - field(x) + safety.goal_velocity, axis=1) > 1e-9) > 0.05
    for k in range(n_dims):
        for side, outward in ((safety.low[k], -1.0), (safety.high[k], 1.0)):
            on_face = x[:2000].copy()
            on_face[:, k] = side
            assert np.all(outward * safety.apply(on_face, field(on_face))[:, k] <= 0.0)
    npt.assert_allclose(safety.apply(safety.goal[None], field(safety.goal[None]))[0], 0.0,
                        atol=1e-12)
    assert np.all(np.linalg.norm(safe, axis=1) > 0)


def test_the_filter_refuses_a_candidate_that_need_not_rise_along_rays() -> None:
    rng = np.random.default_rng([RNG_SEED, 40])
    goal = np.zeros(3)
    neural = NeuralLyapunov(rng.normal(size=(5, 3)), rng.normal(size=5),
                            np.abs(rng.normal(size=5)), goal)
    with pytest.raises(SafetyFilterError, match='rises along every ray'):
        SafetyFilter(P=neural.P, goal=goal, low=-np.ones(3), high=np.ones(3), decay_rate=0.3,
                     barrier_rate=2.0, goal_velocity=np.zeros(3), candidate=neural)
    wsaqf = random_wsaqf(rng, np.full(3, 0.1))
    with pytest.raises(SafetyFilterError, match='centred elsewhere'):
        SafetyFilter(P=wsaqf.P, goal=goal, low=-np.ones(3), high=np.ones(3), decay_rate=0.3,
                     barrier_rate=2.0, goal_velocity=np.zeros(3), candidate=wsaqf)


@pytest.fixture(scope='module')
def three_d_wsaqf_model():
    x, v, goal = reaches(3)
    return fit(x, v, goal, seed=0, lyapunov='wsaqf', proof='filter', tube_samples=500), x


def test_a_3d_wsaqf_fit_is_proven_by_the_filter_and_survives_the_file(
        three_d_wsaqf_model, tmp_path: pathlib.Path) -> None:
    model, _ = three_d_wsaqf_model
    assert model.certified and model.certificate.proof == 'filter'
    assert model.certificate.lyapunov == 'wsaqf'
    assert model.safety_filter.candidate is model.lyapunov
    assert 'wsaqf candidate rising along every ray' in model.certificate_statement()
    points = np.random.default_rng(2).uniform(model.workspace_low, model.workspace_high,
                                               (500, 3))
    npt.assert_array_equal(model.velocity(points),
                           model.safety_filter.apply(points, model.learned_velocity(points)))
    for point in points[:50]:
        npt.assert_allclose(model.velocity_at(point), model.velocity(point), atol=1e-12)
    activity = model.report['safety_filter']
    assert activity['on_demonstrations']['active_fraction'] < 0.01
    assert activity['on_omega']['points'] == 100_000
    assert model.report['dense_check']['passed']
    path = model.save(tmp_path / 'm.json')
    loaded = load_model(path)
    assert loaded.certified and isinstance(loaded.safety_filter.candidate, WsaqfLyapunov)
    npt.assert_array_equal(loaded.velocity(points), model.velocity(points))
    # an edited candidate is another field: loaded, but not certified
    document = json.loads(path.read_text())
    document['content']['lyapunov']['offset'][0] *= 2.0
    document['sha256'] = _checksum(document['format'], document['version'],
                                   document['content'])
    edited = tmp_path / 'edited.json'
    edited.write_text(json.dumps(document))
    assert not load_model(edited).certified
    # a filter on a candidate it cannot prove is refused
    document = json.loads(path.read_text())
    document['content']['lyapunov'] = {'type': 'neural', 'eps': 1.0,
                                       'input_weights': [[1.0, 0.0, 0.0]], 'biases': [0.0],
                                       'output_weights': [0.1]}
    document['sha256'] = _checksum(document['format'], document['version'],
                                   document['content'])
    edited.write_text(json.dumps(document))
    with pytest.raises(ModelFileError, match='safety filter needs'):
        load_model(edited)


def test_auto_in_3d_chooses_among_the_filter_stages_by_the_training_score() -> None:
    x, v, goal = reaches(3, seed=5)
    model = fit(x, v, goal, seed=0, evaluation_starts=0)
    auto = model.report['auto']
    names = [name for name, _ in AUTO_FILTER_STAGES]
    assert [stage['name'] for stage in auto['stages']] == names
    scores = {stage['name']: stage['reproduction_score'] for stage in auto['stages']
              if stage.get('reproduction_score') is not None}
    assert auto['chosen'] == min(scores, key=scores.get)
    assert 'scores:' in auto['reason']
    assert model.certified and model.certificate.proof == 'filter'
    assert model.report['n_tube_samples'] > 0  # every stage reads out with tube samples
    assert model.report['safety_filter']['on_omega']['points'] == 100_000
    # the demonstrated points are checked in every draw: the filter leaves them alone
    assert model.report['options']['demonstration_checks']
    assert model.report['safety_filter']['on_demonstrations']['active_fraction'] < 0.01
    with pytest.raises(TrainingError, match='demonstration_checks must be a bool'):
        fit(x, v, goal, demonstration_checks=1)
