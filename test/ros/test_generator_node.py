"""Tests of the generator node: the installed executable in a subprocess, real rclpy, loopback DDS.

A model is trained in the test (a certified 2-D field), the generator is started from the colcon
install tree with ``--ros-args``, and a test node in this process plays the robot.
"""

from __future__ import annotations

import contextlib
import math
import pathlib
import signal
import subprocess
import time
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest
import yaml
from conftest import REPO_ROOT, install_prefix, installed_executable, ros_env, wait_for
from numpy.testing import assert_allclose
from sim_processes import installed_process
from spiral_demos import spiral_demonstrations

import stable_vf_ros

pytestmark = pytest.mark.ros

FRAME = 'world'
GOAL = np.array([0.4, 0.3])
WORKSPACE_LOW = np.array([-0.5, -0.5])
WORKSPACE_HIGH = np.array([1.2, 1.2])
IDENTITY = (0.0, 0.0, 0.0, 1.0)


def synthetic_demonstrations() -> tuple[np.ndarray, np.ndarray]:
    """Three demonstrations of a stable spiral towards GOAL (positions, velocities)."""
    return spiral_demonstrations(GOAL)


@pytest.fixture(scope='module')
def trained(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """A certified and an uncertified model file, and the loaded certified model."""
    x, v = synthetic_demonstrations()
    workspace = stable_vf_ros.Workspace(WORKSPACE_LOW, WORKSPACE_HIGH)
    directory = tmp_path_factory.mktemp('models')
    statements = []
    for seed in range(6):  # the certificate is a proof, not a promise: take a seed it proves
        model = stable_vf_ros.fit(x, v, GOAL, workspace=workspace, seed=seed, certify=True,
                                  frame_id=FRAME, hidden_neurons=30)
        if model.certified:
            break
        statements.append(model.certificate_statement())
    else:
        pytest.fail(f'no certified model for a plain spiral in 6 seeds: {statements}')
    certified_path = directory / 'certified.json'
    model.save(certified_path)
    uncertified = stable_vf_ros.fit(x, v, GOAL, workspace=workspace, seed=0, certify=False,
                                    frame_id=FRAME, hidden_neurons=30)
    uncertified_path = directory / 'uncertified.json'
    uncertified.save(uncertified_path)
    return {'model': stable_vf_ros.load_model(certified_path), 'path': certified_path,
            'uncertified_path': uncertified_path}


# Where staleness is not what a test is about, a pose gap from a busy scheduler must not stop
# the generator: the tests run it with this pose_timeout unless they say otherwise.
TEST_POSE_TIMEOUT = 1.0


@contextlib.contextmanager
def generator_process(model_path: pathlib.Path, log_path: pathlib.Path,
                      **parameters: object) -> Iterator[subprocess.Popen[bytes]]:
    """Run the installed generator with the shipped params file plus ``-p`` overrides."""
    with installed_process('generator', log_path,
                           {'model_path': model_path, 'pose_timeout': TEST_POSE_TIMEOUT,
                            **parameters},
                           params_file=REPO_ROOT / 'config' / 'generator.yaml') as process:
        yield process


class Robot:
    """The test's side: publishes poses and goals, records commands, calls the services."""

    def __init__(self, ros: Any, *, output: str = 'twist') -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import PoseStamped, TwistStamped
        from std_msgs.msg import Bool
        from std_srvs.srv import SetBool, Trigger

        self.ros = ros
        self.node = ros.create_node('generator_test_robot')
        self.pose_pub = self.node.create_publisher(PoseStamped, 'current_pose', 10)
        self.goal_pub = self.node.create_publisher(PoseStamped, 'goal', 10)
        self.commands: list[tuple[float, Any]] = []
        topic, msg_type = ('cmd_twist', TwistStamped) if output == 'twist' else \
            ('cmd_pose', PoseStamped)
        self.command_sub = self.node.create_subscription(
            msg_type, topic, lambda m: self.commands.append((time.monotonic(), m)), 100)
        self.omega_values: list[bool] = []
        self.diagnostics: list[Any] = []
        self.node.create_subscription(
            DiagnosticArray, '/diagnostics', self._on_diagnostics, 10)
        self.reset_client = self.node.create_client(Trigger, '/stable_vf_generator/reset')
        self.enable_client = self.node.create_client(SetBool, '/stable_vf_generator/enable')
        self._bool = Bool
        self._pose_type = PoseStamped

    def _on_diagnostics(self, msg: Any) -> None:
        for status in msg.status:
            if status.name.startswith('stable_vf_generator'):
                self.diagnostics.append({kv.key: kv.value for kv in status.values})

    def subscribe_omega_exit(self) -> None:
        """Subscribe (late, transient local) to omega_exit."""
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

        qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.node.create_subscription(self._bool, 'omega_exit',
                                      lambda m: self.omega_values.append(bool(m.data)), qos)

    def wait_ready(self, process: subprocess.Popen[bytes], timeout: float = 20.0) -> None:
        ready = self.ros.spin_until(
            lambda: process.poll() is not None or (
                self.pose_pub.get_subscription_count() > 0
                and self.command_sub.get_publisher_count() > 0
                and self.reset_client.service_is_ready()), timeout)
        assert process.poll() is None, f'generator exited with {process.returncode}'
        assert ready, 'generator did not come up'

    def pose_message(self, position: tuple[float, ...], frame: str = FRAME,
                     orientation: tuple[float, ...] = IDENTITY) -> Any:
        msg = self._pose_type()
        msg.header.frame_id = frame
        msg.header.stamp = self.node.get_clock().now().to_msg()
        msg.pose.position.x, msg.pose.position.y = float(position[0]), float(position[1])
        msg.pose.position.z = float(position[2]) if len(position) > 2 else 0.0
        (msg.pose.orientation.x, msg.pose.orientation.y, msg.pose.orientation.z,
         msg.pose.orientation.w) = orientation
        return msg

    def publish_pose(self, position: tuple[float, ...], frame: str = FRAME,
                     orientation: tuple[float, ...] = IDENTITY) -> None:
        self.pose_pub.publish(self.pose_message(position, frame, orientation))

    def stream_pose(self, position: tuple[float, ...], duration: float, *,
                    frame: str = FRAME, rate: float = 100.0) -> None:
        """Publish one pose repeatedly for ``duration`` seconds while spinning."""
        end = time.monotonic() + duration
        while time.monotonic() < end:
            self.publish_pose(position, frame)
            self.ros.spin_for(1.0 / rate)

    def stream_until(self, position: tuple[float, ...], condition: Any, *,
                     timeout: float = 15.0, frame: str = FRAME) -> bool:
        """Publish one pose at about 100 Hz until ``condition()`` holds (or the timeout)."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if condition():
                return True
            self.publish_pose(position, frame)
            self.ros.spin_for(0.01)
        return bool(condition())

    def commands_after(self, position: tuple[float, ...], count: int, *,
                       frame: str = FRAME) -> list[Any]:
        """Stream a pose until ``count`` commands arrived after it had time to take effect.

        Commands are counted from the fifth one received while streaming this pose, so the
        ones computed from an earlier pose are past.
        """
        start = len(self.commands)
        assert self.stream_until(position, lambda: len(self.commands) >= start + 5,
                                 frame=frame), 'no commands while streaming'
        mark = len(self.commands)
        assert self.stream_until(position, lambda: len(self.commands) >= mark + count,
                                 frame=frame), f'fewer than {count} commands'
        return [m for _, m in self.commands[mark:]]

    def call(self, client: Any, request: Any, timeout: float = 5.0) -> Any:
        future = client.call_async(request)
        assert self.ros.spin_until(future.done, timeout), 'service call timed out'
        return future.result()

    def reset(self) -> Any:
        from std_srvs.srv import Trigger

        return self.call(self.reset_client, Trigger.Request())

    def enable(self, flag: bool) -> Any:
        from std_srvs.srv import SetBool

        return self.call(self.enable_client, SetBool.Request(data=flag))

    def latest_diagnostics(self, predicate: Any, timeout: float = 3.0, *,
                           keep_pose: tuple[float, ...] | None = None) -> dict[str, str]:
        """Wait for a diagnostics message (from now on) satisfying ``predicate``; return it.

        With ``keep_pose`` the pose keeps streaming meanwhile (so the pose does not go stale).
        """
        start = len(self.diagnostics)

        def matching() -> list[dict[str, str]]:
            if keep_pose is not None:
                self.publish_pose(keep_pose)
            return [d for d in self.diagnostics[start:] if predicate(d)]

        assert self.ros.spin_until(lambda: bool(matching()), timeout), self.diagnostics[-3:]
        return matching()[0]


def linear(msg: Any) -> np.ndarray:
    return np.array([msg.twist.linear.x, msg.twist.linear.y, msg.twist.linear.z])


def stamp_seconds(msg: Any) -> float:
    return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9


def expected_twist(model: Any, point: np.ndarray, *, speed_scale: float = 1.0,
                   max_speed: float = 0.25, offset: np.ndarray | None = None) -> np.ndarray:
    v = speed_scale * model.velocity(point - (0.0 if offset is None else offset))
    speed = np.linalg.norm(v)
    return v * (max_speed / speed) if max_speed > 0 and speed > max_speed else v


def settle_commands(robot: Robot, position: tuple[float, ...], count: int = 5) -> list:
    """Stream a pose; return ``count`` commands computed once it took effect."""
    return robot.commands_after(position, count)


# ------------------------------------------------------------------------------ tests
def test_installed_params_file_lists_every_parameter_with_the_node_default() -> None:
    from stable_vf_ros.core.settings import defaults
    from stable_vf_ros.runtime.config import GeneratorConfig

    path = install_prefix() / 'stable_vf_ros' / 'share' / 'stable_vf_ros' / 'config' / \
        'generator.yaml'
    values = yaml.safe_load(path.read_text())['stable_vf_generator']['ros__parameters']
    assert values == defaults(GeneratorConfig)


def test_a_required_signature_refuses_unsigned_and_forged_models(
        trained: dict[str, Any], tmp_path: pathlib.Path) -> None:
    key_file = tmp_path / 'site.key'
    key_file.write_text('a site key of enough length\n')
    signed = tmp_path / 'signed.json'
    trained['model'].save(signed, signing_key=key_file.read_bytes().strip())
    executable = str(installed_executable('generator'))

    def start(model: pathlib.Path, key: pathlib.Path) -> subprocess.CompletedProcess[str]:
        return subprocess.run([executable, '--ros-args', '-p', f'model_path:={model}',
                               '-p', f'require_signature_key_file:={key}'],
                              env=ros_env(), capture_output=True, text=True, timeout=60)

    for model, key, words in ((trained['path'], key_file, 'not signed'),
                              (signed, tmp_path / 'missing.key', 'missing.key')):
        result = start(model, key)
        assert result.returncode == 1, result.stdout + result.stderr
        assert words in result.stdout + result.stderr
    robot_log = tmp_path / 'gen.log'
    with generator_process(signed, robot_log, require_signature_key_file=key_file) as process:
        assert wait_for(lambda: 'commands at' in robot_log.read_text() or
                        process.poll() is not None, 30.0)
        assert process.poll() is None, robot_log.read_text()


def test_bad_model_path_and_uncertified_model_exit_nonzero(trained: dict[str, Any],
                                                           tmp_path: pathlib.Path) -> None:
    executable = str(installed_executable('generator'))
    missing = tmp_path / 'no_such_model.json'
    result = subprocess.run([executable, '--ros-args', '-p', f'model_path:={missing}'],
                            env=ros_env(), capture_output=True, text=True, timeout=60)
    assert result.returncode != 0
    assert str(missing) in result.stderr + result.stdout
    result = subprocess.run(
        [executable, '--ros-args', '-p', f"model_path:={trained['uncertified_path']}"],
        env=ros_env(), capture_output=True, text=True, timeout=60)
    assert result.returncode != 0
    assert 'allow_uncertified' in result.stderr + result.stdout


def test_commands_follow_the_field_with_stamps_frame_and_rate(
        ros: Any, trained: dict[str, Any], tmp_path: pathlib.Path) -> None:
    model = trained['model']
    robot = Robot(ros)
    with generator_process(trained['path'], tmp_path / 'gen.log', speed_scale=0.5,
                           max_linear_speed=0.25) as process:
        robot.wait_ready(process)
        for point in ((-0.3, 0.9), (1.0, -0.2), (0.2, 0.2), (0.8, 0.7)):
            commands = settle_commands(robot, point)
            expected = expected_twist(model, np.array(point), speed_scale=0.5)
            for msg in commands:
                assert msg.header.frame_id == FRAME
                assert_allclose(linear(msg)[:2], expected, rtol=1e-9, atol=1e-12)
                assert linear(msg)[2] == 0.0
        # Stamps: the node's clock, strictly increasing (the rate is a benchmark figure).
        window = settle_commands(robot, (0.0, 0.0), count=50)
        now = robot.node.get_clock().now().nanoseconds * 1e-9
        stamps = np.array([stamp_seconds(m) for m in window])
        assert np.all(np.diff(stamps) > 0.0)
        assert stamps[0] <= now and now - stamps[-1] < 10.0
        diagnostics = robot.latest_diagnostics(lambda d: d['state'] == 'running',
                                               keep_pose=(0.0, 0.0))
        assert diagnostics['certified'] == 'true'
        # The full statement is in the diagnostics, the start-up log has one short line.
        assert diagnostics['certificate'].startswith(model.certificate_statement())
        assert 'obstacle avoidance' in diagnostics['certificate']
        lines = [line for line in (tmp_path / 'gen.log').read_text().splitlines()
                 if 'certificate' in line]
        assert len(lines) == 1 and len(lines[0]) <= 200, lines
        assert lines[0].endswith(f': certificate: {model.certificate_brief()}; modified by '
                                 'obstacle avoidance (full statement in diagnostics)')
        # ~/planned_path: a rollout of the field from the current pose, in the model frame.
        from nav_msgs.msg import Path

        paths: list[Any] = []
        robot.node.create_subscription(Path, '/stable_vf_generator/planned_path',
                                       paths.append, 1)
        def first_point(path: Any) -> np.ndarray:
            return np.array([path.poses[0].pose.position.x, path.poses[0].pose.position.y])

        end = time.monotonic() + 5.0
        # Paths planned before the new pose arrived start elsewhere: wait for one from it.
        while time.monotonic() < end and not (
                paths and np.allclose(first_point(paths[-1]), [-0.3, 0.9])):
            robot.stream_pose((-0.3, 0.9), 0.05)
        assert paths, 'no planned path'
        points = np.array([[p.pose.position.x, p.pose.position.y] for p in paths[-1].poses])
        assert paths[-1].header.frame_id == FRAME and len(points) == 101  # path_points + 1
        assert_allclose(points[0], [-0.3, 0.9], atol=1e-9)
        assert np.linalg.norm(points[-1] - GOAL) < np.linalg.norm(points[0] - GOAL)
        assert np.all(points >= WORKSPACE_LOW) and np.all(points <= WORKSPACE_HIGH)


def test_omega_exit_latched_zero_twist_silence_and_reset_rules(
        ros: Any, trained: dict[str, Any], tmp_path: pathlib.Path) -> None:
    robot = Robot(ros)
    log_path = tmp_path / 'gen.log'
    with generator_process(trained['path'], log_path) as process:
        robot.wait_ready(process)
        assert robot.stream_until((0.0, 0.0), lambda: len(robot.commands) >= 3)
        mark = len(robot.commands)
        assert robot.stream_until((1.5, 0.0), lambda: any(  # outside Omega = [-0.5, 1.2]^2
            np.all(linear(m) == 0.0) for _, m in robot.commands[mark:]))
        robot.stream_pose((1.5, 0.0), 0.3)  # and then nothing more
        after_exit = [m for _, m in robot.commands[mark:]]
        assert len(after_exit) >= 1
        stop = [m for m in after_exit if np.all(linear(m) == 0.0)]
        assert len(stop) == 1 and after_exit[-1] is stop[0], 'one zero twist, then silence'
        robot.subscribe_omega_exit()  # a late subscriber still gets the latched true
        assert robot.ros.spin_until(lambda: robot.omega_values == [True], 5.0)
        response = robot.reset()
        assert not response.success and 'outside' in response.message
        mark = len(robot.commands)
        robot.stream_pose((0.0, 0.0), 0.3)
        assert len(robot.commands) == mark, 'silent while stopped, even back inside Omega'
        response = robot.reset()
        assert response.success, response.message
        assert robot.ros.spin_until(lambda: robot.omega_values[-1:] == [False], 5.0)
        assert robot.stream_until((0.0, 0.0), lambda: len(robot.commands) > mark + 5)
        assert robot.reset().success  # nothing to reset while running
    log = log_path.read_text()
    assert log.count('stopped (omega_exit)') == 1, log


def test_shutdown_sends_a_zero_twist_last(ros: Any, trained: dict[str, Any],
                                           tmp_path: pathlib.Path) -> None:
    robot = Robot(ros)
    # a long pose_timeout, so that the shutdown and not a stale pose is what stops it
    with generator_process(trained['path'], tmp_path / 'gen.log', pose_timeout=5.0) as process:
        robot.wait_ready(process)
        assert robot.stream_until((0.0, 0.0), lambda: bool(robot.commands) and bool(
            np.linalg.norm(linear(robot.commands[-1][1])) > 0.0))
        process.send_signal(signal.SIGINT)
        assert robot.ros.spin_until(lambda: process.poll() is not None, 10.0)
        # a consumer that holds the last command must be left with zero
        assert robot.ros.spin_until(lambda: not np.any(linear(robot.commands[-1][1])), 5.0)
    assert process.returncode == 0
    assert 'shutdown' in (tmp_path / 'gen.log').read_text()


def test_another_nodes_true_stops_it_and_enable_rules(
        ros: Any, trained: dict[str, Any], tmp_path: pathlib.Path) -> None:
    from std_msgs.msg import Bool

    robot = Robot(ros)
    watchdog = robot.node.create_publisher(Bool, 'omega_exit', 10)  # default (volatile) QoS
    with generator_process(trained['path'], tmp_path / 'gen.log') as process:
        robot.wait_ready(process)
        assert robot.ros.spin_until(lambda: watchdog.get_subscription_count() > 0, 5.0)
        assert robot.stream_until((0.0, 0.0), lambda: len(robot.commands) >= 3)
        watchdog.publish(Bool(data=True))
        assert robot.stream_until((0.0, 0.0),
                                  lambda: np.all(linear(robot.commands[-1][1]) == 0.0))
        mark = len(robot.commands)
        robot.stream_pose((0.0, 0.0), 0.3)
        assert len(robot.commands) == mark
        diagnostics = robot.latest_diagnostics(lambda d: d['state'] == 'stopped',
                                               keep_pose=(0.0, 0.0))
        assert diagnostics['stop_reason'] == 'watchdog'
        assert robot.reset().success
        # ~/enable false: one zero twist, silence; reset refused; enable true resumes.
        running_from = len(robot.commands)
        assert robot.stream_until((0.0, 0.0), lambda: len(robot.commands) >= running_from + 3)
        assert robot.enable(False).success
        assert robot.stream_until((0.0, 0.0),
                                  lambda: np.all(linear(robot.commands[-1][1]) == 0.0))
        mark = len(robot.commands)
        robot.stream_pose((0.0, 0.0), 0.2)
        assert len(robot.commands) == mark
        response = robot.reset()
        assert not response.success and 'enable' in response.message
        assert robot.enable(True).success
        assert robot.stream_until((0.0, 0.0), lambda: len(robot.commands) > mark + 5)


def test_stale_nan_and_wrong_frame_poses_stop(
        ros: Any, trained: dict[str, Any], tmp_path: pathlib.Path) -> None:
    robot = Robot(ros)
    log_path = tmp_path / 'gen.log'
    timeout = 0.5
    with generator_process(trained['path'], log_path, pose_timeout=timeout) as process:
        robot.wait_ready(process)
        # Stale: poses stop; one zero twist follows, never before pose_timeout has passed
        # (judged from the stamps: the last pose's and the stop command's).
        assert robot.stream_until((0.0, 0.0), lambda: len(robot.commands) >= 3)
        last_pose = robot.pose_message((0.0, 0.0))
        robot.pose_pub.publish(last_pose)
        mark = len(robot.commands)
        assert robot.ros.spin_until(lambda: any(
            np.all(linear(m) == 0.0) for _, m in robot.commands[mark:]), 15.0)
        stop = robot.commands[-1][1]
        assert np.all(linear(stop) == 0.0)
        assert stamp_seconds(stop) - stamp_seconds(last_pose) >= timeout - 1e-3
        assert robot.latest_diagnostics(lambda d: d['state'] == 'stopped')['stop_reason'] == \
            'stale_pose'
        # NaN pose.
        robot.stream_pose((0.0, 0.0), 0.1)
        assert robot.reset().success
        running_from = len(robot.commands)
        assert robot.stream_until((0.0, 0.0), lambda: len(robot.commands) >= running_from + 3)
        mark = len(robot.commands)
        robot.publish_pose((math.nan, 0.0))  # one NaN pose, at once followed by valid ones
        assert robot.stream_until((0.0, 0.0), lambda: len(robot.commands) > mark and np.all(
            linear(robot.commands[-1][1]) == 0.0))
        robot.stream_pose((0.0, 0.0), 0.2)
        tail = [m for _, m in robot.commands[mark:]]
        assert tail and np.all(linear(tail[-1]) == 0.0) and all(
            np.all(np.isfinite(linear(m))) for m in tail)
        assert robot.latest_diagnostics(lambda d: d['state'] == 'stopped',
                                        keep_pose=(0.0, 0.0))['stop_reason'] == 'invalid_pose'
        robot.publish_pose((math.nan, 0.0))
        robot.ros.spin_for(0.05)
        assert not robot.reset().success  # latest pose is NaN
        # Wrong frame: rejected (never used), so the pose goes stale and the generator stops.
        robot.stream_pose((0.0, 0.0), 0.1)
        assert robot.reset().success
        running_from = len(robot.commands)
        assert robot.stream_until((0.0, 0.0), lambda: len(robot.commands) >= running_from + 3)
        mark = len(robot.commands)
        assert robot.stream_until((1.0, 1.0), lambda: len(robot.commands) > mark and np.all(
            linear(robot.commands[-1][1]) == 0.0), frame='map')
        tail = [m for _, m in robot.commands[mark:]]
        expected_inside = expected_twist(trained['model'], np.array([0.0, 0.0]))
        for msg in tail[:-1]:
            assert_allclose(linear(msg)[:2], expected_inside, rtol=1e-9)  # never the map pose
        assert np.all(linear(tail[-1]) == 0.0)
        assert robot.latest_diagnostics(lambda d: d['state'] == 'stopped')['stop_reason'] == \
            'stale_pose'
    log = log_path.read_text()
    assert "rejected pose in frame 'map'" in log
    for reason in ('stale_pose', 'invalid_pose'):
        assert log.count(f'stopped ({reason})') == (2 if reason == 'stale_pose' else 1), log


def test_goal_change_moves_the_attractor(ros: Any, trained: dict[str, Any],
                                         tmp_path: pathlib.Path) -> None:
    model = trained['model']
    robot = Robot(ros)
    with generator_process(trained['path'], tmp_path / 'gen.log') as process:
        robot.wait_ready(process)
        assert robot.ros.spin_until(lambda: robot.goal_pub.get_subscription_count() > 0, 5.0)
        assert robot.stream_until((0.3, 0.2), lambda: len(robot.commands) >= 3)
        robot.goal_pub.publish(robot.pose_message((0.5, 0.4, 0.0)))
        commands = settle_commands(robot, (0.3, 0.2))
        offset = np.array([0.1, 0.1])
        expected = expected_twist(model, np.array([0.3, 0.2]), offset=offset)
        assert_allclose(linear(commands[-1])[:2], expected, rtol=1e-9)
        assert robot.latest_diagnostics(lambda d: d['goal'] == '[0.5, 0.4]',
                                        keep_pose=(0.3, 0.2))
        # A goal that would put the state outside the moved Omega is refused.
        robot.goal_pub.publish(robot.pose_message((-0.5, -0.5, 0.0)))
        commands = settle_commands(robot, (0.3, 0.2))
        assert_allclose(linear(commands[-1])[:2], expected, rtol=1e-9)
        # A goal in another frame is refused.
        robot.goal_pub.publish(robot.pose_message((0.4, 0.3, 0.0), frame='map'))
        commands = settle_commands(robot, (0.3, 0.2))
        assert_allclose(linear(commands[-1])[:2], expected, rtol=1e-9)


def test_closed_loop_reaches_the_goal_from_several_starts(
        ros: Any, trained: dict[str, Any], tmp_path: pathlib.Path) -> None:
    tolerance = 0.01
    robot = Robot(ros)
    with generator_process(trained['path'], tmp_path / 'gen.log', speed_scale=5.0,
                           max_linear_speed=2.5, goal_tolerance=tolerance) as process:
        robot.wait_ready(process)
        for start in ((-0.4, 1.1), (1.1, -0.4), (1.1, 1.1)):
            position = np.array([start[0], start[1], 0.0])
            robot.publish_pose(tuple(position))
            robot.ros.spin_for(0.05)
            handled = len(robot.commands)
            last_stamp: float | None = None
            deadline = time.monotonic() + 60.0  # simulated time follows the stamps
            while time.monotonic() < deadline:
                robot.ros.spin_once(0.005)
                for _, msg in robot.commands[handled:]:
                    stamp = stamp_seconds(msg)
                    if last_stamp is not None:
                        position = position + (stamp - last_stamp) * linear(msg)
                    last_stamp = stamp
                handled = len(robot.commands)
                robot.publish_pose(tuple(position))
                if np.linalg.norm(position[:2] - GOAL) <= tolerance and \
                        np.all(linear(robot.commands[-1][1]) == 0.0):
                    break
            assert np.linalg.norm(position[:2] - GOAL) <= tolerance, (start, position)
            assert np.all(position[:2] >= WORKSPACE_LOW) and np.all(position[:2] <= WORKSPACE_HIGH)


def test_pose_mode_publishes_integrated_target(ros: Any, trained: dict[str, Any],
                                               tmp_path: pathlib.Path) -> None:
    model = trained['model']
    robot = Robot(ros, output='pose')
    with generator_process(trained['path'], tmp_path / 'gen.log', output='pose',
                           lookahead=0.2, substeps=4, max_linear_speed=0.0) as process:
        robot.wait_ready(process)
        commands = settle_commands(robot, (-0.2, 0.9))
        # RK4 (checked against the exact solution in test_rollout), 4 steps of 0.05 s
        x = stable_vf_ros.rollout(model, np.array([-0.2, 0.9]), 0.05, 4)[-1]
        target = commands[-1].pose.position
        assert commands[-1].header.frame_id == FRAME
        assert_allclose([target.x, target.y], x, rtol=1e-9)
        # Stopped in pose mode: the last safe pose once, then silence.
        mark = len(robot.commands)
        assert robot.stream_until((2.0, 0.9), lambda: len(robot.commands) > mark and np.allclose(
            [robot.commands[-1][1].pose.position.x, robot.commands[-1][1].pose.position.y],
            [-0.2, 0.9]))
        robot.stream_pose((2.0, 0.9), 0.2)
        tail = [m for _, m in robot.commands[mark:]]
        assert_allclose([tail[-1].pose.position.x, tail[-1].pose.position.y], [-0.2, 0.9])


def test_in_process_node_with_executor_timer(ros: Any, trained: dict[str, Any]) -> None:
    from rclpy.parameter import Parameter

    from stable_vf_ros.ros.generator_node import GeneratorNode, GeneratorStartupError

    robot = Robot(ros)
    node = ros.add_node(GeneratorNode(context=ros.context, parameter_overrides=[
        Parameter('model_path', value=str(trained['path'])),
        Parameter('timer_mode', value='executor'),
        Parameter('rate_hz', value=50)]))  # an integer, as `-p rate_hz:=50` gives
    assert node.config.rate_hz == 50.0
    assert node.timer_mode == 'executor'
    assert wait_for(lambda: robot.pose_pub.get_subscription_count() > 0, 5.0, spin=ros.spin_once)
    commands = settle_commands(robot, (0.0, 0.0), count=8)
    assert_allclose(linear(commands[-1])[:2], expected_twist(trained['model'], np.zeros(2)))
    for name, value in (('output', 'wrench'), ('rate_hz', 'fast'), ('substeps', 2.5),
                        ('allow_uncertified', 1)):
        with pytest.raises(GeneratorStartupError, match=name):
            GeneratorNode(context=ros.context, parameter_overrides=[
                Parameter('model_path', value=str(trained['path'])),
                Parameter(name, value=value)])



def test_live_parameters_are_checked_and_applied(ros: Any, trained: dict[str, Any],
                                                 tmp_path: pathlib.Path) -> None:
    """``ros2 param set`` on the running generator: bad values refused with a reason."""
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient

    model = trained['model']
    robot = Robot(ros)
    client = AsyncParameterClient(robot.node, 'stable_vf_generator')
    with generator_process(trained['path'], tmp_path / 'gen.log') as process:
        robot.wait_ready(process)
        assert client.wait_for_services(timeout_sec=10.0)

        def set_one(name: str, value: object) -> Any:
            future = client.set_parameters([Parameter(name, value=value)])
            assert robot.ros.spin_until(future.done, 10.0)
            (result,) = future.result().results
            return result

        def current(name: str) -> Any:
            future = client.get_parameters([name])
            assert robot.ros.spin_until(future.done, 10.0)
            from rclpy.parameter import parameter_value_to_python
            return parameter_value_to_python(future.result().values[0])

        # rclpy checks the declared range first; our check does types and strict bounds.
        for name, value, reason in (('max_linear_speed', 'fast', 'expected a number'),
                                    ('max_linear_speed', -1.0, 'out of range'),
                                    ('substeps', 0, 'out of range'),
                                    ('substeps', 2.5, 'expected an integer'),
                                    ('pose_timeout', 0.0, 'must be > 0'),
                                    # bounded, so that no legal value overflows a command
                                    ('speed_scale', 1e308, 'out of range'),
                                    ('off_axis_gain', 1e6, 'out of range')):
            result = set_one(name, value)
            assert not result.successful and name in result.reason and reason in result.reason, (
                name, value, result.reason)
        assert current('max_linear_speed') == 0.25  # the refused value was not taken
        result = set_one('rate_hz', -5.0)
        assert not result.successful and 'read-only' in result.reason.lower()
        assert current('rate_hz') == 100.0
        # A good value applies from the next command on.
        result = set_one('max_linear_speed', 0.05)
        assert result.successful, result.reason
        assert current('max_linear_speed') == 0.05
        commands = settle_commands(robot, (-0.3, 0.9))
        expected = expected_twist(model, np.array([-0.3, 0.9]), max_speed=0.05)
        assert np.linalg.norm(expected) == pytest.approx(0.05)  # the clip is active here
        assert_allclose(linear(commands[-1])[:2], expected, rtol=1e-9)
        result = set_one('max_linear_speed', 3)  # an integer, as `ros2 param set` may give
        assert result.successful, result.reason
    assert "parameters changed: max_linear_speed = 0.05" in (tmp_path / 'gen.log').read_text()


def test_a_10_khz_pose_flood_is_survived_and_followed(ros: Any, trained: dict[str, Any],
                                                      tmp_path: pathlib.Path) -> None:
    """Poses far faster than the command rate: the generator keeps running on the latest.

    (Rates and latency under the flood are benchmark figures; this checks behaviour.)
    """
    model = trained['model']
    robot = Robot(ros)
    with generator_process(trained['path'], tmp_path / 'gen.log') as process:
        robot.wait_ready(process)
        settle_commands(robot, (0.0, 0.0))
        flood = robot.pose_message((-0.3, 0.9))
        published = 0
        end = time.monotonic() + 2.0
        while time.monotonic() < end:  # as fast as Python publishes: about 10 kHz here
            for _ in range(100):
                flood.header.stamp = robot.node.get_clock().now().to_msg()
                robot.pose_pub.publish(flood)
            published += 100
            robot.ros.spin_once(0.0)
        assert process.poll() is None, 'the generator died under the flood'
        commands = settle_commands(robot, (-0.3, 0.9))
        expected = expected_twist(model, np.array([-0.3, 0.9]))
        for msg in commands:
            assert_allclose(linear(msg)[:2], expected, rtol=1e-9)
        assert robot.latest_diagnostics(lambda d: d['state'] == 'running',
                                        keep_pose=(-0.3, 0.9))
        commands = settle_commands(robot, (1.0, -0.2))  # and it follows the next pose
        assert_allclose(linear(commands[-1])[:2], expected_twist(model, np.array([1.0, -0.2])),
                        rtol=1e-9)
    assert published >= 2_000
    log = (tmp_path / 'gen.log').read_text()
    assert log.count('stopped (') == log.count('stopped (shutdown)'), log  # no other stop
