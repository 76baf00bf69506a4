"""The live TF buffer: chains, the latest common time, staleness, errors and bounded history."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.spatial.transform import Rotation, Slerp

from stable_vf_ros.core.tf_tree import (
    NO_COMMON_TIME,
    NOT_CONNECTED,
    SEVERAL_PARENTS,
    STALE,
    UNKNOWN_FRAME,
    TfChainError,
)
from stable_vf_ros.runtime.tf_buffer import ChainPose, InvalidTransformError, TfBuffer

# Epoch-sized stamps: float seconds would resolve them to ~0.2 us only.
T0 = 1_766_000_000_123_456_789
MS = 1_000_000
IDENTITY = (0.0, 0.0, 0.0, 1.0)


def assert_same_rotation(got: np.ndarray, expected: np.ndarray, atol: float = 1e-12) -> None:
    """Compare quaternions (4,) up to sign (q and -q are one rotation)."""
    sign = 1.0 if float(np.dot(got, expected)) >= 0.0 else -1.0
    assert_allclose(sign * np.asarray(got), expected, atol=atol)


def _arm(buffer: TfBuffer, stamps: list[int], seed: int = 3) -> dict[str, tuple[Rotation,
                                                                             np.ndarray]]:
    """world -> base (static), base -> link (dynamic), link -> ee (dynamic), base -> camera
    (static); return the random values of the last stamp per link."""
    rng = np.random.default_rng(seed)
    last: dict[str, tuple[Rotation, np.ndarray]] = {}
    for name in ('world->base', 'base->camera'):
        rotation = Rotation.random(random_state=rng.integers(1 << 30))
        translation = rng.normal(size=3)
        parent, child = name.split('->')
        buffer.add(parent, child, stamps[0], translation, rotation.as_quat(), static=True)
        last[name] = (rotation, translation)
    for stamp in stamps:
        for name in ('base->link', 'link->ee'):
            rotation = Rotation.random(random_state=rng.integers(1 << 30))
            translation = rng.normal(size=3)
            parent, child = name.split('->')
            assert buffer.add(parent, child, stamp, translation, rotation.as_quat(), static=False)
            last[name] = (rotation, translation)
    return last


def _product(*parts: tuple[Rotation, np.ndarray]) -> tuple[Rotation, np.ndarray]:
    rotation, translation = Rotation.identity(), np.zeros(3)
    for r, t in parts:
        translation = translation + rotation.apply(t)
        rotation = rotation * r
    return rotation, translation


def _inverse(part: tuple[Rotation, np.ndarray]) -> tuple[Rotation, np.ndarray]:
    return part[0].inv(), -part[0].inv().apply(part[1])


def _error(buffer: TfBuffer, base: str, ee: str, now_ns: int = T0,
           timeout: float = 1.0) -> TfChainError:
    with pytest.raises(TfChainError) as caught:
        buffer.lookup(base, ee, now_ns=now_ns, timeout=timeout)
    return caught.value


def test_chain_down_up_and_across_mixes_static_and_dynamic_links() -> None:
    buffer = TfBuffer()
    stamps = [T0 + k * 2 * MS for k in range(5)]
    last = _arm(buffer, stamps)
    down = buffer.lookup('world', 'ee', now_ns=stamps[-1], timeout=0.1)
    assert isinstance(down, ChainPose)
    assert (down.frame_id, down.child_frame, down.stamp_ns) == ('world', 'ee', stamps[-1])
    rotation, translation = _product(last['world->base'], last['base->link'], last['link->ee'])
    assert_allclose(down.position, translation, atol=1e-12)
    assert_same_rotation(down.orientation, rotation.as_quat())
    assert down.orientation[3] >= 0.0
    up = buffer.lookup('ee', 'world', now_ns=stamps[-1], timeout=0.1)
    rotation_up, translation_up = _inverse((rotation, translation))
    assert_allclose(up.position, translation_up, atol=1e-12)
    assert_same_rotation(up.orientation, rotation_up.as_quat())
    across = buffer.lookup('camera', 'ee', now_ns=stamps[-1], timeout=0.1)
    rotation_x, translation_x = _product(_inverse(last['base->camera']), last['base->link'],
                                         last['link->ee'])
    assert_allclose(across.position, translation_x, atol=1e-12)
    assert_same_rotation(across.orientation, rotation_x.as_quat())


def test_static_only_chain_has_the_newest_static_stamp_and_never_goes_stale() -> None:
    buffer = TfBuffer()
    buffer.add('world', 'base', T0, (1.0, 0.0, 0.0), IDENTITY, static=True)
    buffer.add('base', 'camera', T0 + 5 * MS, (0.0, 2.0, 0.0), IDENTITY, static=True)
    pose = buffer.lookup('world', 'camera', now_ns=T0 + 3_600 * 10**9, timeout=0.1)
    assert pose.stamp_ns == T0 + 5 * MS
    assert_allclose(pose.position, [1.0, 2.0, 0.0])
    # A static link is replaced by its next value.
    buffer.add('world', 'base', T0 + 9 * MS, (3.0, 0.0, 0.0), IDENTITY, static=True)
    assert buffer.transforms_held('world', 'base') == 1
    assert_allclose(buffer.lookup('world', 'camera', now_ns=T0, timeout=0.1).position,
                    [3.0, 2.0, 0.0])


def test_latest_common_time_interpolates_the_other_links_and_never_extrapolates() -> None:
    buffer = TfBuffer()
    angles = np.array([0.0, 0.4, 0.8])
    slow = [T0, T0 + 10 * MS, T0 + 20 * MS]  # base -> link at 100 Hz, one step ahead
    for stamp, x, angle in zip(slow, (0.0, 1.0, 2.0), angles, strict=True):
        buffer.add('base', 'link', stamp, (x, 0.0, 0.0),
                   Rotation.from_euler('z', angle).as_quat(), static=False)
    for k in range(4):  # link -> ee at 200 Hz up to 15 ms: the chain's latest common time
        buffer.add('link', 'ee', T0 + k * 5 * MS, (0.0, 0.0, 0.1 * k), IDENTITY, static=False)
    pose = buffer.lookup('base', 'ee', now_ns=T0 + 20 * MS, timeout=0.1)
    assert pose.stamp_ns == T0 + 15 * MS
    # base -> link halfway between its 10 ms and 20 ms samples: x = 1.5, slerp of the angles.
    rotation = Slerp([10.0, 20.0], Rotation.from_euler('z', angles[1:, None]))([15.0])[0]
    assert_allclose(pose.position, np.array([1.5, 0.0, 0.0]) + rotation.apply([0.0, 0.0, 0.3]),
                    atol=1e-12)
    assert_same_rotation(pose.orientation, rotation.as_quat())
    # A later ee transform moves the common time to base -> link's newest, used as it is.
    buffer.add('link', 'ee', T0 + 25 * MS, (0.0, 0.0, 0.5), IDENTITY, static=False)
    pose = buffer.lookup('base', 'ee', now_ns=T0 + 25 * MS, timeout=0.1)
    assert pose.stamp_ns == T0 + 20 * MS
    assert_allclose(pose.position, np.array([2.0, 0.0, 0.0]) + Rotation.from_euler('z', 0.8).apply(
        [0.0, 0.0, 0.4]), atol=1e-12)


def test_stale_link_is_named_with_its_age() -> None:
    buffer = TfBuffer()
    buffer.add('world', 'base', T0, (0.0, 0.0, 0.0), IDENTITY, static=True)
    buffer.add('base', 'link', T0, (0.0, 0.0, 0.0), IDENTITY, static=False)
    for stamp in (T0, T0 + 300 * MS):
        buffer.add('link', 'ee', stamp, (0.0, 0.0, 0.0), IDENTITY, static=False)
    now = T0 + 350 * MS
    error = _error(buffer, 'world', 'ee', now_ns=now, timeout=0.2)
    assert (error.reason, error.frame) == (STALE, 'base->link')
    assert str(error) == ('TF link base->link is stale: its newest transform is 0.350 s old '
                          '(tf_timeout 0.2 s)')
    # Within the timeout (at its edge) the chain composes.
    assert buffer.lookup('world', 'ee', now_ns=now, timeout=0.35).stamp_ns == T0


def test_unknown_frame_broken_chain_and_two_parents_name_the_frame() -> None:
    buffer = TfBuffer()
    buffer.add('world', 'base', T0, (0.0, 0.0, 0.0), IDENTITY, static=True)
    buffer.add('base', 'ee', T0, (0.0, 0.0, 0.0), IDENTITY, static=False)
    buffer.add('map', 'camera', T0, (0.0, 0.0, 0.0), IDENTITY, static=True)
    error = _error(buffer, 'world', 'tool0')
    assert (error.reason, error.frame) == (UNKNOWN_FRAME, 'tool0')
    assert "frame 'tool0' is not in TF (frames: 'base', 'camera', 'ee', 'map', 'world')" \
        == str(error)
    assert _error(buffer, 'odom', 'ee').frame == 'odom'
    error = _error(buffer, 'world', 'camera')
    assert (error.reason, error.frame) == (NOT_CONNECTED, 'camera')
    assert "frames 'world' and 'camera' are not connected in TF (roots 'world' and 'map')" \
        in str(error)
    # A second parent for ee: the chain through it is ambiguous.
    assert buffer.lookup('world', 'ee', now_ns=T0, timeout=0.1).stamp_ns == T0
    buffer.add('map', 'ee', T0, (0.0, 0.0, 0.0), IDENTITY, static=False)
    error = _error(buffer, 'world', 'ee')
    assert (error.reason, error.frame) == (SEVERAL_PARENTS, 'ee')
    assert "frame 'ee' has several parents in TF: ['base', 'map']" in str(error)
    # A chain that does not pass through ee is not affected.
    assert buffer.lookup('world', 'base', now_ns=T0, timeout=0.1).stamp_ns == T0


def test_bounded_history_window_count_order_and_replacement() -> None:
    buffer = TfBuffer(history=0.05, max_transforms=8)
    for k in range(20):  # 1 kHz for 19 ms: the count bound keeps the newest 8
        buffer.add('base', 'ee', T0 + k * MS, (float(k), 0.0, 0.0), IDENTITY, static=False)
    assert buffer.transforms_held('base', 'ee') == 8
    assert buffer.lookup('base', 'ee', now_ns=T0 + 19 * MS, timeout=0.1).position[0] == 19.0
    # Sparse stamps: the time window (50 ms from the newest) keeps fewer.
    buffer.add('base', 'ee', T0 + 60 * MS, (60.0, 0.0, 0.0), IDENTITY, static=False)
    assert buffer.transforms_held('base', 'ee') == 8  # 13..19 and 60 ms: the count bound again
    buffer.add('base', 'ee', T0 + 100 * MS, (100.0, 0.0, 0.0), IDENTITY, static=False)
    assert buffer.transforms_held('base', 'ee') == 2  # 60 and 100 ms
    # Older than the history: not taken; within it and out of order: inserted in order.
    assert not buffer.add('base', 'ee', T0 + 40 * MS, (0.0, 0.0, 0.0), IDENTITY, static=False)
    assert buffer.add('base', 'ee', T0 + 80 * MS, (80.0, 0.0, 0.0), IDENTITY, static=False)
    assert buffer.transforms_held('base', 'ee') == 3
    # The same stamp again replaces the transform.
    buffer.add('base', 'ee', T0 + 100 * MS, (101.0, 0.0, 0.0), IDENTITY, static=False)
    pose = buffer.lookup('base', 'ee', now_ns=T0 + 100 * MS, timeout=0.1)
    assert (pose.stamp_ns, pose.position[0]) == (T0 + 100 * MS, 101.0)
    assert buffer.transforms_held('base', 'ee') == 3


def test_full_history_takes_an_out_of_order_transform_in_place_of_the_oldest() -> None:
    buffer = TfBuffer(history=10.0, max_transforms=4)
    for k in (0, 2, 4, 6):
        buffer.add('a', 'b', T0 + k * MS, (float(k), 0.0, 0.0), IDENTITY, static=False)
    assert buffer.add('a', 'b', T0 + 3 * MS, (3.0, 0.0, 0.0), IDENTITY, static=False)
    assert buffer.transforms_held('a', 'b') == 4
    assert not buffer.add('a', 'b', T0 + 1 * MS, (1.0, 0.0, 0.0), IDENTITY, static=False)
    buffer.add('a', 'c', T0 + 3 * MS, (0.0, 0.0, 0.0), IDENTITY, static=False)
    # b at 3 ms (the common time) is the inserted sample, exactly.
    assert_allclose(buffer.lookup('c', 'b', now_ns=T0 + 6 * MS, timeout=1.0).position,
                    [3.0, 0.0, 0.0])


def test_no_common_time_when_the_histories_do_not_overlap() -> None:
    buffer = TfBuffer(history=0.01)
    buffer.add('world', 'base', T0, (0.0, 0.0, 0.0), IDENTITY, static=False)
    for k in range(5, 30, 5):
        buffer.add('base', 'ee', T0 + k * MS, (0.0, 0.0, 0.0), IDENTITY, static=False)
    error = _error(buffer, 'world', 'ee', now_ns=T0 + 30 * MS)
    assert (error.reason, error.frame) == (NO_COMMON_TIME, 'base->ee')
    assert 'newest of world->base' in str(error)


def test_invalid_transforms_are_refused_naming_the_link() -> None:
    buffer = TfBuffer()
    with pytest.raises(InvalidTransformError, match=r"'base'->'ee': rotation .* not a unit"):
        buffer.add('base', 'ee', T0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 0.5), static=False)
    with pytest.raises(InvalidTransformError, match="'base'->'ee': translation"):
        buffer.add('base', 'ee', T0, (float('nan'), 0.0, 0.0), IDENTITY, static=False)
    with pytest.raises(InvalidTransformError, match='two non-empty names'):
        buffer.add('base', 'base', T0, (0.0, 0.0, 0.0), IDENTITY, static=False)
    assert buffer.frames == frozenset()
    with pytest.raises(ValueError, match='history'):
        TfBuffer(history=0.0)
    with pytest.raises(ValueError, match='max_transforms'):
        TfBuffer(max_transforms=1)
