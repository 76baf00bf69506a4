"""Certificate and dense check on hand-built sigmoid networks whose answer is known."""

from __future__ import annotations

import json
import re
import subprocess
import sys

import numpy as np
import pytest
from certificates import make_certificate
from numpy.testing import assert_array_less
from scipy.special import expit

from stable_vf_ros.core.certificate import (
    certify_field,
    counterexample_points,
    dense_check,
)
from stable_vf_ros.core.certificate.ball import close_ball, hessian_bound
from stable_vf_ros.core.certificate.bounds import (
    SIGMOID_SECOND_DERIVATIVE_MAX,
    AffineCoefficients,
    Network,
    box_bounds,
    chunked_bounds,
    first_order_bounds,
)

LOW_2D = np.array([-1.0, -1.0])
HIGH_2D = np.array([1.0, 1.0])
GOAL_2D = np.array([0.3, -0.2])


def tanh_field(goal, *, gain=2.0, directions=None):
    """v = -sum_u u (2/g) tanh(g u.(x - x*) / 2), built from sigmoid pairs sigma(z) - sigma(-z).

    Zero exactly at x*, and (x - x*)^T v < 0 everywhere else: certified with P = I.
    """
    goal = np.asarray(goal, dtype=float)
    directions = np.eye(goal.size) if directions is None else np.asarray(directions, float)
    rows, biases, columns = [], [], []
    for u in directions:
        for sign in (1.0, -1.0):
            a = sign * gain * u
            rows.append(a)
            biases.append(-a @ goal)
            columns.append(-sign * (2.0 / gain) * u)
    return np.array(rows), np.array(biases), np.array(columns).T


def add_bump(net, axis, start, stop, push, *, steepness=40.0, n_dims=2):
    """Add ``push * e_axis`` on the slab ``start < x_axis < stop`` (difference of sigmoids)."""
    a_matrix, b_vector, c_matrix = net
    unit = np.eye(n_dims)[axis]
    new_a = np.array([steepness * unit, steepness * unit])
    new_b = np.array([-steepness * start, -steepness * stop])
    new_c = np.stack([push * unit, -push * unit], axis=1)
    return (np.vstack([a_matrix, new_a]), np.concatenate([b_vector, new_b]),
            np.hstack([c_matrix, new_c]))


def add_step(net, axis, threshold, push, *, steepness=40.0, n_dims=2):
    """Add ``push * e_axis * sigma(steepness (x_axis - threshold))``."""
    a_matrix, b_vector, c_matrix = net
    unit = np.eye(n_dims)[axis]
    return (np.vstack([a_matrix, steepness * unit[None, :]]),
            np.concatenate([b_vector, [-steepness * threshold]]),
            np.hstack([c_matrix, push * unit[:, None]]))


def elm_fit_of_linear_field(goal, gain_matrix, low, high, *, n_hidden=100, input_gain=3.0,
                            regularization=1e-6, seed=0):
    """Ridge-fit a random R-neuron ELM to v = -K (x - x*): a realistic, nearly stable network."""
    rng = np.random.default_rng(seed)
    goal, low, high = (np.asarray(v, dtype=float) for v in (goal, low, high))
    half_side = 0.5 * np.max(high - low)
    a_matrix = input_gain * rng.uniform(-1, 1, (n_hidden, goal.size)) / half_side
    b_vector = input_gain * rng.uniform(-1, 1, n_hidden) - a_matrix @ (0.5 * (low + high))
    x = np.vstack([rng.uniform(low, high, (2000, goal.size)), goal])
    hidden = expit(x @ a_matrix.T + b_vector)
    targets = -(x - goal) @ np.asarray(gain_matrix).T
    c_matrix = np.linalg.solve(hidden.T @ hidden + regularization * np.eye(n_hidden),
                               hidden.T @ targets).T
    return a_matrix, b_vector, c_matrix


