"""The simulated arm and the generator driving it, on a model trained from record_sim_demos.

    ros2 launch stable_vf_ros sim_loop.launch.py model:=/tmp/sim_model.json

Everything it starts is the table ``SIM_LOOP`` in ``stable_vf_ros/ros/launch_tables.py``
(``--show-args`` lists the arguments).
"""

from launch import LaunchDescription

from stable_vf_ros.ros.launch_actions import launch_description
from stable_vf_ros.ros.launch_tables import SIM_LOOP


def generate_launch_description() -> LaunchDescription:
    """Return the launch description of ``SIM_LOOP``."""
    return launch_description(SIM_LOOP)
