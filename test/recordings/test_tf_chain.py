"""TF composition: quaternion helpers, chain search and the timing rule (pure numpy)."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.spatial.transform import Rotation, Slerp

from stable_vf_ros.core.quaternion import (
    conjugate,
    multiply,
    normalized,
    normalized_scalar,
    rotate,
    slerp,
)
from stable_vf_ros.recordings.tf_chain import (
    ChainStep,
    LinkSamples,
    TfChainError,
    compose,
    find_chain,
)

RNG_SEED = 7


def _random_rotations(n: int, seed: int = RNG_SEED) -> Rotation:
    return Rotation.random(n, random_state=seed)


def _link(parent: str, child: str, stamps: np.ndarray, translations: np.ndarray,
          rotations: np.ndarray, static: bool = False) -> LinkSamples:
    return LinkSamples(parent, child, static, np.asarray(stamps, float),
                       np.asarray(translations, float), np.asarray(rotations, float))


def assert_same_rotation(got: np.ndarray, expected: np.ndarray) -> None:
    """Compare quaternions (n, 4) up to sign (q and -q are one rotation)."""
    signs = np.sign(np.sum(got * expected, axis=1))[:, None]
    assert_allclose(got * signs, expected, atol=1e-12)


def _by_child(*links: LinkSamples) -> dict[str, list[LinkSamples]]:
    table: dict[str, list[LinkSamples]] = {}
    for link in links:
        table.setdefault(link.child, []).append(link)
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
    one = np.zeros(1)
    identity = np.array([[0.0, 0.0, 0.0, 1.0]])
    origin = np.zeros((1, 3))
    world_base = _link('world', 'base', one, origin, identity)
    base_arm = _link('base', 'arm', one, origin, identity)
    arm_tool = _link('arm', 'tool', one, origin, identity)
    base_cam = _link('base', 'camera', one, origin, identity)
    links = _by_child(world_base, base_arm, arm_tool, base_cam)
    down = find_chain(links, 'world', 'tool')
    assert [(s.link.name, s.inverted) for s in down] == [
        ('world->base', False), ('base->arm', False), ('arm->tool', False)]
    up = find_chain(links, 'tool', 'world')
    assert [(s.link.name, s.inverted) for s in up] == [
        ('arm->tool', True), ('base->arm', True), ('world->base', True)]
    across = find_chain(links, 'camera', 'tool')
    assert [(s.link.name, s.inverted) for s in across] == [
        ('base->camera', True), ('base->arm', False), ('arm->tool', False)]


def test_find_chain_errors() -> None:
    one = np.zeros(1)
    identity = np.array([[0.0, 0.0, 0.0, 1.0]])
    origin = np.zeros((1, 3))
    links = _by_child(_link('world', 'tool', one, origin, identity),
                      _link('map', 'robot', one, origin, identity))
    with pytest.raises(TfChainError, match="'world' and 'robot' are not connected"):
        find_chain(links, 'world', 'robot')
    with pytest.raises(TfChainError, match='same frame'):
        find_chain(links, 'tool', 'tool')
    two_parents = _by_child(_link('world', 'tool', one, origin, identity),
                            _link('map', 'tool', one, origin, identity))
    with pytest.raises(TfChainError, match=r"frame 'tool' has several parents.*\['map', 'world'\]"):
        find_chain(two_parents, 'world', 'tool')
    cycle = _by_child(_link('a', 'b', one, origin, identity), _link('b', 'a', one, origin,
                                                                    identity))
    with pytest.raises(TfChainError, match='cycle'):
        find_chain(cycle, 'b', 'x')


def test_compose_matches_scipy_products_and_inverse_is_identity() -> None:
    n = 25
    stamps = np.linspace(0.0, 1.0, n)
    rng = np.random.default_rng(5)
    r1, r2 = _random_rotations(n, 8), _random_rotations(n, 9)
    t1, t2 = rng.normal(size=(n, 3)), rng.normal(size=(n, 3))
    first = _link('world', 'base', stamps, t1, r1.as_quat())
    second = _link('base', 'tool', stamps, t2, r2.as_quat())
    track = compose([ChainStep(first, False), ChainStep(second, False)])
    assert_allclose(track.positions, t1 + r1.apply(t2), atol=1e-12)
    expected_q = (r1 * r2).as_quat()
    assert_same_rotation(track.orientations, expected_q)
    back = compose([ChainStep(second, True), ChainStep(first, True)])
    # T_tool_world applied to the tool origin in world gives the origin back.
    assert_allclose(back.positions + rotate(back.orientations, track.positions), 0.0,
                    atol=1e-12)


def test_timing_rule_driving_link_interpolation_and_dropping() -> None:
    fast = np.linspace(0.0, 2.0, 21)  # 10 Hz, the driving link
    slow = np.array([0.5, 1.0, 1.5])   # covers only part of the driving stamps
    static = _link('world', 'base', np.zeros(1), [[0.0, 0.0, 1.0]],
                   [[0.0, 0.0, 0.0, 1.0]], static=True)
    middle = _link('base', 'arm', slow, [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0]],
                   np.tile([0.0, 0.0, 0.0, 1.0], (3, 1)))
    tip = _link('arm', 'tool', fast, np.zeros((21, 3)), np.tile([0.0, 0.0, 0.0, 1.0], (21, 1)))
    track = compose([ChainStep(static, False), ChainStep(middle, False), ChainStep(tip, False)])
    inside = (fast >= 0.5) & (fast <= 1.5)
    assert_allclose(track.stamps, fast[inside])
    # Linear interpolation of the middle link: x = 2 (t - 0.5) on [0.5, 1.5], z from the static.
    assert_allclose(track.positions[:, 0], 2.0 * (fast[inside] - 0.5), atol=1e-12)
    assert_allclose(track.positions[:, 2], 1.0)
    assert track.notes[0].startswith('TF chain world->base * base->arm * arm->tool: stamps '
                                     'from arm->tool (21 transforms)')
    assert 'interpolated (linear / slerp) at those stamps: base->arm' in track.notes
    assert f'dropped {int((~inside).sum())} stamps outside the recorded span of the other ' \
           'links' in track.notes


def test_rotation_interpolation_is_slerp() -> None:
    stamps = np.array([0.0, 1.0])
    ends = _random_rotations(2, 11)
    coarse = _link('world', 'arm', stamps, np.zeros((2, 3)), ends.as_quat())
    fine_stamps = np.linspace(0.0, 1.0, 5)
    fine = _link('arm', 'tool', fine_stamps, np.zeros((5, 3)), np.tile([0.0, 0.0, 0.0, 1.0],
                                                                        (5, 1)))
    track = compose([ChainStep(coarse, False), ChainStep(fine, False)])
    expected = Slerp(stamps, ends)(fine_stamps).as_quat()
    assert_same_rotation(track.orientations, expected)


def test_all_static_chain_is_an_error() -> None:
    static = _link('world', 'cam', np.zeros(1), np.zeros((1, 3)), [[0.0, 0.0, 0.0, 1.0]],
                   static=True)
    with pytest.raises(TfChainError, match='static: no motion'):
        compose([ChainStep(static, False)])