def velocity_of(net):
    a_matrix, b_vector, c_matrix = net
    return lambda x: expit(np.atleast_2d(x) @ a_matrix.T + b_vector) @ c_matrix.T


# --- soundness of the bounds -------------------------------------------------------------

@pytest.mark.parametrize('kind', ['lyapunov', 'face'])
def test_every_box_bound_is_at_least_the_sampled_maximum(kind):
    rng = np.random.default_rng(7)
    for _ in range(40):
        n_dims = int(rng.integers(1, 4))
        n_hidden = int(rng.integers(3, 30))
        a_matrix = rng.normal(0, rng.uniform(0.5, 8.0), (n_hidden, n_dims))
        b_vector = rng.normal(0, 2, n_hidden)
        c_matrix = rng.normal(0, 3, (n_dims, n_hidden))
        goal = rng.uniform(-1, 1, n_dims)
        q = rng.normal(size=(n_dims, n_dims))
        p_matrix = q @ q.T + 0.1 * np.eye(n_dims)
        net = Network(a_matrix, b_vector, c_matrix)
        centre = rng.uniform(-1, 1, (1, n_dims))
        half_width = rng.uniform(0, 1, (1, n_dims)) * 10 ** rng.uniform(-3, 0)
        if kind == 'lyapunov':
            coef = AffineCoefficients(np.zeros(n_hidden), c_matrix.T @ p_matrix, goal)
        else:
            axis = int(rng.integers(n_dims))
            coef = AffineCoefficients(rng.choice([-1.0, 1.0]) * c_matrix[axis],
                                       np.zeros((n_hidden, n_dims)), goal)
            half_width[0, axis] = 0.0
        bounds = box_bounds(net, coef, centre, half_width)
        corners = np.array(np.meshgrid(*[[-1.0, 1.0]] * n_dims)).reshape(n_dims, -1).T
        x = centre + half_width * np.vstack([rng.uniform(-1, 1, (10_000, n_dims)), corners])
        weights = coef.w0 + (x - coef.origin) @ coef.W.T
        sampled_max = np.max(np.sum(weights * expit(x @ a_matrix.T + b_vector), axis=1))
        for name in ('interval', 'mean_value', 'taylor', 'taylor3'):
            bound = getattr(bounds, name)[0] + bounds.slack[0]
            assert bound >= sampled_max, (name, bound, sampled_max)
        assert bounds.upper[0] >= sampled_max
        first, centre_value = first_order_bounds(net, coef, centre, half_width)
        assert first[0] >= sampled_max
        assert first[0] >= min(bounds.interval[0], bounds.mean_value[0])
        assert centre_value[0] == bounds.centre_value[0]
        chunked = chunked_bounds(net, coef, centre, half_width, np.inf)
        assert chunked is not None and chunked[0][0] >= sampled_max


def test_box_bound_overestimate_shrinks_quadratically_with_the_box():
    rng = np.random.default_rng(11)
    a_matrix, b_vector, c_matrix = elm_fit_of_linear_field(GOAL_2D, np.eye(2), LOW_2D, HIGH_2D)
    net = Network(a_matrix, b_vector, c_matrix)
    coef = AffineCoefficients(np.zeros(100), c_matrix.T, GOAL_2D)
    centre = np.array([[-0.5, 0.6]])
    overestimates = []
    for half in (1e-1, 1e-2):
        half_width = np.full((1, 2), half)
        x = centre + half_width * np.vstack([rng.uniform(-1, 1, (20_000, 2)),
                                             [[1, 1], [1, -1], [-1, 1], [-1, -1]]])
        sampled = np.sum(((x - GOAL_2D) @ c_matrix) * expit(x @ a_matrix.T + b_vector), axis=1)
        overestimates.append(box_bounds(net, coef, centre, half_width).upper[0] - sampled.max())
    assert 0 <= overestimates[1] < overestimates[0] / 30


