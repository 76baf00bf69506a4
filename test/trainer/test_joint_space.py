"""Trainer in joint space and with a user-chosen Omega (workspace_low/high, joint limits)."""

from __future__ import annotations

import pathlib
import re

import numpy as np
import pytest
import yaml
from bag_factory import (
    POSE_TYPES,
    TfLink,
    joint_records,
    pose_records,
    string_records,
    write_bag,
    write_tf_bag,
)
from demo_bags import (
    GOAL,
    JOINT_GOAL,
    JOINT_NAMES,
    joint_demonstrations,
    synthetic_demonstrations,
    write_demo_bag,
    write_joint_bag,
)
from numpy.testing import assert_allclose, assert_array_equal

import stable_vf_ros
from stable_vf_ros.recordings.reader import RecordingError, read_joint_track
from stable_vf_ros.trainer.demonstrations import DemonstrationError
from stable_vf_ros.trainer.omega import choose_omega
from stable_vf_ros.trainer.pipeline import (
    ConfigError,
    TrainerConfig,
    load_training_data,
    train_from_recordings,
)

ARM = list(JOINT_NAMES)


@pytest.fixture(scope='module')
def joint_bag(tmp_path_factory: pytest.TempPathFactory) -> pathlib.Path:
    return write_joint_bag(tmp_path_factory.mktemp('joints') / 'reaches', extra_joints=2)


@pytest.fixture(scope='module')
def pose_bag(tmp_path_factory: pytest.TempPathFactory) -> pathlib.Path:
    return write_demo_bag(tmp_path_factory.mktemp('poses') / 'reaches')


def load(bag: pathlib.Path, **values: object) -> tuple[object, list[str]]:
    lines: list[str] = []
    config = TrainerConfig.from_parameters({'bags': [str(bag)], **values})
    return load_training_data(config, lines.append), lines


def test_default_joints_are_the_moving_ones_and_the_log_names_them(
        joint_bag: pathlib.Path) -> None:
    data, lines = load(joint_bag, space='joint')
    assert data.axes == JOINT_NAMES and data.units == 'rad' and data.space == 'joint'
    assert any("leaving out ['finger_0', 'finger_1']" in line for line in lines), lines
    assert_allclose(data.goal.goal, JOINT_GOAL, atol=1e-9)
    assert data.goal_orientation is None


def test_joint_limits_clip_omega_and_refuse_demonstrations_outside(
        joint_bag: pathlib.Path) -> None:
    free, _ = load(joint_bag, space='joint')
    low, high = free.omega.workspace.low, free.omega.workspace.high
    x = np.concatenate([demo.positions for demo in free.demonstrations])
    # Limits just outside the data on every joint: Omega's margin shrinks to them.
    lower, upper = x.min(axis=0) - 0.01, x.max(axis=0) + 0.01
    clipped, _ = load(joint_bag, space='joint', joint_lower=lower.tolist(),
                          joint_upper=upper.tolist())
    assert clipped.omega.source == 'data, clipped to the joint limits'
    assert_array_equal(clipped.omega.workspace.low, np.maximum(low, lower))
    assert_array_equal(clipped.omega.workspace.high, np.minimum(high, upper))
    assert np.all(clipped.omega.workspace.low > low)
    # A limit inside the data: the first sample beyond it is named.
    tight = upper.copy()
    tight[3] = x[:, 3].max() - 0.05
    with pytest.raises(DemonstrationError) as error:
        load(joint_bag, space='joint', joint_lower=lower.tolist(), joint_upper=tight.tolist())
    text = str(error.value)
    assert 'demonstration #' in text and 'sample #' in text and 'fr3_joint4 = ' in text
    assert 'joint_lower/joint_upper' in text and str(joint_bag) in text
    # An explicit Omega beyond the limits.
    with pytest.raises(DemonstrationError, match="of joint 'fr3_joint1' exceeds its limits"):
        load(joint_bag, space='joint', joint_lower=lower.tolist(), joint_upper=upper.tolist(),
             workspace_low=(lower - 0.1).tolist(), workspace_high=upper.tolist())
    with pytest.raises(DemonstrationError, match='joint_upper has 2 value'):
        load(joint_bag, space='joint', joint_lower=lower.tolist(), joint_upper=[1.0, 2.0])


