"""A simulated 7-joint arm for closed-loop examples and tests, without ROS.

A MuJoCo model with Franka Panda kinematics and velocity actuators (:mod:`.arm`), the settings
of its ROS node (:mod:`.config`) and scripted demonstrations (:mod:`.demonstrations`). Imports
only :mod:`stable_vf_ros.core`; :mod:`stable_vf_ros.ros.sim_arm_node` is its ROS adapter.
MuJoCo itself is imported when an arm is made, not here.
"""

from stable_vf_ros.sim.arm import JOINT_NAMES, SimulatedArm, damped_least_squares
from stable_vf_ros.sim.errors import SimError

__all__ = ['JOINT_NAMES', 'SimError', 'SimulatedArm', 'damped_least_squares']