@pytest.mark.parametrize('regularization', [1e-2, 1e-10])
@pytest.mark.parametrize('radius', [0.01, 0.3])
def test_hessian_bound_controls_taylor_remainder_and_jacobian_variation(regularization, radius):
    rng = np.random.default_rng(3)
    net = Network(*elm_fit_of_linear_field(GOAL_2D, [[1.0, -0.5], [0.5, 1.0]], LOW_2D, HIGH_2D,
                                            n_hidden=40, input_gain=6.0,
                                            regularization=regularization))
    hessian = hessian_bound(net, GOAL_2D, radius)
    z_goal = net.A @ GOAL_2D + net.b
    v_goal = net.C @ expit(z_goal)
    slope_goal = expit(z_goal) * (1 - expit(z_goal))
    jac_goal = (net.C * slope_goal) @ net.A
    directions = rng.normal(size=(2000, 2))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    errors = directions * radius * rng.uniform(0, 1, (2000, 1))
    x = GOAL_2D + errors
    sig = expit(x @ net.A.T + net.b)
    remainder = sig @ net.C.T - v_goal - errors @ jac_goal.T
    norms = np.linalg.norm(errors, axis=1)
    assert_array_less(np.linalg.norm(remainder, axis=1), 0.5 * hessian * norms**2 + 1e-12)
    jac = np.einsum('ir,nr,rj->nij', net.C, sig * (1 - sig), net.A)
    variation = np.linalg.norm(jac - jac_goal, ord=2, axis=(1, 2))
    assert_array_less(variation, hessian * norms + 1e-12)
    # and the local bound never exceeds the global one of |sigma''| <= 1/(6 sqrt 3)
    global_bound = np.sum(np.linalg.norm(net.C, axis=0) * np.linalg.norm(net.A, axis=1)**2)
    assert hessian <= SIGMOID_SECOND_DERIVATIVE_MAX * global_bound * (1 + 1e-9)


def test_ball_closure_radii_hold_on_samples():
    net_arrays = elm_fit_of_linear_field(GOAL_2D, [[1.0, -0.5], [0.5, 1.0]], LOW_2D, HIGH_2D,
                                         input_gain=6.0)
    net = Network(*net_arrays)
    p_matrix = np.array([[1.0, 0.2], [0.2, 0.6]])
    ball = close_ball(net, p_matrix, GOAL_2D, r_max=2.0)
    assert ball.holds, ball.reason
    assert 0 < ball.equilibrium_radius < ball.linearisation_radius <= ball.ball_radius
    rng = np.random.default_rng(0)
    directions = rng.normal(size=(20_000, 2))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    radii = rng.uniform(ball.equilibrium_radius * 1.01, ball.ball_radius, (20_000, 1))
    errors = directions * radii
    rate = np.sum((errors @ p_matrix) * velocity_of(net_arrays)(GOAL_2D + errors), axis=1)
    assert_array_less(rate, 0.0)


# --- known answers ------------------------------------------------------------------------

def test_stable_tanh_field_is_certified_and_statement_is_json_ready():
    net = tanh_field(GOAL_2D, gain=8.0, directions=[[1, 0], [0, 1], [0.6, 0.8]])
    certificate = certify_field(*net, np.eye(2), GOAL_2D, LOW_2D, HIGH_2D)
    assert certificate.certified, certificate.statement
    assert certificate.statement.startswith('certified: dL/dt < 0 on Ω outside a ball')
    assert certificate.cells_failed == 0 and certificate.border_cells_failed == 0
    assert certificate.worst_interior_bound < 0 and certificate.worst_border_bound <= 0
    assert certificate.goal_velocity_norm < 1e-12
    assert certificate.equilibrium_radius < 1e-9
    payload = certificate.to_dict()
    assert json.loads(json.dumps(payload, allow_nan=False)) == payload
    assert set(payload['faces']) == {'x0_low', 'x0_high', 'x1_low', 'x1_high'}


