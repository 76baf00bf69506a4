"""Learned orientation in the trainer, on real bags: choice, signs, goal, Omega, fidelity."""

from __future__ import annotations

import pathlib

import numpy as np
import pytest
from bag_factory import write_pose_bag
from demo_bags import write_demo_bag
from numpy.testing import assert_allclose
from orientation_demos import (
    GOAL_Q,
    START_R,
    orientation_demonstrations,
    orientation_profiles,
    rotation_vector_profile,
    write_orientation_bag,
)

from stable_vf_ros.core import quaternion as quat
from stable_vf_ros.core.evaluation import convergence_from_random_starts
from stable_vf_ros.core.model import load_model
from stable_vf_ros.trainer.demonstrations import DemonstrationError
from stable_vf_ros.trainer.pipeline import (
    ConfigError,
    TrainerConfig,
    load_training_data,
    train_from_recordings,
)


@pytest.fixture(scope='module')
def orientation_bag(tmp_path_factory: pytest.TempPathFactory) -> pathlib.Path:
    return write_orientation_bag(tmp_path_factory.mktemp('bags') / 'turns')


@pytest.fixture(scope='module')
def trained(orientation_bag: pathlib.Path, tmp_path_factory: pytest.TempPathFactory):
    """The default trainer (orientation auto, certified) on the 90-degree turns."""
    lines: list[str] = []
    output = tmp_path_factory.mktemp('model') / 'pose.json'
    outcome = train_from_recordings(TrainerConfig(bags=(str(orientation_bag),),
                                                  output=str(output)), log=lines.append)
    return outcome, lines


def test_auto_learns_a_turning_orientation_and_says_why(trained) -> None:
    outcome, lines = trained
    chosen = [line for line in lines if line.startswith('orientation:')]
    assert len(chosen) == 1 and 'learned' in chosen[0] and '> 5 deg' in chosen[0], chosen
    model = load_model(outcome.paths.model)
    assert model.space == 'pose' and model.axes == ('x', 'y', 'z', 'rx', 'ry', 'rz')
    assert model.certified and model.n_dims == 6
    assert 90.0 - 1.0 < float(chosen[0].split('up to ')[1].split(' deg')[0]) < 90.0 + 1.0
    # The goal orientation from the end points; r = 0 there.
    assert np.degrees(2 * np.arccos(min(1.0, abs(model.goal_orientation @ GOAL_Q)))) < 0.1
    assert_allclose(model.goal[3:], 0.0)


def test_auto_keeps_the_goal_law_for_a_held_orientation(tmp_path: pathlib.Path) -> None:
    lines: list[str] = []
    data = load_training_data(TrainerConfig(bags=(str(write_demo_bag(tmp_path / 'd')),),
                                            output='unused'), log=lines.append)
    assert data.space == 'task' and data.axes == ('x', 'y', 'z')
    assert any(line.startswith('orientation: goal_law') and '<= 5 deg' in line for line in lines)


def test_goal_law_can_be_forced_and_learned_needs_task_space(orientation_bag) -> None:
    data = load_training_data(TrainerConfig(bags=(str(orientation_bag),), output='unused',
                                            orientation='goal_law'))
    assert data.space == 'task' and len(data.axes) == 3
    with pytest.raises(ConfigError, match='orientation:=learned applies to task space'):
        load_training_data(TrainerConfig(bags=(str(orientation_bag),), output='unused',
                                         orientation='learned', space='joint'))


def test_sign_flips_in_the_recording_give_the_smooth_rotation_vector(orientation_bag) -> None:
    data = load_training_data(TrainerConfig(bags=(str(orientation_bag),), output='unused'))
    _, _, _, phases = orientation_demonstrations()
    per_demo = len(phases) // 3
    for k, demo in enumerate(data.demonstrations):
        r = demo.positions[:, 3:]
        assert np.max(np.linalg.norm(np.diff(r, axis=0), axis=1)) < 0.05  # no jumps
        # Against the profile that was recorded (the demonstration is trimmed at its rests).
        truth = rotation_vector_profile(phases[k * per_demo:(k + 1) * per_demo], START_R[k])
        nearest = np.min(np.linalg.norm(r[:, None, :] - truth[None, :, :], axis=2), axis=1)
        assert nearest.max() < 2e-3
        # dr/dt by the positions' differentiation: consistent with the samples.
        assert_allclose(np.gradient(r, demo.dt, axis=0)[5:-5], demo.velocities[5:-5, 3:],
                        atol=0.05)


def test_reproductions_follow_the_orientation_profile_where_the_goal_law_does_not(
        trained) -> None:
    outcome, _ = trained
    rows = orientation_profiles(outcome.model, outcome.data)
    for row in rows:
        assert row['learned']['frechet_deg'] < 5.0, row
        assert row['goal_law']['frechet_deg'] > 15.0, row
        assert row['goal_law']['dtw_per_point_deg'] > 3 * row['learned']['dtw_per_point_deg']


def test_converges_to_the_goal_pose_from_100_random_starts(trained) -> None:
    model = trained[0].model
    result = convergence_from_random_starts(model.velocity, model.goal, model.workspace,
                                            n_starts=100, seed=5)
    assert result['n_converged'] == 100 and result['n_left_workspace'] == 0, result
    # Converged: within 1 % of Omega's diagonal, which bounds the orientation error |r| too.
    assert np.degrees(result['final_distance_max']) < 2.0, result


