"""TF trees: quaternion helpers, chain search and composition (pure numpy)."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.spatial.transform import Rotation, Slerp

from stable_vf_ros.core import quaternion as quat
from stable_vf_ros.core.quaternion import (
    conjugate,
    multiply,
    normalized,
    normalized_scalar,
    rotate,
    slerp,
)
from stable_vf_ros.core.tf_tree import (
    COMPOSE_CHUNK,
    CYCLE,
    NOT_CONNECTED,
    SAME_FRAME,
    SEVERAL_PARENTS,
    UNKNOWN_FRAME,
    ChainStep,
    TfChainError,
    compose,
    find_chain,
    interpolate,
)

RNG_SEED = 7


def _random_rotations(n: int, seed: int = RNG_SEED) -> Rotation:
    return Rotation.random(n, random_state=seed)


def assert_same_rotation(got: np.ndarray, expected: np.ndarray) -> None:
    """Compare quaternions (n, 4) up to sign (q and -q are one rotation)."""
    signs = np.sign(np.sum(got * expected, axis=1))[:, None]
    assert_allclose(got * signs, expected, atol=1e-12)


def _parents(*links: str) -> dict[str, set[str]]:
    """``'a->b'`` names -> the child-to-parents table find_chain takes."""
    table: dict[str, set[str]] = {}
    for link in links:
        parent, child = link.split('->')
        table.setdefault(child, set()).add(parent)
    return table


def test_quaternion_helpers_match_scipy() -> None:
    a, b = _random_rotations(50, 1), _random_rotations(50, 2)
    vectors = np.random.default_rng(3).normal(size=(50, 3))
    assert_same_rotation(multiply(a.as_quat(), b.as_quat()), (a * b).as_quat())
    assert_allclose(rotate(a.as_quat(), vectors), a.apply(vectors), atol=1e-12)
    assert_allclose(rotate(conjugate(a.as_quat()), a.apply(vectors)), vectors,
                    atol=1e-12)


def test_slerp_matches_scipy_and_takes_the_short_way() -> None:
    ends = _random_rotations(2, 4)
    fractions = np.linspace(0.0, 1.0, 11)
    expected = Slerp([0.0, 1.0], ends)(fractions).as_quat()
    q0 = np.tile(ends.as_quat()[0], (11, 1))
    q1 = np.tile(ends.as_quat()[1], (11, 1))
    for sign in (1.0, -1.0):  # q and -q are the same rotation
        assert_same_rotation(slerp(q0, sign * q1, fractions), expected)


def test_one_convention_unit_norm_and_w_non_negative() -> None:
    got = normalized(np.array([[0.0, 0.0, 2.0, 0.0], [0.0, 0.6, 0.0, -0.8], [1.0, 1.0, 1.0, 1.0]]))
    assert_allclose(got, [[0.0, 0.0, 1.0, 0.0], [0.0, -0.6, 0.0, 0.8], [0.5, 0.5, 0.5, 0.5]])
    assert_allclose(normalized([0.0, 0.0, 0.0, -3.0]), [0.0, 0.0, 0.0, 1.0])
    assert_allclose(normalized_scalar(0.0, 0.6, 0.0, -0.8), (0.0, -0.6, 0.0, 0.8))
    assert normalized_scalar(0.0, 0.0, 0.0, 0.5) is None  # not rounding: a broken message
    assert normalized_scalar(float('nan'), 0.0, 0.0, 1.0) is None
    for bad in ([0.0, 0.0, 0.0, 0.0], [float('nan'), 0.0, 0.0, 1.0]):
        with pytest.raises(ValueError, match='cannot normalize'):
            normalized(np.array([[0.0, 0.0, 0.0, 1.0], bad]))


def test_find_chain_through_common_ancestor() -> None:
    links = _parents('world->base', 'base->arm', 'arm->tool', 'base->camera')
    down = find_chain(links, 'world', 'tool')
    assert [(s.name, s.inverted) for s in down] == [
        ('world->base', False), ('base->arm', False), ('arm->tool', False)]
    up = find_chain(links, 'tool', 'world')
    assert [(s.name, s.inverted) for s in up] == [
        ('arm->tool', True), ('base->arm', True), ('world->base', True)]
    across = find_chain(links, 'camera', 'tool')
    assert [(s.name, s.inverted) for s in across] == [
        ('base->camera', True), ('base->arm', False), ('arm->tool', False)]


def _error(links: dict[str, set[str]], source: str, target: str) -> TfChainError:
    with pytest.raises(TfChainError) as caught:
        find_chain(links, source, target)
    return caught.value


def test_find_chain_errors_name_the_frame_and_the_reason() -> None:
    links = _parents('world->tool', 'map->robot')
    error = _error(links, 'world', 'robot')
    assert (error.reason, error.frame) == (NOT_CONNECTED, 'robot')
    assert "frames 'world' and 'robot' are not connected in TF (roots 'world' and 'map')" \
        in str(error)
    error = _error(links, 'world', 'gripper')
    assert (error.reason, error.frame) == (UNKNOWN_FRAME, 'gripper')
    assert str(error) == ("frame 'gripper' is not in TF (frames: 'map', 'robot', 'tool', "
                          "'world')")
    assert _error(links, 'camera', 'tool').frame == 'camera'
    error = _error(links, 'tool', 'tool')
    assert (error.reason, error.frame) == (SAME_FRAME, 'tool')
    error = _error(_parents('world->tool', 'map->tool'), 'world', 'tool')
    assert (error.reason, error.frame) == (SEVERAL_PARENTS, 'tool')
    assert "frame 'tool' has several parents in TF: ['map', 'world']" in str(error)
    error = _error(_parents('a->b', 'b->a', 'a->x'), 'b', 'x')
    assert error.reason == CYCLE
    assert 'cycle' in str(error)


def test_compose_matches_scipy_products_and_inverse_is_identity() -> None:
    n = 25
    rng = np.random.default_rng(5)
    r1, r2 = _random_rotations(n, 8), _random_rotations(n, 9)
    t1, t2 = rng.normal(size=(n, 3)), rng.normal(size=(n, 3))
    positions, orientations = compose(np.stack([t1, t2]), np.stack([r1.as_quat(), r2.as_quat()]),
                                      np.array([False, False]))
    assert_allclose(positions, t1 + r1.apply(t2), atol=1e-12)
    assert_same_rotation(orientations, (r1 * r2).as_quat())
    assert np.all(orientations[:, 3] >= 0.0)
    back, back_q = compose(np.stack([t2, t1]), np.stack([r2.as_quat(), r1.as_quat()]),
                           np.array([True, True]))
    # T_tool_world applied to the tool origin in world gives the origin back.
    assert_allclose(back + rotate(back_q, positions), 0.0, atol=1e-12)
    assert_same_rotation(multiply(back_q, orientations), np.tile([0.0, 0.0, 0.0, 1.0], (n, 1)))


def test_compose_of_long_chains_and_many_times_in_chunks() -> None:
    """More times than one chunk and a mixed-direction chain of five links."""
    n, k = COMPOSE_CHUNK + 7, 5
    rng = np.random.default_rng(6)
    rotations = [_random_rotations(n, 20 + i) for i in range(k)]
    translations = rng.normal(size=(k, n, 3))
    inverted = np.array([True, False, False, True, False])
    positions, orientations = compose(translations, np.stack([r.as_quat() for r in rotations]),
                                      inverted)
    expected_r, expected_t = Rotation.identity(n), np.zeros((n, 3))
    for r, t, flip in zip(rotations, translations, inverted, strict=True):
        if flip:
            r, t = r.inv(), -r.inv().apply(t)
        expected_t = expected_t + expected_r.apply(t)
        expected_r = expected_r * r
    assert_allclose(positions, expected_t, atol=1e-12)
    assert_same_rotation(orientations, expected_r.as_quat())


def test_rotation_matrices_round_trip_on_every_branch() -> None:
    # Random rotations and half turns about each axis (where w, then x, y or z is largest).
    half_turns = Rotation.from_rotvec(np.pi * np.eye(3) * (1.0 - 1e-9))
    rotations = Rotation.concatenate([_random_rotations(200, 12), half_turns,
                                      Rotation.identity()])
    matrices = quat.to_matrix(rotations.as_quat())
    assert_allclose(matrices, rotations.as_matrix(), atol=1e-12)
    back = quat.from_matrix(matrices)
    assert_same_rotation(back, rotations.as_quat())
    assert np.all(back[:, 3] >= 0.0)
    assert_allclose(np.linalg.norm(back, axis=1), 1.0, atol=1e-15)


def test_interpolate_is_linear_and_slerp_and_never_extrapolates() -> None:
    stamps = np.array([1.0, 2.0, 4.0])
    ends = _random_rotations(3, 11)
    translations = np.array([[0.0, 0.0, 0.0], [1.0, 2.0, 3.0], [3.0, 2.0, 1.0]])
    times = np.array([0.5, 1.0, 1.5, 3.0, 4.0, 4.5])
    got_t, got_q, valid = interpolate(stamps, translations, ends.as_quat(), times)
    assert valid.tolist() == [False, True, True, True, True, False]
    assert_allclose(got_t[valid], [[0.0, 0.0, 0.0], [0.5, 1.0, 1.5], [2.0, 2.0, 2.0],
                                   [3.0, 2.0, 1.0]], atol=1e-12)
    assert_same_rotation(got_q[valid], Slerp(stamps, ends)(times[valid]).as_quat())
    one_t, _, one_valid = interpolate(stamps[:1], translations[:1], ends.as_quat()[:1],
                                      np.array([0.0, 1.0]))
    assert one_valid.tolist() == [False, True]
    assert_allclose(one_t, np.zeros((2, 3)))


def test_chain_step_names() -> None:
    assert ChainStep('a', 'b', True).name == 'a->b'