def test_the_brief_line_carries_the_proof_the_radius_and_the_time():
    """The log line: short, and its figures are the certificate's own."""
    net = tanh_field(GOAL_2D, gain=8.0, directions=[[1, 0], [0, 1], [0.6, 0.8]])
    certificate = certify_field(*net, np.eye(2), GOAL_2D, LOW_2D, HIGH_2D)
    assert certificate.certified, certificate.statement
    brief = certificate.brief('m')
    match = re.fullmatch(r'proven \(interval grid, quadratic L, ball radius ([0-9.e+-]+) mm, '
                         r'([0-9.]+) s\)', brief)
    assert match, brief
    assert float(match[1]) == pytest.approx(1e3 * certificate.ball_radius, rel=5e-3)
    assert float(match[2]) == pytest.approx(certificate.time_s, abs=0.005)
    assert len(brief) <= 100 < len(certificate.statement)
    assert f'ball radius {certificate.ball_radius:.3g} rad,' in certificate.brief('rad')


def test_the_brief_line_of_a_failed_or_filter_proof_says_why_in_a_few_words():
    failed = make_certificate(certified=False, statement='not certified: long reasons',
                              cells_failed=3, border_cells_failed=2, cells_unresolved=4,
                              border_cells_unresolved=1, cell_budget_exhausted=True,
                              time_s=0.844, lyapunov='neural')
    assert failed.brief() == ('NOT proven (interval grid, neural L: 3 interior cells fail, 2 '
                              'face cells fail, 5 cells unchecked, cell budget ran out; 0.84 s)')
    # A failure the counts do not show (the ball, the dense check) points to the statement.
    assert make_certificate(certified=False, statement='not certified: ball').brief() == (
        'NOT proven (interval grid, quadratic L: the report has the reason; 0.01 s)')
    assert make_certificate(proof='filter', lyapunov='wsaqf').brief() == (
        'proven (run-time safety filter, wsaqf L)')


def test_elm_with_100_neurons_is_certified():
    net = elm_fit_of_linear_field(GOAL_2D, [[1.0, -0.5], [0.5, 1.0]], LOW_2D, HIGH_2D,
                                  input_gain=6.0, regularization=1e-10)
    p_matrix = np.array([[1.0, 0.2], [0.2, 0.6]])
    certificate = certify_field(*net, p_matrix, GOAL_2D, LOW_2D, HIGH_2D)
    assert certificate.certified, certificate.statement
    assert certificate.hidden_neurons == 100
    # ridge regression leaves v(x*) != 0: the claim then names the equilibrium's offset
    assert certificate.goal_velocity_norm > 0
    assert 0 < certificate.equilibrium_radius < certificate.ball_radius


def test_three_dimensional_field_is_certified():
    goal = np.array([0.1, -0.2, 0.3])
    net = tanh_field(goal, gain=6.0)
    certificate = certify_field(*net, np.diag([1.0, 0.5, 0.2]), goal, -np.ones(3), np.ones(3),
                                axis_names=['x', 'y', 'z'])
    assert certificate.certified, certificate.statement
    assert set(certificate.faces) == {f'{a}_{s}' for a in 'xyz' for s in ('low', 'high')}
    assert all(face['cells_checked'] > 0 for face in certificate.faces.values())


def test_one_dimensional_field_is_certified():
    net = tanh_field([0.2], gain=5.0)
    certificate = certify_field(*net, np.eye(1), [0.2], [-1.0], [1.0])
    assert certificate.certified, certificate.statement
    assert set(certificate.faces) == {'x0_low', 'x0_high'}


