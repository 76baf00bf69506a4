"""The WSAQF candidate: derivatives, enclosures, K3, validity, file form and a certified fit."""

from __future__ import annotations

import json
import pathlib

import numpy as np
import numpy.testing as npt
import pytest
from lasa_demos import lasa_demos

from stable_vf_ros import ModelFileError, fit, load_model
from stable_vf_ros.core.certificate.ball import close_ball_general
from stable_vf_ros.core.certificate.bounds import Network
from stable_vf_ros.core.evaluation import euler_reproduction, fidelity
from stable_vf_ros.core.lyapunov import WsaqfLyapunov, candidate_from_content
from stable_vf_ros.core.lyapunov.wsaqf import _loss_and_gradient
from stable_vf_ros.core.model import _checksum
from stable_vf_ros.core.training import LYAPUNOV_CHOICES, FitOptions, TrainingError

GOAL = np.array([3.0, -2.0])
LOW, HIGH = np.array([-40.0, -30.0]), np.array([20.0, 50.0])


def random_candidate(rng: np.random.Generator, n_components: int = 3, d: int = 2,
                     offset: float = 0.05, goal: np.ndarray = GOAL) -> WsaqfLyapunov:
    """A valid candidate with steep asymmetric terms (sym(P0) > 0, sym(P_k) >= 0)."""
    l0 = rng.normal(size=(d, d))
    p0 = l0 @ l0.T + 0.1 * np.eye(d) + rng.normal(0, 0.3) * np.array([[0, 1], [-1, 0]])
    parts = [rng.normal(0, 1.5, (d, d)) for _ in range(n_components)]
    # rank-deficient P_k (only PSD) and a skew part, both allowed
    components = [part @ part.T if k else np.outer(part[0], part[0]) + 1e-9 * np.eye(d)
                  + (part - part.T)
                  for k, part in enumerate(parts)]
    mu = rng.uniform(-1, 1, (n_components, d))
    return WsaqfLyapunov(p0, np.array(components), mu, np.full(n_components, offset), goal,
                         scale=float(np.max(np.maximum(goal - LOW, HIGH - goal))))


@pytest.fixture(params=[0.0, 0.05])
def candidate(request: pytest.FixtureRequest) -> WsaqfLyapunov:
    return random_candidate(np.random.default_rng(11), offset=request.param)


def finite_difference_gradient(function, points: np.ndarray, step: float) -> np.ndarray:
    return np.stack([(function(points + step * e) - function(points - step * e)) / (2 * step)
                     for e in np.eye(points.shape[1])], axis=-1)


def test_gradient_and_hessian_match_finite_differences(candidate: WsaqfLyapunov) -> None:
    points = np.random.default_rng(0).uniform(LOW, HIGH, (200, 2))
    numeric = finite_difference_gradient(candidate.value, points, 1e-4)
    scale = np.abs(candidate.gradient(points)).max()
    npt.assert_allclose(candidate.gradient(points), numeric, rtol=1e-6, atol=1e-8 * scale)
    # the Hessian at x* is P = 2 sym(P0) / l^2: the terms vanish to third order (or are off)
    goal = GOAL[None, :]
    hessian = finite_difference_gradient(candidate.gradient, goal, 1e-6)[0]
    npt.assert_allclose(hessian, candidate.P, rtol=1e-5, atol=1e-9)
    npt.assert_allclose(candidate.P, (candidate.P0 + candidate.P0.T) / candidate.scale**2)
    assert candidate.value(goal)[0] == 0.0


def test_enclosures_contain_sampled_gradients_and_hessians(candidate: WsaqfLyapunov) -> None:
    rng = np.random.default_rng(1)
    n = 400
    centres = rng.uniform(LOW, HIGH, (n, 2))
    centres[:50] = GOAL + rng.normal(0, 1.0, (50, 2))  # boxes straddling the hinges near x*
    half = rng.uniform(0.0, 0.1, (n, 2)) * (HIGH - LOW)
    g_mid, g_rad = candidate.gradient_enclosure(centres, half)
    h_mid, h_rad = candidate.hessian_enclosure(centres, half)
    assert np.all(g_rad >= 0) and np.all(h_rad >= 0)
    for _ in range(10):
        inside = centres + half * rng.uniform(-1, 1, (n, 2))
        assert np.all(np.abs(candidate.gradient(inside) - g_mid) <= g_rad * (1 + 1e-9))
        h_num = finite_difference_gradient(candidate.gradient, inside, 1e-4)
        tolerance = 1e-6 * np.abs(h_num).max()
        assert np.all(np.abs(h_num - h_mid) <= h_rad + tolerance)
    # corners are in the box too (the extremes of the quadratic brackets are often there)
    corners = centres + half
    assert np.all(np.abs(candidate.gradient(corners) - g_mid) <= g_rad * (1 + 1e-9))
    # zero-width boxes: the enclosure is the value itself (up to the round-off slack)
    g_mid0, _ = candidate.gradient_enclosure(centres, np.zeros_like(half))
    npt.assert_allclose(g_mid0, candidate.gradient(centres), rtol=1e-12,
                        atol=1e-12 * np.abs(g_mid0).max())


