"""The simulated arm: kinematics against the Panda's DH table, MuJoCo's Jacobian against finite
differences, velocity tracking, damped least squares and joint limits (no ROS)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from stable_vf_ros.core.quaternion import conjugate, log_map, multiply, rotate
from stable_vf_ros.core.tf_tree import compose
from stable_vf_ros.sim import SimError, SimulatedArm, damped_least_squares
from stable_vf_ros.sim.arm import (
    FLANGE_OFFSET,
    LOWER_LIMITS,
    PANDA_DH,
    READY,
    TCP_OFFSET,
    UPPER_LIMITS,
    VELOCITY_LIMITS,
    arm_mjcf,
    limit_joint_velocities,
)

RNG_SEED = 3


def dh_flange(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Independent forward kinematics: the Panda's modified DH table, 4x4 matrices."""
    transform = np.eye(4)
    for (a, d, alpha), theta in zip(PANDA_DH, q, strict=True):
        ca, sa, ct, st = math.cos(alpha), math.sin(alpha), math.cos(theta), math.sin(theta)
        transform = transform @ np.array([[ct, -st, 0, a],
                                          [st * ca, ct * ca, -sa, -d * sa],
                                          [st * sa, ct * sa, ca, d * ca],
                                          [0, 0, 0, 1]])
    tcp = transform @ np.array([0, 0, FLANGE_OFFSET + TCP_OFFSET, 1])
    return tcp[:3], transform[:3, :3]


def random_configurations(count: int) -> np.ndarray:
    rng = np.random.default_rng(RNG_SEED)
    margin = 0.1
    return rng.uniform(LOWER_LIMITS + margin, UPPER_LIMITS - margin, size=(count, 7))


def rotation_of(quaternion: np.ndarray) -> np.ndarray:
    return np.stack([rotate(quaternion, axis) for axis in np.eye(3)], axis=1)


def test_ready_pose_is_the_pandas() -> None:
    arm = SimulatedArm()
    position, orientation = arm.ee_pose()
    # The Panda's TCP at the ready pose: 0.307 m in front of the base, 0.487 m up, hand down.
    assert_allclose(position, [0.30689, 0.0, 0.48688], atol=1e-5)
    assert_allclose(orientation, [0, 0, 0, 1], atol=1e-12)  # ee axes = base axes at READY
    _, flange = dh_flange(READY)
    assert_allclose(flange[:, 2], [0, 0, -1], atol=1e-12)


def test_forward_kinematics_match_the_dh_table() -> None:
    arm = SimulatedArm()
    _, flange_ready = dh_flange(READY)
    for q in random_configurations(20):
        arm.reset(q)
        position, orientation = arm.ee_pose()
        expected_position, flange = dh_flange(q)
        assert_allclose(position, expected_position, atol=1e-9)
        assert_allclose(rotation_of(orientation), flange @ flange_ready.T, atol=1e-9)
        assert abs(np.linalg.norm(orientation) - 1) < 1e-12 and orientation[3] >= 0


def test_tf_links_compose_to_the_ee_pose() -> None:
    """link0 -> ... -> link7 (the joints) -> ee (fixed), as robot_state_publisher would have
    them, compose to MuJoCo's site pose at any joint positions."""
    rng = np.random.default_rng(RNG_SEED)
    arm = SimulatedArm()
    fixed_translation, fixed_rotation = arm.ee_link()
    for _ in range(20):
        arm.reset(rng.uniform(LOWER_LIMITS, UPPER_LIMITS))
        translations, rotations = arm.joint_links()
        position, orientation = compose(
            np.vstack([translations, fixed_translation[None]])[:, None, :],
            np.vstack([rotations, fixed_rotation[None]])[:, None, :], np.zeros(8, dtype=bool))
        expected_position, expected_orientation = arm.ee_pose()
        assert_allclose(position[0], expected_position, atol=1e-12)
        assert_allclose(orientation[0], expected_orientation, atol=1e-12)
    # The joints turn the links: link1 in link0 is joint 1 about z, 0.333 m up.
    arm.reset(READY)
    translations, rotations = arm.joint_links()
    assert_allclose(translations[0], [0.0, 0.0, 0.333])
    assert_allclose(rotations[0], [0.0, 0.0, 0.0, 1.0])
    arm.reset(np.clip(READY + np.array([0.5, 0, 0, 0, 0, 0, 0]), LOWER_LIMITS, UPPER_LIMITS))
    assert_allclose(arm.joint_links()[1][0], [0.0, 0.0, math.sin(0.25), math.cos(0.25)])


