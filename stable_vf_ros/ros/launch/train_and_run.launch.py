"""Train from recordings unless the model is up to date, then run the generator on it.

    ros2 launch stable_vf_ros train_and_run.launch.py bags:="[demo_bag]" model:=/tmp/model.json

Everything it starts, and when, is the table ``TRAIN_AND_RUN`` in
``stable_vf_ros/ros/launch_tables.py`` (``--show-args`` lists the arguments).
"""

from launch import LaunchDescription

from stable_vf_ros.ros.launch_actions import launch_description
from stable_vf_ros.ros.launch_tables import TRAIN_AND_RUN


def generate_launch_description() -> LaunchDescription:
    """Return the launch description of ``TRAIN_AND_RUN``."""
    return launch_description(TRAIN_AND_RUN)
