"""The Lyapunov candidates behind one interface: gradients, validity, file form, certificate."""

from __future__ import annotations

import dataclasses
import json
import pathlib
from collections.abc import Sequence

import numpy as np
import numpy.testing as npt
import pytest
from lasa_demos import lasa_demos, lasa_stacked
from tolerances import relative_difference

from stable_vf_ros import (
    FitOptions,
    ModelFileError,
    StableVectorField,
    Workspace,
    fit,
    load_model,
)
from stable_vf_ros.core.certificate import certify_candidate, certify_field
from stable_vf_ros.core.certificate.bounds import Network
from stable_vf_ros.core.certificate.general import general_box_bounds
from stable_vf_ros.core.evaluation import euler_reproduction, fidelity
from stable_vf_ros.core.lyapunov import (
    NeuralLyapunov,
    QuadraticLyapunov,
    candidate_from_content,
    fit_neural_lyapunov,
)
from stable_vf_ros.core.model import _checksum
from stable_vf_ros.core.training import AUTO_POOL, AUTO_STAGES

GOAL = np.array([0.3, -0.2])
LOW, HIGH = np.array([-1.0, -1.0]), np.array([1.0, 1.5])
HIGH_CAPACITY = {'lyapunov': 'neural', 'lyapunov_neurons': 150, 'lyapunov_gain': 10.0,
                 'lyapunov_positivity': 0.1, 'lyapunov_tube': 0.06}


def bended_line(demos: Sequence[int] = (0, 1, 2, 3)) -> list[tuple[np.ndarray, np.ndarray]]:
    """LASA BendedLine (mm, every 2nd sample): it first moves away from the goal."""
    return lasa_demos('BendedLine', demos)