def test_end_orientations_too_far_apart_are_an_error_unless_aligned(tmp_path: pathlib.Path
                                                                     ) -> None:
    stamps, positions, orientations, _ = orientation_demonstrations()
    per_demo = len(stamps) // 3
    turn = quat.exp_map([0.0, 0.0, np.radians(25.0)])
    orientations[2 * per_demo:] = quat.multiply(orientations[2 * per_demo:], turn)
    bag = write_pose_bag(tmp_path / 'spread', positions, stamps=stamps,
                         orientations=orientations, topic='/ee_pose', frame_id='base_link')
    with pytest.raises(DemonstrationError, match=r'different orientations: spread .* '
                                                 r'goal_angle_tolerance 10 deg.*#2'):
        load_training_data(TrainerConfig(bags=(str(bag),), output='unused'))
    data = load_training_data(TrainerConfig(bags=(str(bag),), output='unused',
                                            align_goals=True))
    for demo in data.demonstrations:
        assert np.linalg.norm(demo.positions[-1, 3:]) < 0.01  # each ends at its own r = 0


def test_turns_near_180_degrees_leave_the_ball_and_name_the_demonstration(
        tmp_path: pathlib.Path) -> None:
    stamps, positions, _, phases = orientation_demonstrations()
    per_demo = len(stamps) // 3
    r = np.zeros((len(stamps), 3))
    r[:, 1] = np.radians(60.0) * (1 - phases)
    r[per_demo:2 * per_demo, 1] = np.radians(172.0) * (1 - phases[per_demo:2 * per_demo])
    orientations = np.stack([quat.multiply(GOAL_Q, quat.exp_map(v)) for v in r])
    bag = write_pose_bag(tmp_path / 'far', positions, stamps=stamps, orientations=orientations,
                         topic='/ee_pose', frame_id='base_link')
    with pytest.raises(DemonstrationError, match=r'\|r\| < pi.*Demonstration #1 .*ry'):
        load_training_data(TrainerConfig(bags=(str(bag),), output='unused'))


def test_workspace_low_high_take_six_values_and_are_checked(orientation_bag) -> None:
    low = [0.0, -0.4, 0.0, -0.5, -0.3, -0.5]
    high = [0.7, 0.4, 0.7, 0.9, 1.7, 0.5]
    data = load_training_data(TrainerConfig(bags=(str(orientation_bag),), output='unused',
                                            workspace_low=low, workspace_high=high))
    assert data.omega is not None and data.omega.source == 'workspace_low/high'
    assert_allclose(data.omega.workspace.low, low)
    with pytest.raises(DemonstrationError, match=r'ry = .* outside workspace_low/high'):
        load_training_data(TrainerConfig(bags=(str(orientation_bag),), output='unused',
                                         workspace_low=low, workspace_high=[*high[:4], 1.0,
                                                                            high[5]]))
    with pytest.raises(DemonstrationError, match=r'\|r\| < pi'):
        load_training_data(TrainerConfig(bags=(str(orientation_bag),), output='unused',
                                         workspace_low=low,
                                         workspace_high=[*high[:3], 2.0, 2.0, 2.0]))


def test_the_report_gives_the_orientation_fidelity(trained) -> None:
    import yaml

    outcome, _ = trained
    report = yaml.safe_load(outcome.paths.report.read_text())
    assert report['data']['space'] == 'pose' and report['orientation']['mode'] == 'learned'
    rows = report['orientation']['per_demonstration']
    assert len(rows) == 3 and all(row['frechet_deg'] < 5.0 for row in rows), rows
    assert outcome.paths.plot is not None and outcome.paths.plot.stat().st_size > 50_000


def test_two_position_axes_and_the_orientation_make_a_5d_model(orientation_bag) -> None:
    data = load_training_data(TrainerConfig(bags=(str(orientation_bag),), output='unused',
                                            axes=('x', 'z')))
    assert data.space == 'pose' and data.axes == ('x', 'z', 'rx', 'ry', 'rz')
    assert data.omega is not None and data.omega.workspace.n_dims == 5
    assert all(demo.positions.shape[1] == 5 for demo in data.demonstrations)


def test_a_turn_in_place_after_the_reach_is_motion_not_rest(tmp_path: pathlib.Path) -> None:
    from demo_bags import BENDS, GOAL, RATE, STARTS, min_jerk_reaches

    stamps, positions, _ = min_jerk_reaches(STARTS, np.tile(GOAL, (3, 1)), BENDS, rest=1.5)
    per_demo = len(stamps) // 3
    local = np.tile(np.arange(per_demo) / RATE, 3)
    # Reach in 2 s (after 1.5 s of rest), then turn 40 deg about z in place over 1 s, then hold.
    s = np.clip(local - 3.5, 0.0, 1.0)
    s = 10 * s**3 - 15 * s**4 + 6 * s**5
    r = np.column_stack([np.zeros_like(s), np.zeros_like(s), np.radians(40.0) * (s - 1.0)])
    orientations = np.stack([quat.multiply(GOAL_Q, quat.exp_map(v)) for v in r])
    bag = write_pose_bag(tmp_path / 'turn', positions, stamps=stamps, orientations=orientations,
                         topic='/ee_pose', frame_id='base_link')
    data = load_training_data(TrainerConfig(bags=(str(bag),), output='unused'))
    assert data.space == 'pose' and len(data.demonstrations) == 3
    for demo in data.demonstrations:
        assert 2.8 < demo.duration < 3.3, demo.duration  # reach and turn
        assert np.degrees(np.abs(demo.positions[0, 5])) > 39.0
        assert np.degrees(np.abs(demo.positions[-1, 5])) < 1.0
    # Looking at the speed only, the demonstrations end when the position stops.
    positional = load_training_data(TrainerConfig(bags=(str(bag),), output='unused',
                                                  pause_angular_speed=0.0,
                                                  goal_angle_tolerance=50.0))
    assert all(demo.duration < 2.3 for demo in positional.demonstrations)
