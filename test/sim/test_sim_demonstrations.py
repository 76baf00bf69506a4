"""Scripted demonstrations, their MCAP recording (read back by the trainer's reader) and the
runner's command handling with a controlled clock (no ROS)."""

from __future__ import annotations

import itertools
import pathlib

import numpy as np
import pytest
from numpy.testing import assert_allclose

from stable_vf_ros.recordings import read_pose_track
from stable_vf_ros.recordings.arm_recording import write_arm_mcap
from stable_vf_ros.ros.sim_demos import record
from stable_vf_ros.sim import JOINT_NAMES
from stable_vf_ros.sim.config import SimArmConfig, SimArmConfigError
from stable_vf_ros.sim.demonstrations import (
    EXAMPLE_GOAL_ORIENTATION,
    EXAMPLE_GOAL_POSITION,
    EXAMPLE_STARTS,
    teach_reaches,
)
from stable_vf_ros.sim.runner import MAX_CATCH_UP_STEPS, ArmRunner


@pytest.fixture(scope='module')
def reaches() -> object:
    return teach_reaches(seed=0)


def segments(stamps: np.ndarray) -> list[slice]:
    cuts = [0, *(np.flatnonzero(np.diff(stamps) > 0.5) + 1), len(stamps)]
    return [slice(a, b) for a, b in itertools.pairwise(cuts)]


def test_reaches_end_at_the_goal_from_every_start(reaches: object) -> None:
    parts = segments(reaches.stamps)
    assert len(parts) == len(EXAMPLE_STARTS)
    for part in parts:
        assert np.linalg.norm(reaches.ee_positions[part][-1] - EXAMPLE_GOAL_POSITION) < 1e-3
        quaternion = reaches.ee_orientations[part][-1]
        assert abs(abs(np.dot(quaternion, EXAMPLE_GOAL_ORIENTATION)) - 1) < 1e-5
    starts = np.array([reaches.ee_positions[part][0] for part in parts])
    assert np.min(np.linalg.norm(starts[:, None] - starts[None], axis=2)
                  + 10 * np.eye(len(starts))) > 0.1  # different starts


def test_reaches_are_smooth_curves_with_rests(reaches: object) -> None:
    dt = 0.01
    for part in segments(reaches.stamps):
        stamps, positions = reaches.stamps[part], reaches.ee_positions[part]
        assert_allclose(np.diff(stamps), dt, atol=1e-9)  # 100 Hz
        speed = np.linalg.norm(np.diff(positions, axis=0), axis=1) / dt
        assert speed[:50].max() < 1e-3 and speed[-50:].max() < 1e-3  # rests before and after
        acceleration = np.diff(positions, 2, axis=0) / dt**2
        assert np.linalg.norm(acceleration, axis=1).max() < 2.0  # smooth (a person's hand)
        line = positions[-1] - positions[0]
        offsets = np.cross(positions - positions[0], line / np.linalg.norm(line))
        assert np.linalg.norm(offsets, axis=1).max() > 0.02  # curved, not straight


def test_the_recording_is_what_the_trainer_reads(tmp_path: pathlib.Path) -> None:
    path = record(tmp_path / 'demos.mcap')
    track = read_pose_track(path)  # the only pose topic: joint_states is not one
    recording = teach_reaches(seed=0)
    assert track.frame_id == 'base'
    assert_allclose(track.positions, recording.ee_positions, atol=1e-12)
    assert_allclose(np.diff(track.stamps), np.diff(recording.stamps), atol=1e-6)
    assert track.topic == '/ee_pose'
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    with path.open('rb') as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        joints = [m for _, _, _, m in reader.iter_decoded_messages(topics=['/joint_states'])]
    assert len(joints) == len(recording.stamps)
    assert list(joints[0].name) == list(JOINT_NAMES)
    assert_allclose(joints[-1].position, recording.joint_positions[-1])
    with pytest.raises(FileExistsError):
        record(path)
    with pytest.raises(ValueError, match='joint_positions has shape'):
        write_arm_mcap(tmp_path / 'bad.mcap', recording.stamps, JOINT_NAMES,
                       recording.joint_positions[:, :6], recording.joint_velocities,
                       recording.ee_positions, recording.ee_orientations, frame_id='base')
    assert not (tmp_path / 'bad.mcap').exists()