def test_third_derivative_bound_holds_on_the_box(candidate: WsaqfLyapunov) -> None:
    rng = np.random.default_rng(2)
    for radius in (5.0, 20.0, 80.0):
        low, high = np.maximum(LOW, GOAL - radius), np.minimum(HIGH, GOAL + radius)
        k3 = candidate.third_derivative_bound(low, high)
        points = rng.uniform(low, high, (4000, 2))
        e = points - GOAL
        remainder = np.linalg.norm(candidate.gradient(points) - e @ candidate.P, axis=1)
        taylor = k3 * np.sum(e * e, axis=1) / 2
        assert np.all(remainder <= taylor * (1 + 1e-9) + 1e-15)
        assert k3 > 0
        # not vacuous: within a factor of ~100 of the largest remainder ratio seen
        assert np.max(remainder / np.maximum(taylor, 1e-300)) > 1e-2
    # with the offset the terms are off around x*: L is exactly quadratic on a small box
    if np.all(candidate.offset > 0):
        assert candidate.third_derivative_bound(GOAL - 1e-3, GOAL + 1e-3) == 0.0


def contracting_field(seed: int = 0) -> Network:
    """v(x) ~ -(x - x*) as a sigmoid network on Omega, v(x*) = 0."""
    rng = np.random.default_rng(seed)
    a = rng.uniform(-3, 3, (40, 2)) * 2.0 / float(np.max(HIGH - LOW))
    b = rng.uniform(-3, 3, 40) - a @ (0.5 * (LOW + HIGH))
    grid = rng.uniform(LOW, HIGH, (900, 2))
    hidden = 1.0 / (1.0 + np.exp(-(grid @ a.T + b)))
    c = np.linalg.lstsq(hidden, -(grid - GOAL), rcond=None)[0].T
    h_goal = 1.0 / (1.0 + np.exp(-(a @ GOAL + b)))
    c -= np.outer(c @ h_goal, h_goal) / (h_goal @ h_goal)
    return Network(a, b, c)


def test_ball_closure_takes_a_radius_dependent_k3() -> None:
    net, p = contracting_field(), np.eye(2)
    fixed = close_ball_general(net, p, GOAL, 1e-3, 100.0)
    assert fixed.holds, fixed.reason
    # a constant function is the constant
    assert close_ball_general(net, p, GOAL, lambda r: 1e-3, 100.0) == fixed
    # K3(r) that explodes beyond r = 0.5: the ball stays within the radius where it is valid
    limited = close_ball_general(net, p, GOAL, lambda r: 1e-3 if r <= 0.5 else 1e9, 100.0)
    assert limited.ball_radius <= 0.5 < fixed.ball_radius
    assert limited.holds


def test_every_valid_parameter_set_has_its_unique_minimum_at_the_goal() -> None:
    rng = np.random.default_rng(4)
    for trial in range(30):
        goal = rng.normal(0, 5, 2)
        candidate = random_candidate(rng, n_components=1 + trial % 3, goal=goal,
                                     offset=0.0 if trial % 2 else 0.1)
        points = goal + rng.normal(0, 1, (3000, 2)) * rng.choice([0.01, 1.0, 10.0, 100.0],
                                                                 (3000, 1))
        e = points - goal
        assert np.all(np.sum(e * candidate.gradient(points), axis=1) > 0), trial
        assert np.all(candidate.value(points) > 0), trial


def test_invalid_parameters_are_refused_naming_the_field() -> None:
    good = random_candidate(np.random.default_rng(5)).to_content()
    assert candidate_from_content(good, GOAL).kind == 'wsaqf'
    cases = [
        ({'P0': [[1.0, 0.0], [0.0, -1e-3]]}, r'sym\(P0\) is not positive definite'),
        ({'P': [[[1.0, 0.0], [0.0, -1e-3]], *good['P'][1:]]},
         r'sym\(P\[0\]\) is not positive semidefinite'),
        ({'P0': [[1.0, 0.0]]}, r'lyapunov\.P0 has shape'),
        ({'P': good['P'][:2]}, r'lyapunov\.mu has shape'),
        ({'mu': [[0.0, 0.0, 0.0]] * 3}, r'lyapunov\.mu has shape'),
        ({'offset': [0.05, -0.01, 0.05]}, 'offset must be >= 0'),
        ({'offset': [0.05]}, r'lyapunov\.offset has shape'),
        ({'scale': 0.0}, r'lyapunov\.scale'),
        ({'scale': 'big'}, r'lyapunov\.scale'),
        ({'P': 'identity'}, r'lyapunov\.P must be a list'),
        ({'mu': [[float('nan'), 0.0], *good['mu'][1:]]}, r'lyapunov\.mu has non-finite'),
        ({'P0': [[1.0, 'x'], [0.0, 1.0]]}, r'lyapunov\.P0 is not a numeric array'),
    ]
    for change, message in cases:
        with pytest.raises(ValueError, match=message):
            candidate_from_content({**good, **change}, GOAL)
    with pytest.raises(ValueError, match='missing field'):
        candidate_from_content({k: v for k, v in good.items() if k != 'offset'}, GOAL)
    again = candidate_from_content(good, GOAL)
    points = np.random.default_rng(6).uniform(LOW, HIGH, (20, 2))
    npt.assert_array_equal(again.value(points),
                           candidate_from_content(again.to_content(), GOAL).value(points))