def test_jacobian_matches_finite_differences() -> None:
    arm = SimulatedArm()
    step = 1e-6
    for q in random_configurations(10):
        arm.reset(q)
        jacobian = arm.jacobian()
        numeric = np.zeros((6, 7))
        for joint in range(7):
            ahead = q.copy()
            ahead[joint] += step
            behind = q.copy()
            behind[joint] -= step
            arm.reset(ahead)
            p_ahead, q_ahead = arm.ee_pose()
            arm.reset(behind)
            p_behind, q_behind = arm.ee_pose()
            numeric[:3, joint] = (p_ahead - p_behind) / (2 * step)
            # World-frame angular velocity: log(R(q+h) R(q-h)^T) / 2h.
            numeric[3:, joint] = log_map(multiply(q_ahead, conjugate(q_behind))) / (2 * step)
        assert_allclose(jacobian, numeric, atol=1e-6)
        assert not np.allclose(jacobian, 0)


def test_commanded_joint_velocities_are_tracked() -> None:
    arm = SimulatedArm()
    command = np.array([0.3, -0.2, 0.1, 0.4, -0.5, 0.2, 0.6])
    arm.command_joint_velocities(command)
    arm.step(10)  # 20 ms
    assert_allclose(arm.joint_velocities(), command, atol=0.02)
    start = arm.joint_positions()
    arm.step(250)  # 0.5 s more
    assert_allclose(arm.joint_positions() - start, 0.5 * command, atol=0.003)
    arm.stop()
    arm.step(20)
    assert np.abs(arm.joint_velocities()).max() < 1e-3


def test_joint_velocities_are_clipped_to_the_limits() -> None:
    assert_allclose(limit_joint_velocities(READY, 10 * VELOCITY_LIMITS), VELOCITY_LIMITS)
    at_upper = READY.copy()
    at_upper[3] = UPPER_LIMITS[3]
    assert limit_joint_velocities(at_upper, np.full(7, 1.0))[3] == 0.0
    assert limit_joint_velocities(at_upper, np.full(7, -1.0))[3] == -1.0
    arm = SimulatedArm()
    arm.command_joint_velocities([0, 0, 0, 2.0, 0, 0, 0])  # joint 4 towards its upper limit
    for _ in range(1000):  # 2 s: far past the limit at 2 rad/s without the clipping
        arm.command_joint_velocities([0, 0, 0, 2.0, 0, 0, 0])
        arm.step()
    assert arm.joint_positions()[3] <= UPPER_LIMITS[3] + 1e-3
    assert arm.joint_positions()[3] > UPPER_LIMITS[3] - 0.01


def test_damped_least_squares_tracks_a_twist() -> None:
    arm = SimulatedArm()
    linear, angular = np.array([0.05, -0.03, 0.04]), np.array([0.0, 0.1, 0.2])
    start, start_q = arm.ee_pose()
    for _ in range(500):  # 1 s, re-solved every step
        arm.command_twist(linear, angular, damping=0.01)
        arm.step()
    position, orientation = arm.ee_pose()
    assert_allclose(position - start, linear, atol=0.002)
    assert_allclose(log_map(multiply(orientation, conjugate(start_q))), angular, atol=0.005)


def test_damped_least_squares_holds_a_joint_at_its_limit_and_uses_the_others() -> None:
    arm = SimulatedArm()
    q = READY.copy()
    q[3] = UPPER_LIMITS[3] - 1e-4  # elbow stretched to its limit
    arm.reset(q)
    jacobian = arm.jacobian()
    twist = np.concatenate([-jacobian[:3, 3], [0, 0, 0]])  # the direction the elbow would go
    unconstrained = damped_least_squares(jacobian, twist, READY)
    limited = damped_least_squares(jacobian, twist, q)
    assert unconstrained[3] < -0.5 or unconstrained[3] > 0.5
    assert limited[3] <= (UPPER_LIMITS[3] - q[3]) / 0.05 + 1e-12
    achieved = jacobian @ limited
    assert np.dot(achieved[:3], twist[:3]) > 0  # still moves the way it was asked


def test_speeds_above_the_limits_are_scaled_keeping_the_direction() -> None:
    arm = SimulatedArm()
    jacobian = arm.jacobian()
    twist = np.array([3.0, 0, 0, 0, 0, 0])  # far beyond what the joints can do
    velocities = damped_least_squares(jacobian, twist, READY)
    assert np.all(np.abs(velocities) <= VELOCITY_LIMITS + 1e-12)
    achieved = jacobian @ velocities
    assert achieved[0] > 0.3 and np.linalg.norm(achieved[1:3]) < 0.05 * achieved[0]


def test_bad_input_is_refused_with_a_clear_error() -> None:
    with pytest.raises(SimError, match='panda_joint4 = 0 rad is outside its limits'):
        SimulatedArm([0, 0, 0, 0, 0, 1, 0])
    with pytest.raises(SimError, match='expected 7 finite values'):
        SimulatedArm([0.0] * 6)
    arm = SimulatedArm()
    with pytest.raises(SimError, match='expected 7 finite joint velocities'):
        arm.command_joint_velocities([0.1, 0.2])
    with pytest.raises(SimError, match='finite linear and angular'):
        arm.command_twist([math.nan, 0, 0], [0, 0, 0])
    with pytest.raises(SimError, match='timestep'):
        arm_mjcf(0.0)
