"""Tests of ``replay``: offline mode (no DDS), errors, and a live replay through the generator."""

from __future__ import annotations

import pathlib
import subprocess
from typing import Any

import numpy as np
import pytest
from bag_factory import write_pose_bag
from conftest import installed_executable, ros_env
from numpy.testing import assert_allclose
from test_generator_node import FRAME, generator_process, trained  # noqa: F401 (fixture)

from stable_vf_ros.ros import replay

POSE_RATE_HZ = 50.0


def read_mcap(path: pathlib.Path) -> dict[str, list[tuple[int, Any]]]:
    """Decode an MCAP file the way Foxglove does (ros2msg schemas, CDR); messages by topic."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    messages: dict[str, list[tuple[int, Any]]] = {}
    with path.open('rb') as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            assert schema.encoding == 'ros2msg' and channel.message_encoding == 'cdr'
            messages.setdefault(channel.topic, []).append((message.log_time, decoded))
    return messages


def path_positions(n_poses: int, start: tuple[float, float], end: tuple[float, float]
                   ) -> np.ndarray:
    line = np.linspace(start, end, n_poses)
    return np.column_stack([line, np.zeros(n_poses)])


def twist_linear(msg: Any) -> np.ndarray:
    return np.array([msg.twist.linear.x, msg.twist.linear.y, msg.twist.linear.z])


def clipped(v: np.ndarray, limit: float = 0.25) -> np.ndarray:
    speed = np.linalg.norm(v)
    return v * (limit / speed) if speed > limit else v


def test_offline_mode_writes_the_commands_of_the_logic(trained: dict[str, Any],  # noqa: F811
                                                       tmp_path: pathlib.Path) -> None:
    positions = path_positions(50, (-0.3, 0.9), (0.9, -0.2))
    bag = write_pose_bag(tmp_path / 'bag', positions, rate_hz=POSE_RATE_HZ, frame_id=FRAME)
    output = tmp_path / 'offline.mcap'
    code = replay.main([str(bag), '--topic', '/pose', '--offline', '--model',
                        str(trained['path']), '--record', str(output), '-p', 'rate_hz:=100'])
    assert code == 0
    messages = read_mcap(output)
    poses, commands = messages['/current_pose'], messages['/cmd_twist']
    assert len(poses) == 50
    duration = (poses[-1][0] - poses[0][0]) * 1e-9
    assert abs(len(commands) - 100 * (duration + 0.1)) <= 3  # until the stale-pose stop
    pose_times = np.array([t for t, _ in poses])
    model = trained['model']
    for log_time, msg in commands[:-1]:
        latest = np.searchsorted(pose_times, log_time, side='right') - 1
        assert latest >= 0
        expected = clipped(model.velocity(positions[latest, :2]))
        assert_allclose(twist_linear(msg)[:2], expected, rtol=1e-9)
        assert msg.header.frame_id == FRAME
        assert msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec == log_time
    assert np.all(twist_linear(commands[-1][1]) == 0.0)  # the stale-pose stop
    assert commands[-1][0] - poses[-1][0] > 0.1e9


def test_offline_omega_exit_and_pose_mode(trained: dict[str, Any],  # noqa: F811
                                          tmp_path: pathlib.Path) -> None:
    positions = path_positions(30, (0.0, 0.0), (1.6, 0.0))  # leaves Omega at x = 1.2
    bag = write_pose_bag(tmp_path / 'bag.mcap', positions, rate_hz=POSE_RATE_HZ,
                         frame_id=FRAME, storage='mcap')
    output = tmp_path / 'offline.mcap'
    assert replay.main([str(bag), '--topic', '/pose', '--offline', '--model',
                        str(trained['path']), '--record', str(output), '-p', 'output:=pose']) == 0
    messages = read_mcap(output)
    assert [msg.data for _, msg in messages['/omega_exit']] == [True]
    exit_time = messages['/omega_exit'][0][0]
    commands = messages['/cmd_pose']
    after = [msg for t, msg in commands if t >= exit_time]
    assert len(after) == 1  # the last safe pose, then silence
    last_safe = positions[positions[:, 0] <= 1.2][-1]
    assert_allclose([after[0].pose.position.x, after[0].pose.position.y], last_safe[:2])


def test_replay_errors_are_clear_and_leave_no_file(trained: dict[str, Any],  # noqa: F811
                                                   tmp_path: pathlib.Path,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    bag = write_pose_bag(tmp_path / 'bag', path_positions(5, (0.0, 0.0), (0.1, 0.1)))
    output = tmp_path / 'out.mcap'
    offline = ['--offline', '--model', str(trained['path']), '--record', str(output)]
    assert replay.main([str(tmp_path / 'missing'), '--topic', '/pose', *offline]) == 1
    assert 'missing' in capsys.readouterr().err
    assert replay.main([str(bag), '--topic', '/nope', *offline]) == 1
    error = capsys.readouterr().err
    assert "'/nope'" in error and '/pose' in error  # the missing topic and what exists
    assert replay.main([str(bag), '--topic', '/pose', '--offline', '--model',
                        str(tmp_path / 'no_model.json'), '--record', str(output)]) == 1
    assert 'no_model.json' in capsys.readouterr().err
    assert replay.main([str(bag), '--topic', '/pose', *offline, '-p', 'rate_hz:=-1']) == 1
    assert 'rate_hz' in capsys.readouterr().err
    output.write_bytes(b'keep me')
    assert replay.main([str(bag), '--topic', '/pose', *offline]) == 1
    assert '--overwrite' in capsys.readouterr().err
    assert output.read_bytes() == b'keep me'
    assert replay.main([str(bag), '--topic', '/pose', *offline, '--overwrite']) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ['bag', 'out.mcap']


def test_overrides_take_name_colon_equals_and_the_old_form_still_works_with_a_warning(
        trained: dict[str, Any], tmp_path: pathlib.Path,  # noqa: F811
        capsys: pytest.CaptureFixture[str]) -> None:
    bag = write_pose_bag(tmp_path / 'bag', path_positions(20, (0.0, 0.0), (0.3, 0.3)),
                         rate_hz=POSE_RATE_HZ, frame_id=FRAME)
    for number, (item, warned) in enumerate((('output:=pose', False), ('output=pose', True))):
        output = tmp_path / f'offline_{number}.mcap'
        assert replay.main([str(bag), '--topic', '/pose', '--offline', '--model',
                            str(trained['path']), '--record', str(output), '-p', item]) == 0
        assert '/cmd_pose' in read_mcap(output)  # the override took effect
        assert '/cmd_twist' not in read_mcap(output)
        error = capsys.readouterr().err
        assert ('replay: warning: -p output=pose is deprecated: write -p output:=pose'
                in error) is warned, error


def test_only_the_ros_args_sections_go_to_rclpy() -> None:
    """A NAME:=VALUE outside --ros-args is replay's (rcl would take it as a remapping)."""
    assert replay.split_ros_args([
        'replay', 'bag', '-p', 'rate_hz:=1', '--ros-args', '-r', 'current_pose:=/pose', '--',
        '--rate', '2', '--ros-args', '--log-level', 'debug']) == (
        ['replay', 'bag', '-p', 'rate_hz:=1', '--rate', '2'],
        ['--ros-args', '-r', 'current_pose:=/pose', '--ros-args', '--log-level', 'debug'])


