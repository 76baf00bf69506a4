"""A generator node in a ROS context of its own, and two controllers in another, spun together.

For tests that reach into a running generator (fault injection, lifecycle transitions) over
real DDS: the generator runs in this process, so a stage can be made to fail, and in its own
context, so that ending it (as a failed stop command does) leaves the controllers up.
"""

from __future__ import annotations

import contextlib
import itertools
import pathlib
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np
from conftest import wait_for
from spiral_demos import SPIRAL_GOAL, SPIRAL_WORKSPACE, spiral_demonstrations

import stable_vf_ros
from stable_vf_ros.runtime.supervisor import GeneratorState

FRAME = 'world'
JOINTS = ('j1', 'j2')
START = (0.0, 0.8)
#: A node name of its own for every generator of a test process: a service of an ended
#: generator with the same name may still be discovered, and a request sent to it is lost.
_NAMES = (f'stable_vf_generator_{k}' for k in itertools.count())


def train_models(directory: pathlib.Path) -> dict[str, pathlib.Path]:
    """A task-space and a joint-space spiral model, both proven by the run-time filter."""
    x, v = spiral_demonstrations()
    workspace = stable_vf_ros.Workspace(*SPIRAL_WORKSPACE)
    paths = {}
    for space, extra in (('task', {'frame_id': FRAME}),
                         ('joint', {'axes': JOINTS, 'units': 'rad'})):
        model = stable_vf_ros.fit(x, v, SPIRAL_GOAL, workspace=workspace, seed=0,
                                  lyapunov='quadratic', proof='filter', hidden_neurons=30,
                                  space=space, **extra)
        assert model.certified and model.safety_filter is not None
        paths[space] = directory / f'{space}.json'
        model.save(paths[space])
    return paths


