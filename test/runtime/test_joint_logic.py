"""Joint-space generator logic: joint states by name, watchdogs, commands (no DDS)."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal
from test_generator_logic import FakeClock, LinearFieldModel

from stable_vf_ros.runtime.supervisor import (
    GeneratorConfig,
    GeneratorConfigError,
    GeneratorLogic,
    GeneratorState,
    PoseVerdict,
    StopReason,
)

JOINTS = ('j1', 'j2', 'j3')
GOAL = np.array([0.1, -0.2, 0.3])


def joint_model(**overrides: object) -> LinearFieldModel:
    """A 3-joint model, goal GOAL, Omega [-1, 1]^3, f(q) = -diag(1, 2, 3)(q - GOAL)."""
    values: dict[str, object] = {'goal': GOAL.copy(), 'gain_matrix': np.diag([1.0, 2.0, 3.0]),
                                 'workspace_low': -np.ones(3), 'workspace_high': np.ones(3),
                                 'axes': JOINTS, 'frame_id': ''}
    values.update(overrides)
    model = LinearFieldModel(**values)  # type: ignore[arg-type]
    model.space = 'joint'  # type: ignore[attr-defined]
    return model


def logic(output: str = 'joint_velocity', **settings: object) -> tuple[GeneratorLogic, FakeClock]:
    clock = FakeClock()
    config = GeneratorConfig(model_path='m.json', output=output, max_joint_speed=0.0,
                             **settings)  # type: ignore[arg-type]
    return GeneratorLogic(joint_model(), config, clock=clock), clock


def test_joint_velocity_follows_the_field_by_name_in_model_order() -> None:
    generator, _ = logic()
    # Another order and an extra joint: picked by name.
    verdict = generator.on_joints(('j3', 'gripper', 'j1', 'j2'), (0.5, 0.04, 0.2, 0.0))
    assert verdict is PoseVerdict.ACCEPTED
    command = generator.tick()
    assert command is not None and command.kind == 'joint_velocity'
    q = np.array([0.2, 0.0, 0.5])
    assert_allclose(command.joint_velocities, -np.diag([1.0, 2.0, 3.0]) @ (q - GOAL))
    assert generator.state is GeneratorState.RUNNING


def test_joint_speed_limit_clips_by_norm() -> None:
    generator = GeneratorLogic(joint_model(), GeneratorConfig(
        model_path='m.json', output='joint_velocity', max_joint_speed=0.1), clock=FakeClock())
    generator.on_joints(JOINTS, (0.9, 0.9, 0.9))
    command = generator.tick()
    assert command is not None
    assert_allclose(np.linalg.norm(command.joint_velocities), 0.1)


def test_joint_trajectory_is_one_rk4_period_ahead_with_the_velocity_there() -> None:
    generator, _ = logic('joint_trajectory', rate_hz=50.0)
    q = np.array([0.2, 0.0, 0.5])
    generator.on_joints(JOINTS, q)
    command = generator.tick()
    assert command is not None and command.kind == 'joint_trajectory'
    # Linear field: exact flow q(t) = goal + exp(-K t)(q - goal); RK4 over 20 ms is within 1e-9.
    expected = GOAL + np.exp(-np.array([1.0, 2.0, 3.0]) * 0.02) * (q - GOAL)
    assert_allclose(command.joint_positions, expected, atol=1e-9)
    assert_allclose(command.joint_velocities,
                    -np.diag([1.0, 2.0, 3.0]) @ (command.joint_positions - GOAL))


def test_missing_joint_nan_and_omega_exit_stop() -> None:
    generator, _ = logic()
    generator.on_joints(JOINTS, (0.0, 0.0, 0.0))
    assert generator.tick() is not None
    assert generator.on_joints(('j1', 'j2'), (0.0, 0.0)) is PoseVerdict.INVALID
    assert generator.stop_reason is StopReason.INVALID_POSE
    assert "['j3']" in generator.stop_detail
    stop = generator.tick()
    assert stop is not None and stop.is_stop
    assert_array_equal(stop.joint_velocities, np.zeros(3))

    generator, _ = logic()
    assert generator.on_joints(JOINTS, (0.0, float('nan'), 0.0)) is PoseVerdict.INVALID
    assert generator.stop_reason is StopReason.INVALID_POSE

    generator, _ = logic('joint_trajectory')
    generator.on_joints(JOINTS, (0.5, 0.5, 0.5))
    generator.tick()
    assert generator.on_joints(JOINTS, (0.5, 1.5, 0.5)) is PoseVerdict.OUTSIDE_OMEGA
    assert generator.stop_reason is StopReason.OMEGA_EXIT
    assert [e.omega_exit for e in generator.drain_events() if e.omega_exit is not None] == [True]
    stop = generator.tick()
    # The trajectory stop holds the last safe joint positions.
    assert stop is not None and stop.is_stop
    assert_array_equal(stop.joint_positions, [0.5, 0.5, 0.5])
    assert_array_equal(stop.joint_velocities, np.zeros(3))


def test_stale_joint_state_stops_and_reset_needs_a_fresh_one() -> None:
    generator, clock = logic()
    generator.on_joints(JOINTS, (0.0, 0.0, 0.0))
    generator.tick()
    clock.now += 0.2
    stop = generator.tick()
    assert stop is not None and stop.is_stop and generator.stop_reason is StopReason.STALE_POSE
    assert not generator.reset()[0]
    generator.on_joints(JOINTS, (0.0, 0.0, 0.0))
    assert generator.reset()[0]
    assert generator.state is GeneratorState.RUNNING


def test_joint_goal_moves_attractor_and_omega() -> None:
    generator, _ = logic()
    generator.on_joints(JOINTS, (0.0, 0.0, 0.0))
    accepted, message = generator.on_joint_goal(('j2', 'j1', 'j3'), (0.0, 0.3, 0.3))
    assert accepted, message
    assert_allclose(generator.goal, [0.3, 0.0, 0.3])
    low, high = generator.workspace
    assert_allclose(low, -1.0 + (generator.goal - GOAL))
    assert_allclose(high, 1.0 + (generator.goal - GOAL))
    command = generator.tick()
    assert command is not None
    assert_allclose(command.joint_velocities, -np.diag([1.0, 2.0, 3.0]) @ (np.zeros(3)
                                                                          - generator.goal))
    refused, why = generator.on_joint_goal(('j1',), (0.0,))
    assert not refused and "['j2', 'j3']" in why


@pytest.mark.parametrize(('space', 'output', 'joints', 'expected'), [
    ('joint', 'twist', (), 'joint-space model'),
    ('task', 'joint_velocity', (), 'needs a joint-space model'),
    ('joint', 'joint_trajectory', ('j1', 'j3', 'j2'), 'does not match the model joints'),
])
def test_model_output_and_joint_names_are_checked_at_start(space: str, output: str,
                                                           joints: tuple[str, ...],
                                                           expected: str) -> None:
    model = joint_model()
    model.space = space  # type: ignore[attr-defined]
    if space == 'task':
        model.axes = ('x', 'y', 'z')
        model.frame_id = 'world'
    config = GeneratorConfig(model_path='m.json', output=output, joints=joints)
    with pytest.raises(GeneratorConfigError, match=expected):
        GeneratorLogic(model, config, clock=FakeClock())


def test_a_joint_goal_may_not_move_omega_beyond_the_stored_joint_limits() -> None:
    model = joint_model(report={'joint_limits': {'lower': [-1.0, -1.2, -1.0],
                                                 'upper': [1.1, 1.0, 1.0]}})
    generator = GeneratorLogic(model, GeneratorConfig(model_path='m.json',
                                                      output='joint_velocity'),
                               clock=FakeClock())
    accepted, message = generator.on_joint_goal(JOINTS, GOAL + np.array([0.1, 0.0, 0.0]))
    assert accepted, message
    refused, why = generator.on_joint_goal(JOINTS, GOAL + np.array([0.0, 0.1, 0.0]))
    assert not refused and "of joint 'j2' would exceed its limits [-1.2, 1]" in why
    assert_allclose(generator.goal, GOAL + np.array([0.1, 0.0, 0.0]))
    bad = joint_model(report={'joint_limits': {'lower': [0.0], 'upper': [1.0]}})
    with pytest.raises(GeneratorConfigError, match='joint_limits'):
        GeneratorLogic(bad, GeneratorConfig(model_path='m.json', output='joint_velocity'),
                       clock=FakeClock())


@pytest.mark.parametrize('output', ['joint_velocity', 'joint_trajectory'])
def test_joint_commands_keep_the_hard_cap_with_no_joint_speed_limit(output: str) -> None:
    """The safety issue's case: max_joint_speed 0 and the largest speed_scale stay capped."""
    model = joint_model(demonstrated_speed=0.01)
    config = GeneratorConfig(model_path='m.json', output=output, max_joint_speed=0.0,
                             speed_scale=10.0)
    generator = GeneratorLogic(model, config, clock=FakeClock())
    assert generator.on_joints(JOINTS, [0.9, 0.9, -0.9]) is PoseVerdict.ACCEPTED
    command = generator.tick()
    assert command is not None and not command.is_stop
    assert np.linalg.norm(command.joint_velocities) == pytest.approx(0.1, rel=1e-12)
    if output == 'joint_trajectory':  # one period ahead at no more than the cap
        step = np.linalg.norm(command.joint_positions - np.array([0.9, 0.9, -0.9]))
        assert 0.0 < step <= 0.1 / config.rate_hz * (1 + 1e-9)