def test_workspace_low_high_set_omega_and_name_the_first_sample_outside(
        pose_bag: pathlib.Path) -> None:
    data, lines = load(pose_bag, workspace_low=[0.0, -0.5, 0.0], workspace_high=[1.0, 0.5, 1.0])
    assert data.omega.source == 'workspace_low/high'
    assert_array_equal(data.omega.workspace.low, [0.0, -0.5, 0.0])
    assert any('workspace Omega from workspace_low/high' in line for line in lines)
    with pytest.raises(DemonstrationError) as error:
        load(pose_bag, workspace_low=[0.0, -0.5, 0.0], workspace_high=[1.0, 0.5, 0.45])
    text = str(error.value)
    # Demonstrations #0 and #1 stay below z = 0.45; #2 starts at z = 0.5.
    assert text.startswith('demonstration #2') and 'sample #0 ' in text and 'z = 0.49' in text
    assert 'outside workspace_low/high [0, 0.45]' in text
    # The goal is a mean of samples, so inside a box holding them; on its border it is not.
    with pytest.raises(DemonstrationError, match=r'goal .* not strictly inside'):
        choose_omega(data.demonstrations, np.array([GOAL[0], GOAL[1], 1.0]), ('x', 'y', 'z'),
                     margin=0.1, workspace_low=[0.0, -0.5, 0.0], workspace_high=[1.0, 0.5, 1.0])
    with pytest.raises(DemonstrationError, match='workspace_high has 2 value'):
        load(pose_bag, workspace_low=[0.0, -0.5, 0.0], workspace_high=[1.0, 0.5])
    with pytest.raises(DemonstrationError, match=r"axis 'y' has workspace_low 0\.5"):
        load(pose_bag, workspace_low=[0.0, 0.5, 0.0], workspace_high=[1.0, 0.5, 1.0])


def test_joint_parameters_need_joint_space_and_poses_need_task_space(
        pose_bag: pathlib.Path, joint_bag: pathlib.Path) -> None:
    with pytest.raises(ConfigError, match='set space:=joint'):
        load(pose_bag, joints=ARM[:2])
    with pytest.raises(ConfigError, match='tf_parent/tf_child read poses'):
        load(joint_bag, space='joint', tf_parent='a', tf_child='b')
    with pytest.raises(Exception, match='no sensor_msgs/msg/JointState topic'):
        load(pose_bag, space='joint')
    with pytest.raises(Exception, match='no pose topic'):
        load(joint_bag, space='task')


def both_bag(path: pathlib.Path) -> pathlib.Path:
    """Poses on /ee_pose and joint states on /joint_states, as a robot's recording has both."""
    stamps, positions, _ = synthetic_demonstrations()
    joint_stamps, joints = joint_demonstrations()
    return write_bag(path, [*pose_records(positions, stamps, topic='/ee_pose'),
                            *joint_records(joints, joint_stamps, JOINT_NAMES)])


def test_space_auto_learns_joints_from_a_recording_without_poses(joint_bag: pathlib.Path) -> None:
    assert TrainerConfig().space == 'auto'
    data, lines = load(joint_bag)
    assert data.space == 'joint' and data.axes == JOINT_NAMES and data.units == 'rad'
    assert ('space: joint (space:=auto: /joint_states is a JointState topic, and there is no '
            'pose topic)') in lines


def test_space_auto_learns_poses_and_says_that_joint_states_were_there(
        tmp_path: pathlib.Path) -> None:
    bag = both_bag(tmp_path / 'both')
    data, lines = load(bag)
    assert data.space == 'task' and data.axes == ('x', 'y', 'z')
    assert 'space: task (space:=auto: /ee_pose is a pose topic)' in lines
    note = f'{bag} also has joint states (/joint_states): space:=joint learns them instead'
    assert any(line.startswith(note) for line in data.notes), data.notes
    assert f'note: {note} of the poses' in lines
    # The topic parameter decides; space:=joint takes the joints of the same recording.
    assert load(bag, topic='/joint_states')[0].space == 'joint'
    assert load(bag, space='joint')[0].axes == JOINT_NAMES


