"""Pose-space generator logic (learned orientation): state (p, r), twist, pose, Omega, goal."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose
from test_generator_logic import FakeClock, LinearFieldModel

from stable_vf_ros.core import quaternion as quat
from stable_vf_ros.runtime.supervisor import (
    GeneratorConfig,
    GeneratorConfigError,
    GeneratorLogic,
    PoseVerdict,
    StopReason,
)

GOAL = np.array([0.1, -0.2, 0.3, 0.0, 0.0, 0.0])
GOAL_Q = quat.exp_map([0.2, -0.4, 0.3])
# Not diagonal: r_dot is not parallel to r, so J_r(r) matters.
GAIN = np.diag([1.0, 2.0, 3.0, 1.5, 1.0, 2.0])
GAIN[3, 4], GAIN[4, 3] = 0.8, -0.8
AXES = ('x', 'y', 'z', 'rx', 'ry', 'rz')


def pose_model(**overrides: object) -> LinearFieldModel:
    """A 6-D pose model: goal (p*, 0), Omega [-1, 1]^3 x [-1.2, 1.2]^3, f = -K (x - goal)."""
    values: dict[str, object] = {
        'goal': GOAL.copy(), 'gain_matrix': GAIN.copy(),
        'workspace_low': np.array([-1.0] * 3 + [-1.2] * 3),
        'workspace_high': np.array([1.0] * 3 + [1.2] * 3), 'axes': AXES,
        'goal_orientation': GOAL_Q.copy()}
    values.update(overrides)
    model = LinearFieldModel(**values)  # type: ignore[arg-type]
    model.space = 'pose'  # type: ignore[attr-defined]
    return model


def logic(output: str = 'twist', **settings: object) -> GeneratorLogic:
    config = GeneratorConfig(model_path='m.json', output=output, max_linear_speed=0.0,
                             max_angular_speed=0.0, **settings)  # type: ignore[arg-type]
    return GeneratorLogic(pose_model(), config, clock=FakeClock())


def test_twist_angular_velocity_is_the_world_rate_of_q_goal_exp_r() -> None:
    generator = logic(orientation_gain=3.0)
    assert any('orientation_gain 3 is unused' in event.message
               for event in generator.drain_events())
    r = np.array([0.5, -0.3, 0.6])
    p = np.array([0.4, 0.1, 0.0])
    q = quat.multiply(GOAL_Q, quat.exp_map(r))
    assert generator.on_pose('world', p, -q) is PoseVerdict.ACCEPTED  # -q: the same rotation
    command = generator.tick()
    assert command is not None and command.kind == 'twist'
    velocity = -GAIN @ (np.concatenate([p, r]) - GOAL)
    assert_allclose(command.linear, velocity[:3])
    # Finite difference of the orientation the field moves to: log(q(t+h) q(t)^-1) / h.
    h = 1e-6
    q_next = quat.multiply(GOAL_Q, quat.exp_map(r + h * velocity[3:]))
    expected = quat.log_map(quat.multiply(q_next, quat.conjugate(q))) / h
    assert_allclose(command.angular, expected, atol=1e-5)
    # The goal law would turn the shortest way: a different direction here.
    law = -3.0 * quat.world_error(q, GOAL_Q)
    cosine = law @ expected / np.linalg.norm(law) / np.linalg.norm(expected)
    assert np.degrees(np.arccos(cosine)) > 10


def test_speed_limits_scale_the_whole_field_by_one_factor() -> None:
    generator = GeneratorLogic(pose_model(), GeneratorConfig(
        model_path='m.json', output='twist', max_linear_speed=10.0, max_angular_speed=0.2),
        clock=FakeClock())
    r = np.array([0.5, -0.3, 0.6])
    q = quat.multiply(GOAL_Q, quat.exp_map(r))
    generator.on_pose('world', [0.4, 0.1, 0.0], q)
    limited = generator.tick()
    assert limited is not None
    assert_allclose(np.linalg.norm(limited.angular), 0.2)
    free = logic()
    free.on_pose('world', [0.4, 0.1, 0.0], q)
    command = free.tick()
    assert command is not None
    ratio = 0.2 / np.linalg.norm(command.angular)
    assert_allclose(limited.linear, ratio * command.linear)


def test_pose_mode_integrates_the_6d_field_on_so3() -> None:
    generator = logic('pose', lookahead=0.2, substeps=20)
    r = np.array([0.5, -0.3, 0.6])
    p = np.array([0.4, 0.1, 0.0])
    generator.on_pose('world', p, quat.multiply(GOAL_Q, quat.exp_map(r)))
    command = generator.tick()
    assert command is not None and command.kind == 'pose'
    # Linear field: x(T) = goal + expm(-K T)(x0 - goal), here by eigen-decomposition.
    values, vectors = np.linalg.eig(-GAIN * 0.2)
    flow = (vectors @ np.diag(np.exp(values)) @ np.linalg.inv(vectors)).real
    target = GOAL + flow @ (np.concatenate([p, r]) - GOAL)
    assert_allclose(command.position, target[:3], atol=1e-7)
    expected_q = quat.multiply(GOAL_Q, quat.exp_map(target[3:]))
    assert np.degrees(2 * np.arccos(min(1.0, abs(command.orientation @ expected_q)))) < 1e-4


def test_orientation_leaving_its_box_stops_with_omega_exit() -> None:
    generator = logic()
    generator.on_pose('world', [0.0, 0.0, 0.0], GOAL_Q)
    assert generator.tick() is not None
    outside = quat.multiply(GOAL_Q, quat.exp_map([0.0, 1.5, 0.0]))  # ry = 1.5 > 1.2
    assert generator.on_pose('world', [0.0, 0.0, 0.0], outside) is PoseVerdict.OUTSIDE_OMEGA
    assert generator.stop_reason is StopReason.OMEGA_EXIT
    assert any(event.omega_exit for event in generator.drain_events())


def test_goal_shift_moves_the_position_and_replaces_the_goal_orientation() -> None:
    generator = logic()
    q = quat.multiply(GOAL_Q, quat.exp_map([0.3, 0.0, 0.0]))
    generator.on_pose('world', [0.2, 0.0, 0.0], q)
    new_q = quat.multiply(GOAL_Q, quat.exp_map([0.0, 0.0, 0.4]))
    accepted, why = generator.on_goal('world', [0.3, -0.1, 0.2], new_q)
    assert accepted, why
    assert_allclose(generator.goal, [0.3, -0.1, 0.2, 0.0, 0.0, 0.0])
    low, _ = generator.workspace
    assert_allclose(low[:3], [-0.8, -0.9, -1.1])
    assert_allclose(low[3:], [-1.2] * 3)  # the orientation box is not moved
    command = generator.tick()
    assert command is not None
    # r is measured from the new goal orientation now.
    r = quat.log_map(quat.multiply(quat.conjugate(new_q), q))
    velocity = -GAIN @ np.concatenate([[0.2 - 0.3, 0.0 + 0.1, 0.0 - 0.2], r])
    assert_allclose(command.linear, velocity[:3], atol=1e-12)
    h = 1e-6
    q_next = quat.multiply(new_q, quat.exp_map(r + h * velocity[3:]))
    assert_allclose(command.angular, quat.log_map(quat.multiply(q_next, quat.conjugate(q))) / h,
                    atol=1e-5)
    # A goal orientation that puts the current orientation outside the r box is refused.
    far = quat.multiply(q, quat.exp_map([0.0, 2.0, 0.0]))
    accepted, why = generator.on_goal('world', [0.3, -0.1, 0.2], far)
    assert not accepted and 'outside the moved workspace' in why


def test_at_the_goal_pose_the_command_is_zero() -> None:
    generator = logic(goal_tolerance=1e-3)
    generator.on_pose('world', GOAL[:3], GOAL_Q)
    command = generator.tick()
    assert command is not None and generator.status() == 'reached'
    assert_allclose(command.angular, 0.0)
    assert_allclose(command.linear, 0.0)


def test_pose_model_without_goal_orientation_or_rotation_axes_is_refused() -> None:
    config = GeneratorConfig(model_path='m.json', output='twist')
    with pytest.raises(GeneratorConfigError, match='goal orientation'):
        GeneratorLogic(pose_model(goal_orientation=None), config, clock=FakeClock())
    with pytest.raises(GeneratorConfigError, match='rx, ry, rz'):
        GeneratorLogic(pose_model(axes=('x', 'y', 'z', 'a', 'b', 'c')), config,
                       clock=FakeClock())


def test_planned_path_is_the_position_part_of_the_6d_rollout() -> None:
    generator = logic(path_points=10, path_horizon=1.0)
    r = np.array([0.5, -0.3, 0.6])
    p = np.array([0.4, 0.1, 0.0])
    generator.on_pose('world', p, quat.multiply(GOAL_Q, quat.exp_map(r)))
    path = generator.planned_path()
    assert path is not None and path.shape == (11, 3)
    assert_allclose(path[0], p)
    values, vectors = np.linalg.eig(-GAIN * 1.0)
    flow = (vectors @ np.diag(np.exp(values)) @ np.linalg.inv(vectors)).real
    assert_allclose(path[-1], (GOAL + flow @ (np.concatenate([p, r]) - GOAL))[:3], atol=1e-4)


def test_a_planar_pose_model_drives_the_third_axis_by_the_off_axis_law() -> None:
    model = pose_model(goal=np.array([0.1, -0.2, 0.0, 0.0, 0.0]), gain_matrix=np.eye(5),
                       workspace_low=-np.ones(5), workspace_high=np.ones(5),
                       axes=('x', 'y', 'rx', 'ry', 'rz'))
    generator = GeneratorLogic(model, GeneratorConfig(
        model_path='m.json', output='twist', max_linear_speed=0.0, max_angular_speed=0.0,
        off_axis_gain=2.0), clock=FakeClock())
    r = np.array([0.0, 0.3, 0.0])
    generator.on_goal('world', [0.1, -0.2, 0.5])
    generator.on_pose('world', [0.3, 0.0, 0.2], quat.multiply(GOAL_Q, quat.exp_map(r)))
    command = generator.tick()
    assert command is not None
    assert_allclose(command.linear, [-0.2, -0.2, -2.0 * (0.2 - 0.5)])
    # Turning about the goal frame's y axis at 0.3 rad/s (r_dot parallel to r: J_r r = r).
    assert_allclose(command.angular, quat.rotate(GOAL_Q, -r), atol=1e-12)