@pytest.mark.parametrize(('item', 'words'), [
    ('rate_hz', "-p 'rate_hz': expected NAME:=VALUE"),
    (':=100', "-p ':=100': expected NAME:=VALUE"),
    ('rate hz:=100', "-p 'rate hz:=100': expected NAME:=VALUE"),
    ('rate_hx:=100', "the generator has no parameter 'rate_hx'; it takes model_path,"),
    ('joints:=[a, b', "-p joints:=[a, b: the value '[a, b' is not YAML"),
    ('rate_hz:=fast', 'parameter rate_hz: expected a number'),
])
def test_a_malformed_override_is_named_and_exits_non_zero(
        trained: dict[str, Any], tmp_path: pathlib.Path,  # noqa: F811
        capsys: pytest.CaptureFixture[str], item: str, words: str) -> None:
    bag = write_pose_bag(tmp_path / 'bag', path_positions(5, (0.0, 0.0), (0.1, 0.1)))
    output = tmp_path / 'out.mcap'
    assert replay.main([str(bag), '--topic', '/pose', '--offline', '--model',
                        str(trained['path']), '--record', str(output), '-p', item]) == 1
    assert words in capsys.readouterr().err
    assert not output.exists()


@pytest.mark.ros
def test_live_replay_through_the_generator_matches_offline(
        trained: dict[str, Any], tmp_path: pathlib.Path) -> None:  # noqa: F811
    positions = path_positions(75, (-0.3, 0.9), (0.9, -0.2))  # 1.5 s at 50 Hz
    bag = write_pose_bag(tmp_path / 'bag', positions, rate_hz=POSE_RATE_HZ, frame_id=FRAME)
    live = tmp_path / 'live.mcap'
    # The same settings live and offline; a pose_timeout long enough that only the end of
    # the bag, not a busy scheduler, makes the pose stale.
    with generator_process(trained['path'], tmp_path / 'gen.log', pose_timeout=1.0):
        result = subprocess.run(
            [str(installed_executable('replay')), str(bag), '--topic', '/pose', '--record',
             str(live), '--wait-for-subscriber', '20', '--linger', '1.5'],
            env=ros_env(), capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    offline = tmp_path / 'offline.mcap'
    assert replay.main([str(bag), '--topic', '/pose', '--offline', '--model',
                        str(trained['path']), '--record', str(offline),
                        '-p', 'pose_timeout:=1.0']) == 0
    live_commands = read_mcap(live)['/cmd_twist']
    offline_v = np.array([twist_linear(m) for _, m in read_mcap(offline)['/cmd_twist']])
    assert len(live_commands) >= 10
    # Every command the live generator sent is one the offline logic computes for a pose of
    # the bag (values, not timing: when each one went out is the scheduler's business).
    for _, msg in live_commands:
        assert np.any(np.all(np.isclose(offline_v, twist_linear(msg), rtol=1e-9, atol=1e-12),
                             axis=1)), twist_linear(msg)
    assert np.all(twist_linear(live_commands[-1][1]) == 0.0)  # both end with the stale stop
    assert np.all(offline_v[-1] == 0.0)


def test_offline_replay_avoids_the_obstacles_file(trained: dict[str, Any],  # noqa: F811
                                                  tmp_path: pathlib.Path, capsys) -> None:
    positions = path_positions(50, (-0.3, 0.9), (0.9, -0.2))
    bag = write_pose_bag(tmp_path / 'bag', positions, rate_hz=POSE_RATE_HZ, frame_id=FRAME)
    # A ball over the 30th pose: the commands bend before it, and the state inside it stops.
    center = positions[30]
    cell = tmp_path / 'cell.yaml'
    cell.write_text(f'obstacles:\n  - {{name: ball, shape: sphere, center: {center.tolist()}, '
                    'size: 0.05}\n')
    output = tmp_path / 'offline.mcap'
    code = replay.main([str(bag), '--topic', '/pose', '--offline', '--model',
                        str(trained['path']), '--record', str(output), '-p', 'rate_hz:=100',
                        '-p', f'obstacles_file:={cell}'])
    assert code == 0
    messages = read_mcap(output)
    poses, commands = messages['/current_pose'], messages['/cmd_twist']
    pose_times = np.array([t for t, _ in poses])
    model = trained['model']
    bent = 0
    for log_time, msg in commands[:-1]:
        latest = np.searchsorted(pose_times, log_time, side='right') - 1
        assert latest < 30  # stopped (inside_obstacle) at the pose inside the ball
        expected = clipped(model.velocity(positions[latest, :2]))
        bent += not np.allclose(twist_linear(msg)[:2], expected, rtol=1e-9)
    assert bent > 0
    assert np.all(twist_linear(commands[-1][1]) == 0.0)
    cell.write_text('obstacles:\n  - {name: ball, shape: sphere, center: [0, 0], size: 1}\n')
    code = replay.main([str(bag), '--topic', '/pose', '--offline', '--model',
                        str(trained['path']), '--record', str(tmp_path / 'x.mcap'),
                        '-p', f'obstacles_file:={cell}'])
    assert code != 0
    assert 'cell.yaml' in capsys.readouterr().err