class Cell:
    """The generator in its own context and two controllers in another, spun together."""

    def __init__(self, model_path: pathlib.Path, output: str, timer_mode: str,
                 **parameters: Any) -> None:
        import rclpy
        from geometry_msgs.msg import PoseStamped, TwistStamped
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.parameter import Parameter
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64MultiArray
        from std_srvs.srv import Trigger
        from trajectory_msgs.msg import JointTrajectory

        from stable_vf_ros.ros.generator_node import GeneratorNode
        from stable_vf_ros.ros.topics import JOINT_TRAJECTORY_TOPIC, JOINT_VELOCITY_TOPIC

        self.output = output
        self.joint = output in ('joint_velocity', 'joint_trajectory')
        self.contexts = [Context(), Context()]
        for context in self.contexts:
            rclpy.init(context=context)
        self.executors = [SingleThreadedExecutor(context=c) for c in self.contexts]
        #: The generator's node name: its services are /<name>/reset, ...
        self.name = next(_NAMES)
        self.node = GeneratorNode(context=self.contexts[0], cli_args=[
            '--ros-args', '-r', f'__node:={self.name}'], parameter_overrides=[
            Parameter('model_path', value=str(model_path)), Parameter('output', value=output),
            Parameter('timer_mode', value=timer_mode), Parameter('pose_timeout', value=1.0),
            Parameter('path_rate_hz', value=0.0),
            *(Parameter(name, value=value) for name, value in parameters.items())])
        self.executors[0].add_node(self.node)
        topic, kind = {'twist': ('cmd_twist', TwistStamped), 'pose': ('cmd_pose', PoseStamped),
                       'joint_velocity': (JOINT_VELOCITY_TOPIC, Float64MultiArray),
                       'joint_trajectory': (JOINT_TRAJECTORY_TOPIC, JointTrajectory)}[output]
        self.received: list[list[Any]] = [[], []]
        self.controllers = []
        for k in range(2):
            controller = rclpy.create_node(f'fault_controller_{k}', context=self.contexts[1])
            controller.create_subscription(kind, topic, self.received[k].append, 1000)
            self.executors[1].add_node(controller)
            self.controllers.append(controller)
        state_type, state_topic = ((JointState, 'joint_states') if self.joint
                                   else (PoseStamped, 'current_pose'))
        self.state_pub = self.controllers[0].create_publisher(state_type, state_topic, 10)
        self.state_type = state_type
        self.reset_client = self.controllers[0].create_client(
            Trigger, f'/{self.name}/reset')
        self.trigger = Trigger

    def close(self) -> None:
        for executor, context in zip(self.executors, self.contexts, strict=True):
            for node in list(executor.get_nodes()):
                executor.remove_node(node)
                node.destroy_node()
            executor.shutdown()
            context.try_shutdown()

    def spin(self) -> None:
        from rclpy.executors import ExternalShutdownException

        for executor, context in zip(self.executors, self.contexts, strict=True):
            # The generator ends its own context when even its stop command fails.
            with contextlib.suppress(ExternalShutdownException):
                if context.ok():
                    executor.spin_once(timeout_sec=0.002)

    def state_message(self, position: tuple[float, float]) -> Any:
        msg = self.state_type()
        msg.header.stamp = self.controllers[0].get_clock().now().to_msg()
        if self.joint:
            msg.name, msg.position = list(JOINTS), [float(p) for p in position]
        else:
            msg.header.frame_id = FRAME
            msg.pose.position.x, msg.pose.position.y = float(position[0]), float(position[1])
            msg.pose.orientation.w = 1.0
        return msg

    def stream_until(self, condition: Callable[[], bool], position: tuple[float, float] = START,
                     timeout: float = 20.0) -> bool:
        """Publish states (about 200 Hz) and spin until ``condition()`` holds."""
        def step() -> None:
            self.state_pub.publish(self.state_message(position))
            for _ in range(3):
                self.spin()
        return wait_for(condition, timeout, spin=step)

    def reset(self) -> Any:
        future = self.reset_client.call_async(self.trigger.Request())
        assert wait_for(future.done, 10.0, spin=self.spin), 'no answer from ~/reset'
        return future.result()

    def is_stop(self, message: Any) -> bool:
        """Whether a received command is the stop command of this output."""
        if self.output == 'twist':
            t = message.twist
            return (t.linear.x, t.linear.y, t.linear.z, t.angular.x, t.angular.y,
                    t.angular.z) == (0.0,) * 6
        if self.output == 'joint_velocity':
            return list(message.data) == [0.0, 0.0]
        if self.output == 'joint_trajectory':
            point = message.points[0]
            return (list(point.velocities) == [0.0, 0.0]
                    and np.allclose(point.positions, self.node.logic.tracked.safe_position))
        p = message.pose.position
        return bool(np.allclose((p.x, p.y), self.node.logic.tracked.safe_position[:2],
                                atol=0.0))

    def running(self) -> bool:
        return (self.node.logic.state is GeneratorState.RUNNING
                and all(received and not self.is_stop(received[-1])
                        for received in self.received))

    def stopped_last(self) -> bool:
        return (self.node.logic.state is GeneratorState.STOPPED
                and all(received and self.is_stop(received[-1]) for received in self.received))


@contextlib.contextmanager
def cell(models: dict[str, pathlib.Path], output: str, timer_mode: str, *, running: bool = True,
         **parameters: Any) -> Iterator[Cell]:
    """A :class:`Cell` for the output's model (closed afterwards), commanding when ``running``."""
    space = 'joint' if output.startswith('joint') else 'task'
    harness = Cell(models[space], output, timer_mode, **parameters)
    try:
        if running:
            assert harness.stream_until(harness.running), (
                'the generator never commanded', harness.node.logic.state,
                harness.node.logic.stop_detail, [len(r) for r in harness.received])
        yield harness
    finally:
        harness.close()


class KinematicRobot:
    """A robot that follows the twists a :class:`Cell` receives, a fixed step per pose.

    Each :meth:`step` integrates the latest received twist over ``step_s`` of motion (while the
    generator runs), publishes the new pose and spins: the path does not depend on the
    machine's speed.
    """

    def __init__(self, harness: Cell, step_s: float = 0.01) -> None:
        self.harness = harness
        self.step_s = step_s
        self.position = np.array(START, dtype=float)
        self.path = [self.position.copy()]

    def step(self) -> None:
        received = self.harness.received[0]
        if received and self.harness.node.logic.state is GeneratorState.RUNNING:
            twist = received[-1].twist
            self.position = self.position + self.step_s * np.array(
                [twist.linear.x, twist.linear.y])
            self.path.append(self.position.copy())
        self.harness.state_pub.publish(self.harness.state_message(tuple(self.position)))
        for _ in range(3):
            self.harness.spin()