class Clock:
    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


def runner(**settings: object) -> tuple[ArmRunner, Clock, list[tuple[str, str]]]:
    clock, logs = Clock(), []
    return ArmRunner(SimArmConfig(**settings), clock,
                     lambda level, text: logs.append((level, text))), clock, logs


def test_runner_follows_joint_commands_until_they_time_out() -> None:
    arm_runner, clock, logs = runner(command_timeout=0.1)
    start = arm_runner.arm.joint_positions()
    assert arm_runner.on_joint_velocities([0.5, 0, 0, 0, 0, 0, 0])
    for _ in range(5):  # 50 ms of commands
        clock.now += 0.01
        arm_runner.advance()
    moved = arm_runner.arm.joint_positions()[0] - start[0]
    assert 0.015 < moved < 0.03 and arm_runner.mode == 'joints'
    clock.now += 0.2  # no command for 0.2 s: stopped at the first advance past the time-out
    arm_runner.advance()
    assert arm_runner.mode == 'none' and ('info', 'no command for 0.1 s: stopping') in logs
    clock.now += 0.05
    arm_runner.advance()
    held = arm_runner.arm.joint_positions()
    clock.now += 0.05
    arm_runner.advance()
    assert_allclose(arm_runner.arm.joint_positions(), held, atol=1e-4)


def test_runner_refuses_bad_commands_with_a_log() -> None:
    arm_runner, _clock, logs = runner()
    assert not arm_runner.on_joint_velocities([0.1, 0.2, 0.3])
    assert not arm_runner.on_joint_velocities([0.1] * 6 + [float('nan')])
    assert not arm_runner.on_twist('world', (0.1, 0, 0), (0, 0, 0))
    assert arm_runner.refused == 3 and arm_runner.mode == 'none'
    assert 'expected 7 finite values' in logs[0][1] and 'got 3' in logs[0][1]
    assert len(logs) == 2  # the NaN one is of the same kind as the first: counted, not logged
    assert "frame 'world', expected 'base'" in logs[1][1]
    assert arm_runner.on_twist('', (0.01, 0, 0), (0, 0, 0))  # '' is the base frame


def test_runner_keeps_up_with_the_clock_and_skips_a_stall() -> None:
    arm_runner, clock, _ = runner(timestep=0.002)
    clock.now += 0.1
    arm_runner.advance()
    assert abs(arm_runner.arm.time - 0.1) < 0.0021
    clock.now += 10.0  # suspended: no burst of 5000 steps
    arm_runner.advance()
    assert arm_runner.arm.time < 0.1 + (MAX_CATCH_UP_STEPS + 1) * 0.002


def test_bad_settings_name_the_parameter() -> None:
    with pytest.raises(SimArmConfigError, match='initial_positions: panda_joint4'):
        SimArmConfig(initial_positions=(0.0,) * 7)
    with pytest.raises(SimArmConfigError, match='timestep'):
        SimArmConfig(rate_hz=1000.0, timestep=0.002)
    with pytest.raises(SimArmConfigError, match='rate_hz'):
        SimArmConfig(rate_hz=0.0)
    # The base frame of TF cannot be one of the arm's own moving links or its end effector.
    with pytest.raises(SimArmConfigError, match="frame_id 'link3' is a link of the arm in TF"):
        SimArmConfig(frame_id='link3')
    assert SimArmConfig(frame_id='link3', publish_tf=False).frame_id == 'link3'
    assert SimArmConfig(frame_id='link0').publish_tf


def test_refusals_are_logged_once_per_kind_and_period() -> None:
    arm_runner, clock, logs = runner()
    for _ in range(5):
        arm_runner.on_joint_velocities([0.1])
        arm_runner.on_twist('world', (0, 0, 0), (0, 0, 0))
        clock.now += 0.1
    assert [text.split(':')[0] for _, text in logs] == [
        'joint velocity command refused', 'twist command refused']  # one of each kind
    clock.now += 1.0
    arm_runner.on_joint_velocities([0.1])
    assert arm_runner.refused == 11
    assert logs[-1][1].endswith('(4 more like it refused in the last 1.5 s)')