@pytest.mark.parametrize('scale', [1e-3, 1e3])
def test_certificate_is_invariant_to_the_units(scale):
    # x' = s x: A' = A / s, C' = s C (velocities scale too); P, b unchanged.
    a_matrix, b_vector, c_matrix = elm_fit_of_linear_field(
        GOAL_2D, [[1.0, -0.5], [0.5, 1.0]], LOW_2D, HIGH_2D, input_gain=6.0)
    reference = certify_field(a_matrix, b_vector, c_matrix, np.eye(2), GOAL_2D, LOW_2D,
                              HIGH_2D)
    scaled = certify_field(a_matrix / scale, b_vector, scale * c_matrix, np.eye(2),
                           scale * GOAL_2D, scale * LOW_2D, scale * HIGH_2D)
    # The same proof, cell for cell: measured (True, 266, 64) in both units under every
    # OPENBLAS_CORETYPE native/Haswell/SkylakeX/Sandybridge x OPENBLAS_NUM_THREADS 1/2
    # (test/benchmarks/numeric_spread.py).
    assert scaled.certified == reference.certified
    assert scaled.cells_checked == reference.cells_checked
    assert scaled.border_cells_checked == reference.border_cells_checked
    assert scaled.ball_radius == pytest.approx(scale * reference.ball_radius, rel=1e-9)


def test_spurious_attractor_is_refuted_in_the_right_slab():
    net = add_bump(tanh_field(GOAL_2D, gain=8.0), axis=0, start=0.5, stop=0.8, push=2.0)
    velocity = velocity_of(net)
    assert velocity(np.array([0.65, -0.2]))[0, 0] > 0  # points away from x* in the slab
    certificate = certify_field(*net, np.eye(2), GOAL_2D, LOW_2D, HIGH_2D)
    assert not certificate.certified
    assert certificate.counterexample_cells > 0
    assert 'dL/dt < 0 not proven' in certificate.statement
    assert certificate.border_cells_failed == 0  # the faces are fine
    for cell in certificate.failing_cells:
        assert cell['centre_value'] >= 0
        assert 0.45 <= cell['low'][0] and cell['high'][0] <= 0.9, cell


def test_field_pointing_out_of_one_face_is_located():
    net = add_step(tanh_field(GOAL_2D, gain=8.0), axis=1, threshold=0.9, push=3.0)
    certificate = certify_field(*net, np.eye(2), GOAL_2D, LOW_2D, HIGH_2D)
    assert not certificate.certified
    assert certificate.faces['x1_high']['cells_failed'] > 0
    for name in ('x0_low', 'x0_high', 'x1_low'):
        assert certificate.faces[name]['cells_failed'] == 0, name
    assert certificate.failing_border_cells
    assert {cell['face'] for cell in certificate.failing_border_cells} == {'x1_high'}
    assert 'face x1_high' in certificate.statement


def test_counterexample_points_are_real_violations_with_outward_normals():
    net = add_step(add_bump(tanh_field(GOAL_2D, gain=8.0), 0, 0.5, 0.8, 2.0), axis=1,
                   threshold=0.9, push=3.0)
    certificate = certify_field(*net, np.eye(2), GOAL_2D, LOW_2D, HIGH_2D)
    interior, border, normals = counterexample_points(certificate.to_dict())
    assert len(interior) and len(border) == len(normals) > 0
    velocity = velocity_of(net)
    rates = np.sum((interior - GOAL_2D) * velocity(interior), axis=1)
    assert np.all(rates >= 0)
    assert_array_less(0.0, np.sum(normals * velocity(border), axis=1))
    np.testing.assert_array_equal(normals, np.tile([0.0, 1.0], (len(normals), 1)))
    np.testing.assert_array_equal(border[:, 1], 1.0)


def test_unstable_linearisation_is_not_certified():
    a_matrix, b_vector, c_matrix = tanh_field(GOAL_2D)
    certificate = certify_field(a_matrix, b_vector, -c_matrix, np.eye(2), GOAL_2D, LOW_2D,
                                HIGH_2D)
    assert not certificate.certified
    assert certificate.decay_rate < 0
    assert 'not negative definite' in certificate.statement


