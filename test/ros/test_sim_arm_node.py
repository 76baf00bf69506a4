"""The installed sim_arm node over loopback DDS: rate, joint and twist commands, time-out,
refused commands and parameters (real rclpy; time judged from message stamps)."""

from __future__ import annotations

import pathlib
import time
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest
from conftest import run_installed
from numpy.testing import assert_allclose
from sim_processes import ArmWatcher, installed_process

from stable_vf_ros.sim import JOINT_NAMES, SimulatedArm
from stable_vf_ros.sim.arm import READY

pytestmark = pytest.mark.ros

START = READY + np.array([0.2, 0.1, 0.0, 0.2, 0.0, 0.0, 0.0])


@pytest.fixture(scope='module')
def sim_arm(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[Any, pathlib.Path]]:
    """One installed sim_arm for the module, started at START."""
    log_path = tmp_path_factory.mktemp('sim_arm') / 'sim_arm.log'
    with installed_process('sim_arm', log_path, {'initial_positions': START,
                                                 'command_timeout': 0.2}) as process:
        yield process, log_path


def wait_for_log(log_path: pathlib.Path, text: str, ros: Any, timeout: float = 10.0) -> bool:
    return ros.spin_until(lambda: text in log_path.read_text(), timeout)


def settle(watcher: ArmWatcher, ros: Any, timeout: float = 10.0) -> np.ndarray:
    """Wait until the arm is at rest (joint_states velocities ~ 0); return its joints."""
    assert ros.spin_until(lambda: len(watcher.joints) > 5 and all(
        np.abs(qd).max() < 1e-3 for _, _, qd in watcher.joints[-5:]), timeout), 'arm moves'
    return watcher.latest_joints()


def measured_rate(stamps: list[float]) -> tuple[float, float]:
    """(mean rate from first to last stamp, median period) of message stamps."""
    t = np.array(stamps)
    return (len(t) - 1) / (t[-1] - t[0]), float(np.median(np.diff(t)))


def test_sim_arm_publishes_joint_states_and_pose_at_its_rate(
        sim_arm: tuple[Any, pathlib.Path], ros: Any) -> None:
    process, _ = sim_arm
    watcher = ArmWatcher(ros)
    watcher.wait_ready(process)
    mark_joints, mark_poses = len(watcher.joints), len(watcher.poses)
    ros.spin_for(2.0)
    for stamps in ([s for s, _, _ in watcher.joints[mark_joints:]],
                   [s for s, _, _ in watcher.poses[mark_poses:]]):
        rate, period = measured_rate(stamps)
        # Judged from the stamps: never faster than 500 Hz, and clearly the 500 Hz setting
        # (the 100 Hz one gives 10 ms). How close to 2 ms a loaded machine keeps it is the
        # scheduler's business (3.7 ms beside four busy loops): the benchmark reports rates.
        assert 0.0017 < period < 0.006, period
        assert np.all(np.diff(stamps) > 0) and rate < 1.02 * 500, rate
    assert watcher.joint_names == list(JOINT_NAMES) and watcher.frame_id == 'base'
    expected_position, expected_orientation = SimulatedArm(START).ee_pose()
    assert_allclose(watcher.latest_position(), expected_position, atol=1e-3)
    assert_allclose(watcher.poses[-1][2], expected_orientation, atol=1e-3)


def test_rate_is_a_parameter_and_sigint_ends_the_node_cleanly(tmp_path: pathlib.Path,
                                                             ros: Any) -> None:
    log_path = tmp_path / 'sim_arm.log'
    with installed_process('sim_arm', log_path, {'rate_hz': 100.0},
                           remaps=['joint_states:=slow_joints', 'ee_pose:=slow_pose',
                                   'cmd_twist:=slow_twist']) as process:
        from geometry_msgs.msg import PoseStamped

        stamps: list[float] = []
        node = ros.create_node('slow_watcher')
        node.create_subscription(PoseStamped, 'slow_pose', lambda m: stamps.append(
            m.header.stamp.sec + m.header.stamp.nanosec * 1e-9), 100)
        assert ros.spin_until(lambda: process.poll() is not None or len(stamps) > 5, 30.0)
        mark = len(stamps)
        ros.spin_for(2.0)
        rate, period = measured_rate(stamps[mark:])
        assert abs(period - 0.01) < 0.001, period
        assert rate < 1.02 * 100, rate
    # installed_process sent SIGINT: exit code 0, no traceback
    assert process.returncode == 0, log_path.read_text()
    assert 'Traceback' not in log_path.read_text()