@pytest.fixture(scope='module')
def bended() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Training data and the workspace fit uses for them."""
    x = np.vstack([p for p, _ in bended_line()])
    v = np.vstack([q for _, q in bended_line()])
    space = Workspace.around(x, np.zeros(2), FitOptions().workspace_margin)
    return x, v, space.low, space.high


@pytest.fixture(scope='module')
def neural(bended: tuple[np.ndarray, ...]) -> NeuralLyapunov:
    x, v, low, high = bended
    candidate, info = fit_neural_lyapunov(
        x, v, np.zeros(2), low, high, seed=0, n_neurons=HIGH_CAPACITY['lyapunov_neurons'],
        gain=HIGH_CAPACITY['lyapunov_gain'], positivity=HIGH_CAPACITY['lyapunov_positivity'],
        tube=HIGH_CAPACITY['lyapunov_tube'])
    assert not info['fallback_to_radial']
    assert info['shape_rows_hard']  # the positivity rows hold exactly on the fit's grid
    return candidate


def candidates(neural: NeuralLyapunov) -> list:
    return [QuadraticLyapunov(np.array([[1.0, 0.3], [0.3, 0.5]]), np.zeros(2)), neural]


def box(bended: tuple[np.ndarray, ...]) -> tuple[np.ndarray, np.ndarray]:
    return bended[2], bended[3]


def test_gradients_match_finite_differences(neural: NeuralLyapunov,
                                            bended: tuple[np.ndarray, ...]) -> None:
    points = np.random.default_rng(0).uniform(*box(bended), (50, 2))
    step = 1e-3  # mm
    for candidate in candidates(neural):
        numeric = np.stack([(candidate.value(points + step * e)
                             - candidate.value(points - step * e)) / (2 * step)
                            for e in np.eye(2)], axis=1)
        scale = np.abs(candidate.gradient(points)).max()
        npt.assert_allclose(candidate.gradient(points), numeric, rtol=1e-6, atol=1e-7 * scale)


def test_hessian_at_goal_is_p_and_enclosures_hold(neural: NeuralLyapunov,
                                                  bended: tuple[np.ndarray, ...]) -> None:
    rng = np.random.default_rng(1)
    step = 1e-3
    low, high = box(bended)
    goal = np.zeros((1, 2))
    for candidate in candidates(neural):
        hessian = np.stack([(candidate.gradient(goal + step * e)
                             - candidate.gradient(goal - step * e))[0] / (2 * step)
                            for e in np.eye(2)], axis=1)
        npt.assert_allclose(hessian, candidate.P, rtol=1e-5, atol=1e-6)
        centres = rng.uniform(low, high, (200, 2))
        half = rng.uniform(0.0, 0.1, (200, 2)) * (high - low)
        g_mid, g_rad = candidate.gradient_enclosure(centres, half)
        h_mid, h_rad = candidate.hessian_enclosure(centres, half)
        inside = centres + half * rng.uniform(-1, 1, (200, 2))
        assert np.all(np.abs(candidate.gradient(inside) - g_mid) <= g_rad + 1e-12)
        h_num = np.stack([(candidate.gradient(inside + step * e)
                           - candidate.gradient(inside - step * e)) / (2 * step)
                          for e in np.eye(2)], axis=2)
        assert np.all(np.abs(h_num - h_mid) <= h_rad + 1e-6)


def test_neural_candidate_has_a_unique_minimum_at_the_goal(
        neural: NeuralLyapunov, bended: tuple[np.ndarray, ...]) -> None:
    x, v, low, high = bended
    n = 121
    axes = [np.linspace(lo, hi, n) for lo, hi in zip(low, high, strict=True)]
    grid = np.stack(np.meshgrid(*axes, indexing='ij'), -1).reshape(n, n, 2)
    values = neural.value(grid.reshape(-1, 2)).reshape(n, n)
    assert neural.value(np.zeros((1, 2)))[0] == pytest.approx(0.0, abs=1e-9)
    assert np.all(np.linalg.eigvalsh(neural.P) > 0)
    # discrete local minima of L on the grid (<= all 8 neighbours): only next to x*
    padded = np.pad(values, 1, constant_values=np.inf)
    neighbours = np.stack([padded[1 + di:n + 1 + di, 1 + dj:n + 1 + dj]
                           for di in (-1, 0, 1) for dj in (-1, 0, 1) if di or dj])
    minima = grid[np.all(values <= neighbours, axis=0)]
    cell = (high - low) / (n - 1)
    assert len(minima) >= 1
    assert np.all(np.all(np.abs(minima) <= 1.01 * cell, axis=1)), minima
    # positive where promised: away from the tube around the data moving away from x*
    points = grid.reshape(-1, 2)
    outward = x[np.sum(x * v, axis=1) > 0]
    scale = float(np.max(np.maximum(-low, high)))
    tube = 2 * HIGH_CAPACITY['lyapunov_tube'] * scale
    far = np.min(np.linalg.norm(points[:, None] - outward[None], axis=2), axis=1) > tube
    far &= np.linalg.norm(points, axis=1) > 2 * cell.max()
    assert np.all(values.reshape(-1)[far] > 0.0)
    # L decreases along much more of the data than |e|^2 does (that is its purpose)
    products = np.sum(neural.gradient(x) * v, axis=1)
    assert np.mean(np.sum(x * v, axis=1) > 0) > 0.1
    assert np.mean(products > 0) < 0.5 * np.mean(np.sum(x * v, axis=1) > 0)


def test_file_form_round_trips(neural: NeuralLyapunov) -> None:
    for candidate in candidates(neural):
        again = candidate_from_content(candidate.to_content(), np.zeros(2))
        assert again.kind == candidate.kind
        npt.assert_array_equal(again.P, candidate.P)
        points = np.random.default_rng(2).uniform(-100, 100, (10, 2))
        npt.assert_array_equal(again.value(points), candidate.value(points))
    with pytest.raises(ValueError, match=r'lyapunov\.type'):
        candidate_from_content({'type': 'sos'}, GOAL)
    with pytest.raises(ValueError, match='missing field'):
        candidate_from_content({'type': 'neural', 'eps': 1.0}, GOAL)
    for candidate in candidates(neural):  # nothing in the file is ignored, no text numbers
        content = candidate.to_content()
        with pytest.raises(ValueError, match=r"unknown field\(s\) \['note'\]"):
            candidate_from_content({**content, 'note': 1}, np.zeros(2))
        key = 'P' if candidate.kind == 'quadratic' else 'input_weights'
        for bad in ('0.1', True):
            edited = json.loads(json.dumps(content))
            edited[key][0][0] = bad
            with pytest.raises(ValueError, match=f'{key} is not a numeric array'):
                candidate_from_content(edited, np.zeros(2))


def small_field(seed: int = 0, low: np.ndarray = LOW, high: np.ndarray = HIGH,
                goal: np.ndarray = GOAL) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """v(x) ~ -(x - x*) as a sigmoid network (A, b, C) in original units, v(x*) = 0."""
    rng = np.random.default_rng(seed)
    size = float(np.max(high - low))
    a = rng.uniform(-3, 3, (40, 2)) * 2.0 / size
    b = rng.uniform(-3, 3, 40) - a @ (0.5 * (low + high))
    axes = [np.linspace(lo, hi, 30) for lo, hi in zip(low, high, strict=True)]
    grid = np.stack(np.meshgrid(*axes, indexing='ij'), -1).reshape(-1, 2)
    hidden = 1.0 / (1.0 + np.exp(-(grid @ a.T + b)))
    c = np.linalg.lstsq(hidden, -(grid - goal), rcond=None)[0].T
    h_goal = 1.0 / (1.0 + np.exp(-(a @ goal + b)))
    c -= np.outer(c @ h_goal, h_goal) / (h_goal @ h_goal)  # v(x*) = 0
    return a, b, c


def test_general_cell_bound_is_never_below_sampled_ldot(neural: NeuralLyapunov,
                                                         bended: tuple[np.ndarray, ...]) -> None:
    low, high = box(bended)
    a, b, c = small_field(low=low, high=high, goal=np.zeros(2))
    net = Network(a, b, c)
    rng = np.random.default_rng(3)
    for candidate in candidates(neural):
        centres = rng.uniform(low, high, (300, 2))
        half = rng.uniform(0.0, 0.08, (300, 2)) * (high - low)
        upper, centre_value = general_box_bounds(net, candidate, centres, half)
        for k in range(20):
            inside = centres + half * rng.uniform(-1, 1, (300, 2))
            v = (1.0 / (1.0 + np.exp(-(inside @ a.T + b)))) @ c.T
            ldot = np.sum(candidate.gradient(inside) * v, axis=1)
            assert np.all(ldot <= upper), k
        v_c = (1.0 / (1.0 + np.exp(-(centres @ a.T + b)))) @ c.T
        npt.assert_allclose(centre_value, np.sum(candidate.gradient(centres) * v_c, axis=1),
                            rtol=1e-9, atol=1e-12)


def test_certificate_of_each_candidate_names_it() -> None:
    a, b, c = small_field()
    quadratic = QuadraticLyapunov(np.eye(2), GOAL)
    # the quadratic candidate through either entry point: the same proof
    by_field = certify_field(a, b, c, np.eye(2), GOAL, LOW, HIGH)
    by_candidate = certify_candidate(a, b, c, quadratic, LOW, HIGH)
    assert by_field.certified == by_candidate.certified
    assert by_field.cells_checked == by_candidate.cells_checked
    assert by_candidate.lyapunov == 'quadratic'
    # a neural candidate with w = 0 is |e|^2: certified as well, and says so
    rng = np.random.default_rng(4)
    radial = NeuralLyapunov(rng.uniform(-3, 3, (10, 2)), rng.uniform(-3, 3, 10), np.zeros(10),
                            GOAL)
    general = certify_candidate(a, b, c, radial, LOW, HIGH)
    if by_field.certified:
        assert general.certified, general.statement
        assert 'neural L' in general.statement
        assert 'whether or not L is radially unbounded' in general.statement
    assert general.lyapunov == 'neural'


def test_the_ball_closure_asks_for_k3_on_the_ball_clipped_to_omega() -> None:
    """The proof's K3(r) must hold on the segment from x* to every x of Omega with |e| <= r:
    the box it asks about is [x* - r, x* + r] clipped to Omega, for the radius it uses."""
    a, b, c = small_field()
    rng = np.random.default_rng(4)
    radial = NeuralLyapunov(rng.uniform(-3, 3, (10, 2)), rng.uniform(-3, 3, 10), np.zeros(10),
                            GOAL)
    boxes = []

    class Recording:
        """The candidate, recording the boxes its third-derivative bound is asked about."""

        def __getattr__(self, name: str) -> object:
            return getattr(radial, name)

        def third_derivative_bound(self, low: np.ndarray, high: np.ndarray) -> float:
            boxes.append((np.array(low, dtype=float), np.array(high, dtype=float)))
            return radial.third_derivative_bound(low, high)

    certificate = certify_candidate(a, b, c, Recording(), LOW, HIGH)
    assert boxes and certificate.lyapunov == 'neural'
    for low, high in boxes:
        assert np.all(LOW <= low) and np.all(low <= GOAL) and np.all(GOAL <= high)
        assert np.all(high <= HIGH)
        radius = float(np.max(np.maximum(GOAL - low, high - GOAL)))
        npt.assert_allclose(low, np.maximum(LOW, GOAL - radius), rtol=0, atol=1e-12)
        npt.assert_allclose(high, np.minimum(HIGH, GOAL + radius), rtol=0, atol=1e-12)
    assert certificate.certified, certificate.statement  # |e|^2 on a contracting field
    # the ball the proof used lies inside a box it asked K3 for
    largest = max(float(np.max(np.maximum(GOAL - low, high - GOAL))) for low, high in boxes)
    assert 0 < certificate.ball_radius <= largest


def test_bended_line_is_followed_and_certified_with_auto() -> None:
    """The shape moves away from x* first: L_P distorts it (DTWD ~ 6000 mm), auto does not."""
    train = bended_line()
    x = np.vstack([p for p, _ in train])
    v = np.vstack([q for _, q in train])
    model = fit(x, v, np.zeros(2), seed=0, lyapunov='auto', evaluation_starts=0)
    assert model.certified, model.certificate_statement()
    assert model.lyapunov.kind == 'neural'
    auto = model.report['auto']
    assert auto['chosen'] != 'quadratic'
    chosen = [stage for stage in auto['stages'] if stage['name'] == auto['chosen']]
    assert chosen[0]['certified']
    assert [stage['name'] for stage in auto['stages']] == [
        name for name, _ in AUTO_STAGES][:len(auto['stages'])]
    # the pool's stages are all tried and the chosen one has the lowest score among them
    scores = {stage['name']: stage['reproduction_score'] for stage in auto['stages']
              if stage.get('reproduction_score') is not None}
    assert len(auto['stages']) >= AUTO_POOL and auto['chosen'] == min(scores, key=scores.get)
    held_out = [p for p, _ in bended_line((4, 5, 6))]
    paths = euler_reproduction(model.velocity, np.stack([demo[19] for demo in held_out]))
    dtwd = np.mean([fidelity(paths[k], demo)['dtwd'] for k, demo in enumerate(held_out)])
    assert dtwd < 1500.0  # mm; the quadratic candidate gives ~ 5970 with this seed, auto ~ 860


def test_auto_tries_its_fallback_stage_when_no_pool_stage_is_certified() -> None:
    """WShape, seed 4: both pool candidates are screened out (near-critical points); the third
    stage is certified and keeps the curve (held-out DTWD 974 mm; the quadratic one, 1461)."""
    x, v = lasa_stacked('WShape')
    model = fit(x, v, np.zeros(2), seed=4, evaluation_starts=0)
    auto = model.report['auto']
    assert [stage['name'] for stage in auto['stages']] == [
        name for name, _ in AUTO_STAGES][:AUTO_POOL + 1]
    assert [stage['certified'] for stage in auto['stages']] == [False] * AUTO_POOL + [True]
    assert auto['chosen'] == AUTO_STAGES[AUTO_POOL][0] and model.certified
    assert model.lyapunov.kind == 'neural'


PROBE_POINTS = np.stack(np.meshgrid(np.linspace(-0.45, 0.04, 5), np.linspace(-0.06, 0.16, 5),
                                  indexing='ij'), -1).reshape(-1, 2)
"""25 fixed points (dm) spanning the workspace of :func:`small_bended_line_fit`."""

QUADRATIC_FIELD = np.array([
    [-0.020348272461131647, 0.09636771795417166],
    [0.004578783004549114, 0.13488045262957904],
    [0.09765206063535423, 0.1381205675555109],
    [0.20727668004901142, 0.08976074655543682],
    [0.2837619650024953, 0.003377227046627164],
    [-0.1846423188721911, 0.09067819755296254],
    [-0.07216537878271728, 0.08363271112409473],
    [0.06551299301693245, 0.06817783311324586],
    [0.16819076017263068, 0.03718119537568271],
    [0.22383769413646595, -0.016848397870311407],
    [-0.21852814968494574, 0.09010964475954039],
    [-0.05881881045847018, 0.06159300610029021],
    [0.10616310157681005, 0.015394962699777658],
    [0.21275131907341022, -0.040667447042025344],
    [0.25190978034306544, -0.09212512445561355],
    [-0.1293260903592434, 0.051438176446179026],
    [0.014641127036553542, -0.0033501084602821155],
    [0.12542281752191847, -0.06033953390238018],
    [0.173260921855579, -0.10499741170955086],
    [0.17165230361153536, -0.13448882151917285],
    [-0.13655702174386405, 0.0933275205726615],
    [-0.04909555311777028, 0.027640816800586124],
    [-0.001367675336110763, -0.03439421285643367],
    [0.004493184979744727, -0.07807933066254019],
    [-0.012954989041693593, -0.10337380950888446],
])
"""v at ``PROBE_POINTS`` (dm/s) of the quadratic fit of :func:`small_bended_line_fit`, as it was
before the candidates, the safety filter and auto became the default: computed (Intel Xeon,
SkylakeX kernels, the pins of .ci/requirements.txt) from a fit whose field digest, 813d5521...,
is the one pinned on that fit at commit 83d0742."""
QUADRATIC_P = np.array([[0.10970393890516801, 0.09294825756503435],
                        [0.09294825756503435, 0.990296061094832]])
"""Its fitted P, stored with the field."""
QUADRATIC_TOLERANCE = 2e-8
"""Largest allowed max |v - stored| / max |stored| (and the same for P). Measured spread over
OPENBLAS_CORETYPE native/Haswell/SkylakeX/Sandybridge x OPENBLAS_NUM_THREADS 1/2
(test/benchmarks/numeric_spread.py): 2.2e-10 for v, 6.0e-11 for P, with the same Alg. 1
choices (n_U1 52, n_U2 26, 6 iterations) everywhere. 2e-8 is ~100x that; the smallest option
changes tried move v far more (regularization 1 -> 1.00001: 2.8e-6; input_gain 6 -> 6.0001:
2.3e-5; seed 3 -> 4: 0.13)."""
AUTO_DEFAULT_TOLERANCE = 1e-10
"""Largest allowed max |v_default - v_auto| / max |v_auto| at ``PROBE_POINTS``: measured 0 in
the same process in all 8 settings, 4.8e-13 for the auto fit across them; 1e-10 is 200x the
latter, and far below a fit with other options (see ``QUADRATIC_TOLERANCE``)."""


def small_bended_line_fit(**options: object) -> StableVectorField:
    """The fixed-seed fit of BendedLine demos 1-2 in dm (seed 3) with the given options."""
    train = bended_line((0, 1))
    x = np.vstack([p for p, _ in train]) / 100.0
    v = np.vstack([q for _, q in train]) / 100.0
    return fit(x, v, np.zeros(2), seed=3, evaluation_starts=0, **options)


def test_the_quadratic_candidate_is_unchanged_and_auto_is_the_default() -> None:
    """The paper's candidate gives the field it gave before the other candidates came, up to
    the rounding spread of the CPU's BLAS kernels; the default fit is the auto one."""
    quadratic = small_bended_line_fit(lyapunov='quadratic')
    assert quadratic.certified, quadratic.certificate_statement()
    field = quadratic.velocity(PROBE_POINTS)
    assert relative_difference(field, QUADRATIC_FIELD) <= QUADRATIC_TOLERANCE, field.tolist()
    assert relative_difference(quadratic.lyapunov_matrix, QUADRATIC_P) <= QUADRATIC_TOLERANCE
    assert quadratic.to_content()['lyapunov'] == {'type': 'quadratic',
                                                  'P': quadratic.lyapunov_matrix.tolist()}
    assert FitOptions().lyapunov == 'auto'
    default = small_bended_line_fit()
    explicit = small_bended_line_fit(lyapunov='auto')
    assert default.report['auto']['chosen'] == explicit.report['auto']['chosen']
    assert default.lyapunov.kind == explicit.lyapunov.kind
    assert default.certified == explicit.certified
    assert relative_difference(default.velocity(PROBE_POINTS),
                               explicit.velocity(PROBE_POINTS)) <= AUTO_DEFAULT_TOLERANCE


