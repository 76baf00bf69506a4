"""Train a model from recordings, then run the generator on it (``ros2 launch``).

    ros2 launch stable_vf_ros train_and_run.launch.py bags:="[demo_bag]" model:=/tmp/model.json

The trainer runs once with ``config/trainer.yaml`` (or ``trainer_params``) and the ``bags`` and
``model`` given here; only when it exits with 0 (model written and certified) does the
generator start on that model with ``config/generator.yaml`` (or ``generator_params``). Remap
the pose input with ``pose_topic``. Set ``train:=false`` to run the generator on an existing
model.
"""

from __future__ import annotations

from launch import LaunchContext, LaunchDescription
from launch.actions import (
    DeclareLaunchArgument,
    EmitEvent,
    LogInfo,
    OpaqueFunction,
    RegisterEventHandler,
)
from launch.conditions import IfCondition, UnlessCondition
from launch.event_handlers import OnProcessExit
from launch.events import Shutdown
from launch.events.process import ProcessExited
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.substitutions import FindPackageShare

PACKAGE = 'stable_vf_ros'


def _generator(**kwargs: object) -> Node:
    return Node(
        package=PACKAGE, executable='generator', name='stable_vf_generator', output='screen',
        parameters=[LaunchConfiguration('generator_params'),
                    {'model_path': LaunchConfiguration('model')}],
        remappings=[('current_pose', LaunchConfiguration('pose_topic'))], **kwargs)


def _after_training(event: ProcessExited, context: LaunchContext) -> list[object]:
    if event.returncode != 0:
        return [LogInfo(msg=f'trainer exited with {event.returncode}: not starting the '
                            'generator'), EmitEvent(event=Shutdown(reason='training failed'))]
    return [_generator()]


def _nodes(context: LaunchContext) -> list[object]:
    trainer = Node(
        package=PACKAGE, executable='trainer', name='stable_vf_trainer', output='screen',
        parameters=[LaunchConfiguration('trainer_params'),
                    {'bags': LaunchConfiguration('bags'), 'output': LaunchConfiguration('model'),
                     'overwrite': LaunchConfiguration('overwrite')}],
        condition=IfCondition(LaunchConfiguration('train')))
    return [
        trainer,
        RegisterEventHandler(OnProcessExit(target_action=trainer, on_exit=_after_training)),
        _generator(condition=UnlessCondition(LaunchConfiguration('train'))),
    ]


def generate_launch_description() -> LaunchDescription:
    """Return the launch description (arguments, trainer, then generator)."""
    config_dir = PathJoinSubstitution([FindPackageShare(PACKAGE), 'config'])
    return LaunchDescription([
        DeclareLaunchArgument('bags', default_value='[]',
                              description='Recordings to learn from (YAML list).'),
        DeclareLaunchArgument('model', description='Model file to write and run.'),
        DeclareLaunchArgument('train', default_value='true',
                              description='Train first (false: run an existing model).'),
        DeclareLaunchArgument('overwrite', default_value='false',
                              description='Let the trainer replace an existing model.'),
        DeclareLaunchArgument('pose_topic', default_value='current_pose',
                              description='Topic of the current end-effector pose.'),
        DeclareLaunchArgument('trainer_params',
                              default_value=PathJoinSubstitution([config_dir, 'trainer.yaml']),
                              description='Trainer parameters file.'),
        DeclareLaunchArgument('generator_params',
                              default_value=PathJoinSubstitution([config_dir,
                                                                  'generator.yaml']),
                              description='Generator parameters file.'),
        OpaqueFunction(function=_nodes),
    ])