def test_joint_velocity_commands_move_the_joints_until_they_time_out(
        sim_arm: tuple[Any, pathlib.Path], ros: Any) -> None:
    process, log_path = sim_arm
    watcher = ArmWatcher(ros)
    watcher.wait_ready(process)
    before = settle(watcher, ros)
    command = np.array([0.4, 0.0, 0.0, 0.0, 0.0, 0.0, -0.3])
    mark = len(watcher.joints)
    watcher.stream(lambda: watcher.send_joint_velocities(command), 1.0)
    moving = [(t, q, qd) for t, q, qd in watcher.joints[mark:] if np.abs(qd).max() > 0.01]
    assert moving, 'the joints did not move'
    # While commanded the joints run at the commanded velocity (from joint_states).
    assert_allclose(moving[len(moving) // 2][2], command, atol=0.02)
    # Time-out: the arm stops by itself within command_timeout (0.2 s) plus tracking time.
    stopped_at = time.monotonic()
    after = settle(watcher, ros)
    assert time.monotonic() - stopped_at < 3.0
    assert wait_for_log(log_path, 'no command for 0.2 s: stopping', ros)
    moved = after - before
    elapsed = watcher.joints[-1][0] - watcher.joints[mark][0]
    assert moved[0] > 0.3 and abs(moved[6] / moved[0] - command[6] / command[0]) < 0.05
    assert np.abs(moved[1:6]).max() < 1e-3
    assert moved[0] < 0.4 * elapsed  # it did not run on after the commands stopped
    ros.spin_for(0.5)
    assert_allclose(watcher.latest_joints(), after, atol=1e-4)


def test_commands_of_the_wrong_length_are_refused_with_a_log(
        sim_arm: tuple[Any, pathlib.Path], ros: Any) -> None:
    process, log_path = sim_arm
    watcher = ArmWatcher(ros)
    watcher.wait_ready(process)
    before = settle(watcher, ros)
    watcher.stream(lambda: watcher.send_joint_velocities([0.5, 0.5, 0.5]), 0.5)
    assert wait_for_log(log_path, 'joint velocity command refused: expected 7 finite values', ros)
    assert 'got 3' in log_path.read_text()
    watcher.stream(lambda: watcher.send_twist((0.05, 0, 0), frame_id='world'), 0.5)
    assert wait_for_log(log_path, "twist command refused: frame 'world', expected 'base'", ros)
    ros.spin_for(0.3)
    assert_allclose(watcher.latest_joints(), before, atol=1e-4)


def test_twist_commands_move_the_end_effector_in_the_commanded_direction(
        sim_arm: tuple[Any, pathlib.Path], ros: Any) -> None:
    process, _ = sim_arm
    watcher = ArmWatcher(ros)
    watcher.wait_ready(process)
    settle(watcher, ros)
    for linear in ([0.0, 0.05, 0.0], [-0.03, 0.0, 0.04]):
        start = watcher.latest_position()
        mark = len(watcher.poses)
        watcher.stream(lambda linear=linear: watcher.send_twist(linear), 1.0)
        settle(watcher, ros)
        moved = watcher.latest_position() - start
        direction = np.array(linear) / np.linalg.norm(linear)
        assert np.dot(moved, direction) / np.linalg.norm(moved) > 0.99, moved
        elapsed = watcher.poses[-1][0] - watcher.poses[mark][0]
        assert 0.6 * np.linalg.norm(linear) < np.linalg.norm(moved) < np.linalg.norm(
            linear) * elapsed, (moved, elapsed)


def test_a_bad_parameter_stops_the_node_with_a_message() -> None:
    result = run_installed('sim_arm', '--ros-args', '-p',
                           'initial_positions:=[0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]', timeout=60)
    assert result.returncode == 1
    assert 'parameter initial_positions: panda_joint4 = 0 rad is outside its limits' in (
        result.stdout + result.stderr)


def test_record_sim_demos_refuses_to_replace_a_file(tmp_path: pathlib.Path) -> None:
    existing = tmp_path / 'demos.mcap'
    existing.write_bytes(b'keep me')
    result = run_installed('record_sim_demos', str(existing), timeout=120)
    assert result.returncode == 1
    assert str(existing) in result.stderr and 'record_sim_demos:' in result.stderr
    assert existing.read_bytes() == b'keep me'