def test_neural_model_file_round_trip_and_edits(tmp_path: pathlib.Path) -> None:
    train = bended_line()
    x = np.vstack([p for p, _ in train])
    v = np.vstack([q for _, q in train])
    model = fit(x, v, np.zeros(2), seed=0, lyapunov='neural', evaluation_starts=0,
                certify=False, **{k: val for k, val in HIGH_CAPACITY.items() if k != 'lyapunov'})
    assert model.lyapunov.kind == 'neural'
    certificate = certify_candidate(*model.elm.affine_form(), model.lyapunov,
                                    model.workspace_low, model.workspace_high)
    model.certificate = dataclasses.replace(certificate, field_digest=model.field_digest())
    path = model.save(tmp_path / 'neural.json')
    loaded = load_model(path)
    assert loaded.lyapunov.kind == 'neural'
    assert loaded.field_digest() == model.field_digest()
    assert loaded.certified == model.certified == certificate.certified
    points = np.random.default_rng(5).uniform(model.workspace_low, model.workspace_high, (50, 2))
    npt.assert_array_equal(loaded.velocity(points), model.velocity(points))
    npt.assert_array_equal(loaded.lyapunov_value(points), model.lyapunov_value(points))
    # an edited candidate (checksum fixed) loads, but the proof no longer applies
    document = json.loads(path.read_text())
    document['content']['lyapunov']['output_weights'][0] += 1e-6
    document['sha256'] = _checksum(document['format'], document['version'], document['content'])
    path.write_text(json.dumps(document))
    edited = load_model(path)
    assert not edited.certified
    assert 'another field' in edited.certificate_statement() or not certificate.certified
    # a malformed candidate is a ModelFileError
    document['content']['lyapunov']['biases'] = [1.0]
    document['sha256'] = _checksum(document['format'], document['version'], document['content'])
    path.write_text(json.dumps(document))
    with pytest.raises(ModelFileError, match='lyapunov'):
        load_model(path)
    # version 1 files carry a quadratic candidate: they load as such; a neural one does not
    document['version'] = 1
    document['content']['lyapunov'] = {'type': 'quadratic', 'P': [[1.0, 0.0], [0.0, 0.5]]}
    document['sha256'] = _checksum(document['format'], 1, document['content'])
    path.write_text(json.dumps(document))
    old = load_model(path)
    assert old.lyapunov.kind == 'quadratic' and not old.certified
    npt.assert_array_equal(old.lyapunov_matrix, [[1.0, 0.0], [0.0, 0.5]])
    document['content']['lyapunov'] = model.lyapunov.to_content()
    document['sha256'] = _checksum(document['format'], 1, document['content'])
    path.write_text(json.dumps(document))
    with pytest.raises(ModelFileError, match='version 1'):
        load_model(path)
