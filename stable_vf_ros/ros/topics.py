"""ros2_control topics the nodes speak (one name each): the controllers' defaults."""

JOINT_VELOCITY_TOPIC = '/forward_velocity_controller/commands'
"""std_msgs/Float64MultiArray of joint velocities (forward_command_controller)."""
JOINT_TRAJECTORY_TOPIC = '/joint_trajectory_controller/joint_trajectory'
"""trajectory_msgs/JointTrajectory (joint_trajectory_controller)."""

__all__ = ['JOINT_TRAJECTORY_TOPIC', 'JOINT_VELOCITY_TOPIC']