def test_fit_loss_gradient_is_exact() -> None:
    rng = np.random.default_rng(7)
    u = rng.uniform(-1, 1, (60, 2))
    direction = rng.normal(size=(60, 2))
    direction /= np.linalg.norm(direction, axis=1)[:, None]
    theta = rng.normal(size=4 + 2 * 6)
    _, gradient = _loss_and_gradient(theta, u, direction, 2, 0.1)
    step = 1e-6
    numeric = np.array([(_loss_and_gradient(theta + step * e, u, direction, 2, 0.1)[0]
                         - _loss_and_gradient(theta - step * e, u, direction, 2, 0.1)[0])
                        / (2 * step) for e in np.eye(theta.size)])
    npt.assert_allclose(gradient, numeric, rtol=1e-5, atol=1e-8 * np.abs(gradient).max())


def test_options_name_the_candidate() -> None:
    assert 'wsaqf' in LYAPUNOV_CHOICES
    with pytest.raises(TrainingError, match='lyapunov_components'):
        FitOptions(lyapunov='wsaqf', lyapunov_components=0)
    # L rises along every ray from x*: the run-time filter proves it too (not the neural one).
    assert FitOptions(lyapunov='wsaqf', proof='filter').proof == 'filter'
    with pytest.raises(TrainingError, match='neural candidate is proven by the grid only'):
        FitOptions(lyapunov='neural', proof='filter')


def lasa(name: str, demos: tuple[int, ...]) -> list[tuple[np.ndarray, np.ndarray]]:
    """A LASA shape, every 2nd sample, raw mm (the benchmark's protocol)."""
    return lasa_demos(name, demos)


BENDED_LINE_DTWD = 2000.0
"""mm, mean over the held-out demos 5-7 from their 20th sample (seed 1: ~1080; the quadratic
candidate ~5970)."""


def test_bended_line_fit_is_certified_follows_held_out_demos_and_round_trips(
        tmp_path: pathlib.Path) -> None:
    train = lasa('BendedLine', (0, 1, 2, 3))
    x = np.vstack([p for p, _ in train])
    v = np.vstack([q for _, q in train])
    model = fit(x, v, np.zeros(2), seed=1, lyapunov='wsaqf', evaluation_starts=0)
    assert model.lyapunov.kind == 'wsaqf'
    assert model.certified, model.certificate_statement()
    assert 'WSAQF L' in model.certificate_statement()
    assert model.report['lyapunov']['violating_fraction_fitted'] < 0.5 * model.report[
        'lyapunov']['violating_fraction_identity']
    held_out = [p for p, _ in lasa('BendedLine', (4, 5, 6))]
    paths = euler_reproduction(model.velocity, np.stack([demo[19] for demo in held_out]))
    dtwd = np.mean([fidelity(paths[k], demo)['dtwd'] for k, demo in enumerate(held_out)])
    assert dtwd < BENDED_LINE_DTWD, dtwd

    path = model.save(tmp_path / 'wsaqf.json')
    loaded = load_model(path)
    assert loaded.lyapunov.kind == 'wsaqf' and loaded.certified
    assert loaded.field_digest() == model.field_digest()
    points = np.random.default_rng(8).uniform(model.workspace_low, model.workspace_high, (50, 2))
    npt.assert_array_equal(loaded.lyapunov_value(points), model.lyapunov_value(points))
    npt.assert_array_equal(loaded.lyapunov_gradient(points), model.lyapunov_gradient(points))
    # hostile content: a non-PSD term is a ModelFileError naming it
    document = json.loads(path.read_text())
    document['content']['lyapunov']['P'][0] = [[1.0, 0.0], [0.0, -1.0]]
    document['sha256'] = _checksum(document['format'], document['version'],
                                   document['content'])
    path.write_text(json.dumps(document))
    with pytest.raises(ModelFileError, match=r'P\[0\]'):
        load_model(path)


def test_a_three_dimensional_fit_is_certified() -> None:
    """Enclosures, K3 sub-boxes and the fit in d = 3: a descending spiral (units: m)."""
    t = np.linspace(0.0, 1.0, 300)[:, None]
    demos = []
    for k in range(3):
        radius = (1.0 - t) * (1.0 + 0.1 * k)
        demos.append(np.hstack([radius * np.cos(4 * t + k), radius * np.sin(4 * t + k),
                                0.5 * (1.0 - t)**2]))
    x = np.vstack(demos)
    v = np.vstack([np.gradient(demo, t[:, 0], axis=0) for demo in demos])
    model = fit(x, v, np.zeros(3), seed=0, lyapunov='wsaqf', evaluation_starts=0)
    assert model.lyapunov.kind == 'wsaqf' and model.lyapunov.P.shape == (3, 3)
    assert model.certified, model.certificate_statement()
