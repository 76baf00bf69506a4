"""ROS 2 adapter of the simulated arm: ``ros2 run stable_vf_ros sim_arm``.

Node ``stable_vf_sim_arm``. The simulation and the command handling live in
:class:`~stable_vf_ros.sim.runner.ArmRunner`; this module declares the parameters, converts
messages and runs the timer.

Interface (names relative, remappable): publishes ``joint_states`` (sensor_msgs/JointState)
and ``ee_pose`` (geometry_msgs/PoseStamped in ``frame_id``) at ``rate_hz``; subscribes
``/forward_velocity_controller/commands`` (std_msgs/Float64MultiArray, 7 joint velocities in
rad/s, as ros2_control's forward velocity controller takes them) and ``cmd_twist``
(geometry_msgs/TwistStamped in ``frame_id``, mapped to joints by damped least squares). The
latest command of either kind is followed until ``command_timeout`` passes without one.
The generator's defaults connect to it with ``-r current_pose:=ee_pose`` (its ``cmd_twist``
is this node's).

With ``publish_tf`` (default true) it also publishes its links as robot_state_publisher would:
``/tf_static`` (tf2_msgs/TFMessage, transient local, once) holds ``frame_id -> link0`` (the
identity; left out when ``frame_id`` is ``link0``) and ``link7 -> ee``, ``/tf`` holds
``link0 -> link1`` .. ``link6 -> link7`` every step with the joint_states stamp. The chain
``frame_id -> ee`` is the pose on ``ee_pose``.
"""

from __future__ import annotations

import itertools
import sys
import time
from collections.abc import Sequence
from typing import Any

from geometry_msgs.msg import PoseStamped, TransformStamped, TwistStamped
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from tf2_msgs.msg import TFMessage

from stable_vf_ros.core.settings import SettingError, from_values
from stable_vf_ros.ros.parameters import ParameterError, declare_settings
from stable_vf_ros.ros.process import spin_until_interrupted
from stable_vf_ros.ros.topics import (
    JOINT_VELOCITY_TOPIC,
    TF_STATIC_TOPIC,
    TF_TOPIC,
    tf_qos,
    tf_static_qos,
)
from stable_vf_ros.sim.arm import EE_FRAME, LINK_NAMES, FloatArray
from stable_vf_ros.sim.config import SimArmConfig
from stable_vf_ros.sim.runner import ArmRunner

NODE_NAME = 'stable_vf_sim_arm'


class SimArmStartupError(RuntimeError):
    """The simulated arm cannot start (a bad parameter, named in the message)."""