def test_goal_offset_beyond_the_linearisation_is_not_certified():
    # A constant drift moves the equilibrium off x*: small drift = certified with the offset
    # bounded, large drift = refused.
    def drifted(push):
        a_matrix, b_vector, c_matrix = tanh_field(GOAL_2D, gain=2.0)
        return (np.vstack([a_matrix, np.zeros((1, 2))]), np.concatenate([b_vector, [40.0]]),
                np.hstack([c_matrix, [[push], [0.0]]]))

    small = certify_field(*drifted(1e-6), np.eye(2), GOAL_2D, LOW_2D, HIGH_2D)
    assert small.certified, small.statement
    true_offset = np.arctanh(1e-6)  # v_0 = -tanh(e_0) + 1e-6 = 0
    assert small.equilibrium_radius >= true_offset
    large = certify_field(*drifted(0.3), np.eye(2), GOAL_2D, LOW_2D, HIGH_2D)
    assert not large.certified


def test_cell_budget_exhausted_is_never_certified_and_the_verdict_is_deterministic():
    net = elm_fit_of_linear_field(GOAL_2D, [[1.0, -0.5], [0.5, 1.0]], LOW_2D, HIGH_2D)
    full = certify_field(*net, np.eye(2), GOAL_2D, LOW_2D, HIGH_2D)
    assert full.certified and full.cell_budget > 0 and not full.timed_out
    used = full.cells_checked + full.border_cells_checked
    exact = certify_field(*net, np.eye(2), GOAL_2D, LOW_2D, HIGH_2D, cell_budget=used)
    assert exact.certified
    short = certify_field(*net, np.eye(2), GOAL_2D, LOW_2D, HIGH_2D, cell_budget=used - 1)
    assert not short.certified and not short.timed_out and short.cell_budget_exhausted
    assert not full.cell_budget_exhausted
    assert 'cell budget' in short.statement
    again = certify_field(*net, np.eye(2), GOAL_2D, LOW_2D, HIGH_2D, cell_budget=used - 1)
    assert again.statement == short.statement and again.cells_checked == short.cells_checked


def _verdict(certificate):
    """Everything a certificate says except how long it took."""
    content = certificate.to_dict()
    content.pop('time_s')
    content['statement'] = re.sub(r'[0-9.]+ s\b', '<seconds>', content['statement'])
    return content


def test_the_verdict_is_the_same_with_four_busy_processes_beside_it():
    goal = np.array([0.1, -0.2, 0.3])
    net = tanh_field(goal, gain=6.0)
    arguments = (np.diag([1.0, 0.5, 0.2]), goal, -np.ones(3), np.ones(3))
    # A budget the proof needs most of: a wall-clock budget would cut it short under load.
    idle = certify_field(*net, *arguments)
    budget = idle.cells_checked + idle.border_cells_checked
    quiet = certify_field(*net, *arguments, cell_budget=budget - 1)
    busy = [subprocess.Popen([sys.executable, '-c', 'while True: pass'])
            for _ in range(4)]
    try:
        loaded_full = certify_field(*net, *arguments)
        loaded_short = certify_field(*net, *arguments, cell_budget=budget - 1)
    finally:
        for process in busy:
            process.kill()
            process.wait()
    assert idle.certified and not quiet.certified and quiet.cell_budget_exhausted
    assert _verdict(loaded_full) == _verdict(idle)
    assert _verdict(loaded_short) == _verdict(quiet)


def test_time_budget_exhausted_is_never_certified():
    net = elm_fit_of_linear_field(GOAL_2D, [[1.0, -0.5], [0.5, 1.0]], LOW_2D, HIGH_2D)
    certificate = certify_field(*net, np.eye(2), GOAL_2D, LOW_2D, HIGH_2D, time_budget=0.0)
    assert not certificate.certified
    assert certificate.timed_out
    assert 'time budget' in certificate.statement


