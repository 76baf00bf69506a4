"""Topics the nodes speak (one name each): ros2_control's controller defaults and tf2's."""

from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

JOINT_VELOCITY_TOPIC = '/forward_velocity_controller/commands'
"""std_msgs/Float64MultiArray of joint velocities (forward_command_controller)."""
JOINT_TRAJECTORY_TOPIC = '/joint_trajectory_controller/joint_trajectory'
"""trajectory_msgs/JointTrajectory (joint_trajectory_controller)."""
TF_TOPIC = '/tf'
"""tf2_msgs/TFMessage of moving links (robot_state_publisher, tf2's TransformBroadcaster)."""
TF_STATIC_TOPIC = '/tf_static'
"""tf2_msgs/TFMessage of fixed links, latched (tf2's StaticTransformBroadcaster)."""


def tf_qos() -> QoSProfile:
    """Return tf2's QoS for :data:`TF_TOPIC`: reliable, volatile, depth 100."""
    return QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)


def tf_static_qos() -> QoSProfile:
    """Return tf2's QoS for :data:`TF_STATIC_TOPIC`: reliable, transient local, depth 1.

    A subscriber that comes later still gets the fixed links (each broadcaster sends all of
    its fixed links in one message).
    """
    return QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)


__all__ = ['JOINT_TRAJECTORY_TOPIC', 'JOINT_VELOCITY_TOPIC', 'TF_STATIC_TOPIC', 'TF_TOPIC',
           'tf_qos', 'tf_static_qos']