class SimArmNode(Node):
    """Thin rclpy adapter around :class:`ArmRunner` (see the module docstring).

    Parameters
    ----------
    **kwargs
        Passed to :class:`rclpy.node.Node` (``context``, ``parameter_overrides``, ...).

    Raises
    ------
    SimArmStartupError
        With a message naming the parameter; the node is destroyed.
    """

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        try:
            config = from_values(SimArmConfig, declare_settings(self, SimArmConfig))
        except (ParameterError, SettingError) as error:
            self.destroy_node()
            raise SimArmStartupError(str(error)) from error
        self.config = config
        self.runner = ArmRunner(config, time.monotonic, self._log)
        self._joint_msg = JointState()
        self._joint_msg.name = list(self.runner.arm.joint_names)
        self._pose_msg = PoseStamped()
        self._pose_msg.header.frame_id = config.frame_id
        self._joint_pub = self.create_publisher(JointState, 'joint_states', 10)
        self._pose_pub = self.create_publisher(PoseStamped, 'ee_pose', 10)
        self._tf_msg = TFMessage(transforms=[_transform(parent, child) for parent, child
                                             in itertools.pairwise(LINK_NAMES)])
        if config.publish_tf:
            self._tf_pub = self.create_publisher(TFMessage, TF_TOPIC, tf_qos())
            self._tf_static_pub = self.create_publisher(TFMessage, TF_STATIC_TOPIC,
                                                        tf_static_qos())
            self._publish_fixed_links()
        self.create_subscription(Float64MultiArray, JOINT_VELOCITY_TOPIC, self._on_joints, 10)
        self.create_subscription(TwistStamped, 'cmd_twist', self._on_twist, 10)
        self.create_timer(1.0 / config.rate_hz, self._tick)
        position, _ = self.runner.arm.ee_pose()
        self.get_logger().info(
            f'simulated 7-joint arm (MuJoCo): joint_states and ee_pose at {config.rate_hz:g} Hz, '
            f'end effector at {position.round(4).tolist()} in {config.frame_id!r}; commands on '
            f'{JOINT_VELOCITY_TOPIC} and cmd_twist, stop after {config.command_timeout:g} s '
            'without one' + (f'; links on {TF_TOPIC} and {TF_STATIC_TOPIC} ({config.frame_id} '
                             f'-> {LINK_NAMES[0]} .. {LINK_NAMES[-1]} -> {EE_FRAME})'
                             if config.publish_tf else ''))

    def _log(self, level: str, message: str) -> None:
        if level == 'warn':  # the runner rate-limits refusals per kind
            self.get_logger().warning(message)
        else:
            self.get_logger().info(message)

    def _on_joints(self, msg: Float64MultiArray) -> None:
        self.runner.on_joint_velocities(list(msg.data))

    def _on_twist(self, msg: TwistStamped) -> None:
        linear, angular = msg.twist.linear, msg.twist.angular
        self.runner.on_twist(msg.header.frame_id, (linear.x, linear.y, linear.z),
                             (angular.x, angular.y, angular.z))

    def _tick(self) -> None:
        self.runner.advance()
        q, qd, position, orientation = self.runner.state()
        stamp = self.get_clock().now().to_msg()
        joints = self._joint_msg
        joints.header.stamp = stamp
        joints.position = q.tolist()
        joints.velocity = qd.tolist()
        self._joint_pub.publish(joints)
        pose = self._pose_msg
        pose.header.stamp = stamp
        p, o = pose.pose.position, pose.pose.orientation
        p.x, p.y, p.z = float(position[0]), float(position[1]), float(position[2])
        o.x, o.y, o.z, o.w = (float(orientation[0]), float(orientation[1]),
                              float(orientation[2]), float(orientation[3]))
        self._pose_pub.publish(pose)
        if self.config.publish_tf:
            translations, rotations = self.runner.arm.joint_links()
            for transform, t, q in zip(self._tf_msg.transforms, translations, rotations,
                                       strict=True):
                transform.header.stamp = stamp
                _fill(transform, t, q)
            self._tf_pub.publish(self._tf_msg)

    def _publish_fixed_links(self) -> None:
        """Publish the fixed links on /tf_static once (latched)."""
        stamp = self.get_clock().now().to_msg()
        fixed = [_transform(LINK_NAMES[-1], EE_FRAME)]
        _fill(fixed[0], *self.runner.arm.ee_link())
        if self.config.frame_id != LINK_NAMES[0]:
            base = _transform(self.config.frame_id, LINK_NAMES[0])
            base.transform.rotation.w = 1.0
            fixed.insert(0, base)
        for transform in fixed:
            transform.header.stamp = stamp
        self._tf_static_pub.publish(TFMessage(transforms=fixed))


def _transform(parent: str, child: str) -> TransformStamped:
    transform = TransformStamped()
    transform.header.frame_id = parent
    transform.child_frame_id = child
    return transform


def _fill(transform: TransformStamped, translation: FloatArray, rotation: FloatArray) -> None:
    """Set a TransformStamped's translation (3,) and quaternion x, y, z, w (4,)."""
    t, q = transform.transform.translation, transform.transform.rotation
    t.x, t.y, t.z = float(translation[0]), float(translation[1]), float(translation[2])
    q.x, q.y, q.z, q.w = float(rotation[0]), float(rotation[1]), float(rotation[2]), float(
        rotation[3])


def main(args: Sequence[str] | None = None) -> int:
    """Run the simulated arm until interrupted; return 0, or 1 when it could not start."""
    return spin_until_interrupted(NODE_NAME, SimArmNode, SimArmStartupError, args)


if __name__ == '__main__':
    sys.exit(main())
