"""Quaternion helpers of the learned orientation: J_r, hemisphere continuity, batched log."""

from __future__ import annotations

import numpy as np
from numpy.testing import assert_allclose

from stable_vf_ros.core import quaternion as quat
from stable_vf_ros.core.evaluation import orientation_fidelity


def test_right_jacobian_matches_finite_differences_of_exp() -> None:
    rng = np.random.default_rng(3)
    # Random vectors up to 3 rad, and tiny ones (the series branch).
    vectors = np.vstack([rng.uniform(-1.7, 1.7, (20, 3)), 1e-6 * rng.standard_normal((3, 3))])
    h = 1e-6
    for r in vectors:
        # exp(r)^-1 exp(r + h e_i) = exp(h J_r(r) e_i + O(h^2)).
        numeric = np.column_stack([
            quat.log_map(quat.multiply(quat.conjugate(quat.exp_map(r)),
                                       quat.exp_map(r + h * e))) / h for e in np.eye(3)])
        assert_allclose(quat.right_jacobian(r), numeric, atol=1e-6)


def test_right_jacobian_of_zero_is_the_identity_and_keeps_r() -> None:
    assert_allclose(quat.right_jacobian(np.zeros(3)), np.eye(3))
    r = np.array([0.3, -1.1, 0.7])
    assert_allclose(quat.right_jacobian(r) @ r, r)  # turning about r itself


def test_hemisphere_continuity_undoes_sign_flips() -> None:
    angles = np.linspace(0.0, 2.5, 50)
    smooth = np.stack([quat.exp_map([0.0, angle, 0.0]) for angle in angles])
    flipped = smooth.copy()
    flipped[::3] *= -1.0
    flipped[20:] *= -1.0
    continuous = quat.hemisphere_continuous(flipped)
    assert np.all(np.sum(continuous[1:] * continuous[:-1], axis=1) > 0.0)
    assert_allclose(continuous, smooth * np.sign(continuous[0] @ smooth[0]))


def test_rotation_vectors_match_log_map_for_either_sign() -> None:
    rng = np.random.default_rng(4)
    q = quat.normalized(rng.standard_normal((30, 4)))
    expected = np.stack([quat.log_map(item) for item in q])
    assert_allclose(quat.rotation_vectors(q), expected, atol=1e-12)
    assert_allclose(quat.rotation_vectors(-q), expected, atol=1e-12)
    assert np.all(np.linalg.norm(expected, axis=1) <= np.pi + 1e-12)


def test_orientation_fidelity_measures_angles() -> None:
    profile = np.stack([quat.exp_map([0.0, 0.0, a]) for a in np.linspace(1.5, 0.0, 80)])
    same = orientation_fidelity(profile, -profile[::2])  # other sign and rate
    assert same['frechet_deg'] < 1.2 and same['dtw_per_point_deg'] < 1.0
    tilt = quat.exp_map([np.radians(7.0), 0.0, 0.0])
    off = orientation_fidelity(np.stack([quat.multiply(q, tilt) for q in profile]), profile)
    assert_allclose(off['frechet_deg'], 7.0, atol=1e-6)