@pytest.mark.parametrize(('change', 'message'), [
    ({'P': -np.eye(2)}, 'positive definite'),
    ({'P': np.array([[1.0, 0.5], [0.0, 1.0]])}, 'symmetric'),
    ({'goal': np.array([1.5, 0.0])}, 'strictly inside'),
    ({'goal': np.array([1.0, 0.0])}, 'strictly inside'),
    ({'b': np.zeros(3)}, 'b must have shape'),
    ({'low': np.array([np.nan, -1.0])}, 'NaN'),
])
def test_bad_input_is_rejected_with_a_clear_error(change, message):
    a_matrix, b_vector, c_matrix = tanh_field(GOAL_2D)
    arguments = {'A': a_matrix, 'b': b_vector, 'C': c_matrix, 'P': np.eye(2), 'goal': GOAL_2D,
                 'low': LOW_2D, 'high': HIGH_2D}
    arguments.update(change)
    with pytest.raises(ValueError, match=message):
        certify_field(**arguments)


# --- dense check --------------------------------------------------------------------------

def test_dense_check_passes_on_a_stable_field_and_is_reproducible():
    velocity = velocity_of(tanh_field(GOAL_2D, gain=8.0))
    first = dense_check(velocity, np.eye(2), GOAL_2D, LOW_2D, HIGH_2D, n_points=20_000,
                        seed=4, exclusion_radius=0.01)
    again = dense_check(velocity, np.eye(2), GOAL_2D, LOW_2D, HIGH_2D, n_points=20_000,
                        seed=4, exclusion_radius=0.01)
    assert first == again
    assert first['passed']
    assert first['lyapunov_violations'] == 0 and first['border_violations'] == 0
    assert first['worst_lyapunov_rate'] < 0 and first['worst_border_normal_velocity'] < 0
    # the exclusion ball's share of Omega, pi r^2 / 4, is what was skipped
    assert first['n_excluded'] == pytest.approx(20_000 * np.pi * 0.01**2 / 4, abs=10)


def test_dense_check_finds_the_spurious_slab_and_the_leaking_face():
    slab = velocity_of(add_bump(tanh_field(GOAL_2D, gain=8.0), 0, 0.5, 0.8, 2.0))
    result = dense_check(slab, np.eye(2), GOAL_2D, LOW_2D, HIGH_2D, n_points=20_000,
                         exclusion_radius=0.01)
    assert not result['passed']
    # the violating share of Omega, measured independently on a fine grid
    axis = np.linspace(-1, 1, 401)
    grid = np.stack(np.meshgrid(axis, axis), axis=-1).reshape(-1, 2)
    outside = np.linalg.norm(grid - GOAL_2D, axis=1) > 0.01
    violating = (np.sum((grid - GOAL_2D) * slab(grid), axis=1) >= 0) & outside
    assert np.all((grid[violating, 0] > 0.4) & (grid[violating, 0] < 0.9))
    expected = 20_000 * np.count_nonzero(violating) / len(grid)
    assert result['lyapunov_violations'] == pytest.approx(expected, rel=0.1)
    assert 0.5 < result['worst_lyapunov_point'][0] < 0.8
    assert result['border_violations'] == 0

    leak = velocity_of(add_step(tanh_field(GOAL_2D, gain=8.0), 1, 0.9, 3.0))
    result = dense_check(leak, np.eye(2), GOAL_2D, LOW_2D, HIGH_2D, n_points=20_000,
                         exclusion_radius=0.01)
    assert result['border_violations'] > 0
    assert result['worst_border_point'][1] == 1.0


def test_dense_check_rejects_a_velocity_function_of_the_wrong_shape():
    with pytest.raises(ValueError, match='velocity_fn returned shape'):
        dense_check(lambda x: x[:, :1], np.eye(2), GOAL_2D, LOW_2D, HIGH_2D, n_points=10,
                    exclusion_radius=0.0)
