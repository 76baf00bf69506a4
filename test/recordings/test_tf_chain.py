"""The timing rule of recorded TF chains (numpy; the chain core: test/core/test_tf_tree.py)."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.spatial.transform import Rotation, Slerp

from stable_vf_ros.core.tf_tree import ChainStep, TfChainError
from stable_vf_ros.recordings.tf_chain import ComposedTrack, LinkSamples, compose_recorded


def _link(parent: str, child: str, stamps: np.ndarray, translations: np.ndarray,
          rotations: np.ndarray, static: bool = False) -> LinkSamples:
    return LinkSamples(parent, child, static, np.asarray(stamps, float),
                       np.asarray(translations, float), np.asarray(rotations, float))


def _compose(*links: LinkSamples) -> ComposedTrack:
    steps = [ChainStep(link.parent, link.child, False) for link in links]
    return compose_recorded(steps, {(link.parent, link.child): link for link in links})


def assert_same_rotation(got: np.ndarray, expected: np.ndarray) -> None:
    """Compare quaternions (n, 4) up to sign (q and -q are one rotation)."""
    signs = np.sign(np.sum(got * expected, axis=1))[:, None]
    assert_allclose(got * signs, expected, atol=1e-12)


def test_timing_rule_driving_link_interpolation_and_dropping() -> None:
    fast = np.linspace(0.0, 2.0, 21)  # 10 Hz, the driving link
    slow = np.array([0.5, 1.0, 1.5])   # covers only part of the driving stamps
    static = _link('world', 'base', np.zeros(1), [[0.0, 0.0, 1.0]],
                   [[0.0, 0.0, 0.0, 1.0]], static=True)
    middle = _link('base', 'arm', slow, [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0]],
                   np.tile([0.0, 0.0, 0.0, 1.0], (3, 1)))
    tip = _link('arm', 'tool', fast, np.zeros((21, 3)), np.tile([0.0, 0.0, 0.0, 1.0], (21, 1)))
    track = _compose(static, middle, tip)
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
    ends = Rotation.random(2, random_state=11)
    coarse = _link('world', 'arm', stamps, np.zeros((2, 3)), ends.as_quat())
    fine_stamps = np.linspace(0.0, 1.0, 5)
    fine = _link('arm', 'tool', fine_stamps, np.zeros((5, 3)), np.tile([0.0, 0.0, 0.0, 1.0],
                                                                        (5, 1)))
    track = _compose(coarse, fine)
    expected = Slerp(stamps, ends)(fine_stamps).as_quat()
    assert_same_rotation(track.orientations, expected)


def test_all_static_chain_is_an_error() -> None:
    static = _link('world', 'cam', np.zeros(1), np.zeros((1, 3)), [[0.0, 0.0, 0.0, 1.0]],
                   static=True)
    with pytest.raises(TfChainError, match='static: no motion') as caught:
        _compose(static)
    assert caught.value.reason == 'no_common_time'
