"""Installed executables as subprocesses and a test node that watches the simulated arm.

Shared by the sim_arm node tests, the closed-loop test and the closed-loop benchmark.
"""

from __future__ import annotations

import contextlib
import json
import pathlib
import signal
import subprocess
from collections.abc import Iterator, Sequence
from typing import Any

import numpy as np
from conftest import installed_executable, ros_env

from stable_vf_ros.ros.topics import JOINT_VELOCITY_TOPIC


def ros_arguments(parameters: dict[str, object], remaps: Sequence[str] = ()) -> list[str]:
    """``--ros-args -p name:=value ... -r from:=to ...``."""
    arguments = ['--ros-args']
    for name, value in parameters.items():
        if isinstance(value, bool):
            text = str(value).lower()
        elif isinstance(value, list | tuple | np.ndarray):  # of numbers or of strings
            text = '[' + ', '.join(json.dumps(v) if isinstance(v, str) else repr(float(v))
                                   for v in value) + ']'
        else:
            text = str(value)
        arguments += ['-p', f'{name}:={text}']
    for remap in remaps:
        arguments += ['-r', remap]
    return arguments


@contextlib.contextmanager
def installed_process(name: str, log_path: pathlib.Path, parameters: dict[str, object],
                      remaps: Sequence[str] = (), params_file: pathlib.Path | None = None
                      ) -> Iterator[subprocess.Popen[bytes]]:
    """Run an installed executable; SIGINT (then kill) it on exit. Output goes to ``log_path``.

    ``params_file`` is passed before the ``-p`` overrides, as ``ros2 run`` users do.
    """
    arguments = ros_arguments(parameters, remaps)
    if params_file is not None:
        arguments[1:1] = ['--params-file', str(params_file)]
    command = [str(installed_executable(name)), *arguments]
    with log_path.open('wb') as log:
        process = subprocess.Popen(command, env=ros_env(), stdout=log, stderr=subprocess.STDOUT)
        try:
            yield process
        finally:
            if process.poll() is None:
                process.send_signal(signal.SIGINT)
                try:
                    process.wait(timeout=10.0)
                except subprocess.TimeoutExpired:
                    process.kill()
                    process.wait(timeout=5.0)


def stamp_seconds(header: Any) -> float:
    return header.stamp.sec + header.stamp.nanosec * 1e-9


class ArmWatcher:
    """A test node: records joint_states and ee_pose, publishes joint and twist commands."""

    def __init__(self, ros: Any, name: str = 'sim_arm_watcher') -> None:
        from geometry_msgs.msg import PoseStamped, TwistStamped
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64MultiArray

        self.ros = ros
        self.node = ros.create_node(name)
        self.joints: list[tuple[float, np.ndarray, np.ndarray]] = []
        self.poses: list[tuple[float, np.ndarray, np.ndarray]] = []
        self.joint_names: list[str] = []
        self.joint_sub = self.node.create_subscription(JointState, 'joint_states',
                                                       self._on_joints, 100)
        self.pose_sub = self.node.create_subscription(PoseStamped, 'ee_pose', self._on_pose, 100)
        self.joint_pub = self.node.create_publisher(
            Float64MultiArray, JOINT_VELOCITY_TOPIC, 10)
        self.twist_pub = self.node.create_publisher(TwistStamped, 'cmd_twist', 10)
        self._array, self._twist = Float64MultiArray, TwistStamped

    def _on_joints(self, msg: Any) -> None:
        self.joint_names = list(msg.name)
        self.joints.append((stamp_seconds(msg.header), np.array(msg.position),
                            np.array(msg.velocity)))

    def _on_pose(self, msg: Any) -> None:
        p, o = msg.pose.position, msg.pose.orientation
        self.frame_id = msg.header.frame_id
        self.poses.append((stamp_seconds(msg.header), np.array([p.x, p.y, p.z]),
                           np.array([o.x, o.y, o.z, o.w])))

    def wait_ready(self, process: subprocess.Popen[bytes], timeout: float = 30.0) -> None:
        ready = self.ros.spin_until(
            lambda: process.poll() is not None or (
                len(self.poses) > 10 and len(self.joints) > 10
                and self.joint_pub.get_subscription_count() > 0
                and self.twist_pub.get_subscription_count() > 0), timeout)
        assert process.poll() is None, f'sim_arm exited with {process.returncode}'
        assert ready, 'sim_arm did not come up'

    def latest_joints(self) -> np.ndarray:
        return self.joints[-1][1]

    def latest_position(self) -> np.ndarray:
        return self.poses[-1][1]

    def send_joint_velocities(self, values: Sequence[float]) -> None:
        self.joint_pub.publish(self._array(data=[float(v) for v in values]))

    def send_twist(self, linear: Sequence[float], angular: Sequence[float] = (0, 0, 0),
                   frame_id: str = 'base') -> None:
        msg = self._twist()
        msg.header.frame_id = frame_id
        msg.header.stamp = self.node.get_clock().now().to_msg()
        msg.twist.linear.x, msg.twist.linear.y, msg.twist.linear.z = (float(v) for v in linear)
        msg.twist.angular.x, msg.twist.angular.y, msg.twist.angular.z = (
            float(v) for v in angular)
        self.twist_pub.publish(msg)

    def stream(self, send: Any, duration: float, rate: float = 50.0) -> None:
        """Call ``send()`` at about ``rate`` Hz for ``duration`` s while spinning."""
        import time

        end = time.monotonic() + duration
        while time.monotonic() < end:
            send()
            self.ros.spin_for(1.0 / rate)