def test_space_auto_names_what_a_recording_without_poses_and_joints_has(
        tmp_path: pathlib.Path) -> None:
    chatter = write_bag(tmp_path / 'chatter', string_records('/chatter', ['a', 'b']))
    with pytest.raises(RecordingError) as error:
        load(chatter)
    assert str(error.value) == (
        f'{chatter}: no pose topic ({", ".join(POSE_TYPES)}) and no '
        'sensor_msgs/msg/JointState topic to learn from; it has /chatter [std_msgs/msg/String]')
    stamps = np.arange(3) * 0.1 + 1.0
    tf = write_tf_bag(tmp_path / 'tf', [TfLink('base', 'ee', stamps, np.zeros((3, 3)))])
    with pytest.raises(RecordingError, match=r'/tf .*; it has TF: pass tf_parent and tf_child'):
        load(tf)


def test_space_auto_refuses_recordings_that_hold_different_things(
        joint_bag: pathlib.Path, pose_bag: pathlib.Path) -> None:
    with pytest.raises(ConfigError) as error:
        load_training_data(TrainerConfig(bags=(str(pose_bag), str(joint_bag))))
    assert str(error.value) == (
        'space:=auto: the recordings hold different things: task space for '
        f'{pose_bag} (/ee_pose is a pose topic); joint space for {joint_bag} (/joint_states '
        'is a JointState topic, and there is no pose topic); set space:=task or space:=joint')


def test_a_joint_model_is_written_with_its_space_joints_and_omega(
        joint_bag: pathlib.Path, tmp_path: pathlib.Path) -> None:
    joints = ['fr3_joint2', 'fr3_joint4', 'fr3_joint6']
    outcome = train_from_recordings(TrainerConfig.from_parameters({
        'bags': [str(joint_bag)], 'space': 'joint', 'joints': joints, 'certify': True,
        'workspace_low': [-0.3, -2.4, 1.4], 'workspace_high': [0.9, -1.2, 2.6],
        'joint_lower': [-0.5, -2.5, 1.2], 'joint_upper': [1.0, -1.0, 2.8],
        'output': str(tmp_path / 'model.json')}))
    model = stable_vf_ros.load_model(outcome.paths.model)
    assert model.space == 'joint' and model.axes == tuple(joints) and model.units == 'rad'
    assert model.certified, model.certificate_statement()
    assert_array_equal(model.workspace.low, [-0.3, -2.4, 1.4])
    report = yaml.safe_load(outcome.paths.report.read_text())
    assert report['data']['space'] == 'joint' and report['data']['units'] == 'rad'
    assert report['learning']['workspace_source'] == 'workspace_low/high'
    assert model.report['joint_limits'] == {'lower': [-0.5, -2.5, 1.2],
                                            'upper': [1.0, -1.0, 2.8]}
    assert outcome.paths.plot is not None and outcome.paths.plot.stat().st_size > 0


def test_joint_space_messages_give_joint_units(tmp_path: pathlib.Path) -> None:
    """A jump in a joint recording is in rad (and rad/s), not in metres."""
    stamps, positions = joint_demonstrations(2)
    stamps[150:] += 0.01  # mid-motion: a sample missing and a 1 rad jump of one joint
    positions[150:, 0] += 1.0
    bag = write_joint_bag(tmp_path / 'jump', stamps=stamps, positions=positions)
    with pytest.raises(RecordingError) as read_error:
        read_joint_track(bag)
    with pytest.raises(DemonstrationError) as train_error:
        load(bag)
    for text in (str(read_error.value), str(train_error.value)):
        jumped = re.search(r'the position jumps ([\d.]+) rad in ', text)
        assert jumped and float(jumped[1]) == pytest.approx(1.0, abs=0.02), text
        assert ' m ' not in text and 'm/s' not in text, text
    assert re.search(r' rad/s, over ', str(read_error.value)), read_error.value
    assert re.search(r'\(\d[.\d]* rad/s >= pause_speed 0\.01 rad/s\)', str(train_error.value))
