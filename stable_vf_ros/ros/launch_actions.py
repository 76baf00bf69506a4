"""A launch table (:mod:`stable_vf_ros.ros.launch_tables`) as ``launch``/``launch_ros`` actions.

Imported only by the shipped ``*.launch.py`` files (``launch`` comes with a ROS install; there
are no wheels of it, so the tests run the tables without it: ``test/launch_runner.py``). Every
decision is the table's: this module declares the arguments, calls
:func:`~stable_vf_ros.ros.launch_tables.plan` at launch time and makes one ``Node`` per step,
started at once or when the step it waits for exited with 0 (another exit code ends the launch).
"""

from __future__ import annotations

from typing import Any

from launch import LaunchContext, LaunchDescription
from launch.actions import (
    DeclareLaunchArgument,
    EmitEvent,
    LogInfo,
    OpaqueFunction,
    RegisterEventHandler,
)
from launch.event_handlers import OnProcessExit
from launch.events import Shutdown
from launch.events.process import ProcessExited
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.substitutions import FindPackageShare

from stable_vf_ros.ros.launch_tables import PACKAGE, Argument, LaunchTable, PackageFile, Step, plan


def _declare(argument: Argument) -> DeclareLaunchArgument:
    options: dict[str, Any] = {}
    if isinstance(argument.default, PackageFile):
        options['default_value'] = PathJoinSubstitution(
            [FindPackageShare(PACKAGE), *argument.default.path.split('/')])
    elif argument.default is not None:
        options['default_value'] = argument.default
    if argument.choices:
        options['choices'] = list(argument.choices)
    return DeclareLaunchArgument(argument.name, description=argument.description, **options)


def _node(step: Step) -> Node:
    return Node(package=PACKAGE, executable=step.executable, name=step.node, output='screen',
                parameters=[step.params_file, dict(step.parameters)],
                remappings=list(step.remaps))


def _start_after(step: Step, node: Node) -> Any:
    def on_exit(event: ProcessExited, context: LaunchContext) -> list[Any]:
        if event.returncode == 0:
            return [node]
        return [LogInfo(msg=f'{step.after} exited with {event.returncode}: not starting '
                            f'{step.node}'),
                EmitEvent(event=Shutdown(reason=f'{step.after} failed'))]
    return on_exit


def _actions(context: LaunchContext, table: LaunchTable) -> list[Any]:
    values = {argument.name: LaunchConfiguration(argument.name).perform(context)
              for argument in table.arguments}
    steps = plan(table, values)
    nodes = {step.node: _node(step) for step in steps}
    handlers = [RegisterEventHandler(OnProcessExit(target_action=nodes[step.after],
                                                   on_exit=_start_after(step, nodes[step.node])))
                for step in steps if step.after is not None]
    return [*handlers, *(nodes[step.node] for step in steps if step.after is None)]


def launch_description(table: LaunchTable) -> LaunchDescription:
    """Return the launch description of a table: its arguments, then its steps at launch time."""
    return LaunchDescription([*(_declare(argument) for argument in table.arguments),
                              OpaqueFunction(function=_actions, args=[table])])
