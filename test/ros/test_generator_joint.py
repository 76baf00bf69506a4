"""Joint space end to end: a JointState bag, the installed trainer, the installed generator.

A 7-joint recording (sensor_msgs/JointState with a still gripper joint) is written in the test,
the installed trainer learns a joint-space model from it (``space:=joint``), and the installed
generator runs it over loopback DDS against a test node that plays ros2_control: it publishes
``joint_states`` and records ``/forward_velocity_controller/commands`` or
``/joint_trajectory_controller/joint_trajectory``.
"""

from __future__ import annotations

import pathlib
import subprocess
import time
from typing import Any

import numpy as np
import pytest
from conftest import installed_executable, ros_env
from demo_bags import JOINT_NAMES, write_joint_bag
from numpy.testing import assert_allclose
from test_generator_node import generator_process

import stable_vf_ros

pytestmark = pytest.mark.ros

#: The arm's joints in the order a robot driver publishes them: shuffled, gripper included.
PUBLISHED_NAMES = ('finger_0', *JOINT_NAMES[::-1])
MAX_JOINT_SPEED = 0.5


@pytest.fixture(scope='module')
def joint_model(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """Train a 7-joint model with the installed trainer from a JointState bag (ROS 1 bag)."""
    directory = tmp_path_factory.mktemp('joint_model')
    bag = write_joint_bag(directory / 'reaches.bag', storage='ros1', extra_joints=1)
    output = directory / 'joints.json'
    # Default proof 'auto': in 7-D the run-time safety filter proves the executed field.
    run = subprocess.run(
        [str(installed_executable('trainer')), '--ros-args', '-p', f'bags:=[{bag}]',
         '-p', 'space:=joint', '-p', 'plot:=false',
         '-p', f'output:={output}'],
        env=ros_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        timeout=300)
    assert run.returncode == 0, run.stdout
    assert "learning ['fr3_joint1'" in run.stdout and "leaving out ['finger_0']" in run.stdout
    model = stable_vf_ros.load_model(output)
    assert model.space == 'joint' and model.axes == JOINT_NAMES and model.units == 'rad'
    assert model.certified and model.certificate.proof == 'filter', model.certificate_statement()
    return {'path': output, 'model': model, 'log': run.stdout}


class Controller:
    """The test's ros2_control: publishes joint states, records the generator's commands."""

    def __init__(self, ros: Any, output: str) -> None:
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Bool, Float64MultiArray
        from std_srvs.srv import Trigger
        from trajectory_msgs.msg import JointTrajectory

        self.ros = ros
        self.node = ros.create_node('joint_controller_test')
        self.state_pub = self.node.create_publisher(JointState, 'joint_states', 10)
        self.goal_pub = self.node.create_publisher(JointState, 'joint_goal', 10)
        topic, msg_type = (('/forward_velocity_controller/commands', Float64MultiArray)
                           if output == 'joint_velocity' else
                           ('/joint_trajectory_controller/joint_trajectory', JointTrajectory))
        self.commands: list[Any] = []
        self.command_sub = self.node.create_subscription(
            msg_type, topic, self.commands.append, 100)
        self.omega_values: list[bool] = []
        self.node.create_subscription(Bool, 'omega_exit',
                                      lambda m: self.omega_values.append(bool(m.data)), 10)
        self.reset_client = self.node.create_client(Trigger, '/stable_vf_generator/reset')
        self._state_type = JointState

    def wait_ready(self, process: subprocess.Popen[bytes], timeout: float = 30.0) -> None:
        ready = self.ros.spin_until(
            lambda: process.poll() is not None or (
                self.state_pub.get_subscription_count() > 0
                and self.command_sub.get_publisher_count() > 0
                and self.reset_client.service_is_ready()), timeout)
        assert process.poll() is None, f'generator exited with {process.returncode}'
        assert ready, 'generator did not come up'

    def joint_state(self, arm: np.ndarray, names: tuple[str, ...] = PUBLISHED_NAMES) -> Any:
        """A JointState naming ``names``; arm joint values from ``arm`` (model order)."""
        by_name = dict(zip(JOINT_NAMES, (float(a) for a in arm), strict=True))
        msg = self._state_type()
        msg.header.stamp = self.node.get_clock().now().to_msg()
        msg.name = list(names)
        msg.position = [by_name.get(name, 0.04) for name in names]
        return msg

    def stream_until(self, arm: np.ndarray, condition: Any, *, timeout: float = 15.0,
                     names: tuple[str, ...] = PUBLISHED_NAMES) -> bool:
        """Publish one joint state at about 100 Hz until ``condition()`` holds."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if condition():
                return True
            self.state_pub.publish(self.joint_state(arm, names))
            self.ros.spin_for(0.01)
        return bool(condition())

    def commands_after(self, arm: np.ndarray, count: int) -> list[Any]:
        """Stream a state; return ``count`` commands received once it took effect."""
        start = len(self.commands)
        assert self.stream_until(arm, lambda: len(self.commands) >= start + 5), 'no commands'
        mark = len(self.commands)
        assert self.stream_until(arm, lambda: len(self.commands) >= mark + count)
        return self.commands[mark:mark + count]


def expected_velocity(model: Any, q: np.ndarray) -> np.ndarray:
    v = model.velocity(q)
    speed = float(np.linalg.norm(v))
    return v * (MAX_JOINT_SPEED / speed) if speed > MAX_JOINT_SPEED else v


def inside_start(model: Any) -> np.ndarray:
    """A state between the goal and Omega's upper corner, away from the goal."""
    return model.goal + 0.5 * (model.workspace_high - model.goal)


@pytest.mark.parametrize('timer_mode', ['executor', 'thread'])
def test_joint_velocity_commands_follow_the_field_and_stop_on_omega_exit(
        ros: Any, joint_model: dict[str, Any], tmp_path: pathlib.Path, timer_mode: str) -> None:
    model = joint_model['model']
    log = tmp_path / 'generator.log'
    with generator_process(joint_model['path'], log, output='joint_velocity',
                           max_joint_speed=MAX_JOINT_SPEED,
                           timer_mode=timer_mode,
                           joints=f'[{", ".join(JOINT_NAMES)}]') as process:
        controller = Controller(ros, 'joint_velocity')
        controller.wait_ready(process)
        q = inside_start(model)
        commands = controller.commands_after(q, 3)
        for msg in commands:
            assert len(msg.data) == 7
            assert_allclose(np.array(msg.data), expected_velocity(model, q), rtol=1e-6,
                            atol=1e-9)
        assert np.linalg.norm(commands[-1].data) > 1e-3  # away from the goal: it moves
        # One joint beyond Omega: omega_exit true, then zero velocities and silence.
        outside = q.copy()
        outside[3] = model.workspace_high[3] + 0.1
        assert controller.stream_until(outside, lambda: True in controller.omega_values)
        assert controller.ros.spin_until(
            lambda: not any(controller.commands[-1].data), 5.0), controller.commands[-1].data
        count = len(controller.commands)
        controller.ros.spin_for(0.3)
        assert len(controller.commands) == count, 'commands after the Omega-exit stop'
        assert process.poll() is None
    text = log.read_text()
    assert 'left the workspace' in text
    assert f'({timer_mode} timer)' in text


def test_joint_trajectory_is_one_point_one_period_ahead_with_the_model_joints(
        ros: Any, joint_model: dict[str, Any], tmp_path: pathlib.Path) -> None:
    model = joint_model['model']
    rate = 50.0
    with generator_process(joint_model['path'], tmp_path / 'generator.log',
                           output='joint_trajectory', rate_hz=rate,
                           max_joint_speed=MAX_JOINT_SPEED) as process:
        controller = Controller(ros, 'joint_trajectory')
        controller.wait_ready(process)
        q = inside_start(model)
        (msg,) = controller.commands_after(q, 1)
        assert tuple(msg.joint_names) == JOINT_NAMES
        assert len(msg.points) == 1
        point = msg.points[0]
        assert point.time_from_start.sec == 0
        assert point.time_from_start.nanosec == round(1e9 / rate)
        positions, velocities = np.array(point.positions), np.array(point.velocities)
        # One period of a field clipped to 0.5 rad/s moves at most 10 mrad, towards the field.
        step = positions - q
        assert np.linalg.norm(step) <= MAX_JOINT_SPEED / rate + 1e-9
        assert float(step @ expected_velocity(model, q)) > 0.0
        assert_allclose(velocities, expected_velocity(model, positions), rtol=1e-6, atol=1e-9)
        # A joint state without one of the model's joints stops the generator: it holds the
        # last safe positions with zero velocities.
        names = tuple(n for n in PUBLISHED_NAMES if n != 'fr3_joint4')
        assert controller.stream_until(
            q, lambda: not any(controller.commands[-1].points[0].velocities), names=names)
        hold = controller.commands[-1].points[0]
        assert_allclose(np.array(hold.positions), q)


def test_joint_names_that_differ_from_the_model_refuse_to_start(
        joint_model: dict[str, Any], tmp_path: pathlib.Path) -> None:
    log = tmp_path / 'generator.log'
    swapped = (JOINT_NAMES[1], JOINT_NAMES[0], *JOINT_NAMES[2:])
    with generator_process(joint_model['path'], log, output='joint_velocity',
                           joints=f'[{", ".join(swapped)}]') as process:
        process.wait(timeout=30)
    assert process.returncode == 1
    assert 'does not match the model joints' in log.read_text()
    log = tmp_path / 'twist.log'
    with generator_process(joint_model['path'], log, output='twist') as process:
        process.wait(timeout=30)
    assert process.returncode == 1
    assert 'joint-space model' in log.read_text()


def test_joint_goal_shifts_the_attractor(ros: Any, joint_model: dict[str, Any],
                                         tmp_path: pathlib.Path) -> None:
    model = joint_model['model']
    with generator_process(joint_model['path'], tmp_path / 'generator.log',
                           output='joint_velocity',
                           max_joint_speed=MAX_JOINT_SPEED, goal_tolerance=0.0) as process:
        controller = Controller(ros, 'joint_velocity')
        controller.wait_ready(process)
        offset = np.full(7, 0.05)
        q = model.goal + offset  # the moved goal itself: the command is the field at x*
        goal = controller.joint_state(model.goal + offset)
        assert controller.ros.spin_until(
            lambda: controller.goal_pub.get_subscription_count() > 0, 10.0)
        controller.goal_pub.publish(goal)
        controller.ros.spin_for(0.2)
        (msg,) = controller.commands_after(q, 1)
        assert_allclose(np.array(msg.data), expected_velocity(model, model.goal), atol=1e-9)
        assert np.linalg.norm(msg.data) < 1e-6  # v(x*) = 0 of the shifted field
