"""Fault injection into a running generator over real DDS: every failure ends in the stop command.

The generator runs in this process (so that a stage can be made to fail) in a ROS context of
its own; two subscriber nodes in another context play the controllers. For each output and
timer mode, each stage of the command path is made to raise, then to return NaN, in turn:
the last command both subscribers received must be the stop command, the generator must stay
up in the latched stop, refuse ``~/reset`` while the failure would come back (the dry tick),
and run again once it is gone. Finally the stop command itself is made to fail: the node then
ends its context and reports the fault (``main`` returns non-zero on it).
"""

from __future__ import annotations

import contextlib
import math
import pathlib
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np
import pytest
from conftest import wait_for
from spiral_demos import SPIRAL_GOAL, SPIRAL_WORKSPACE, spiral_demonstrations

import stable_vf_ros
from stable_vf_ros.runtime import command_law
from stable_vf_ros.runtime.supervisor import GeneratorState, StopReason

pytestmark = pytest.mark.ros

FRAME = 'world'
JOINTS = ('j1', 'j2')
START = (0.0, 0.8)
#: Stages of the command path, and the outputs whose path goes through them.
STAGES = ('state read', 'field', 'filter', 'integration', 'limits', 'message build', 'publish')
INTEGRATING = ('pose', 'joint_trajectory')


@pytest.fixture(scope='module')
def models(tmp_path_factory: pytest.TempPathFactory) -> dict[str, pathlib.Path]:
    """A task-space and a joint-space spiral model, both proven by the run-time filter."""
    x, v = spiral_demonstrations()
    workspace = stable_vf_ros.Workspace(*SPIRAL_WORKSPACE)
    directory = tmp_path_factory.mktemp('fault_models')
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

    def __init__(self, model_path: pathlib.Path, output: str, timer_mode: str) -> None:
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
        self.node = GeneratorNode(context=self.contexts[0], parameter_overrides=[
            Parameter('model_path', value=str(model_path)), Parameter('output', value=output),
            Parameter('timer_mode', value=timer_mode), Parameter('pose_timeout', value=1.0),
            Parameter('path_rate_hz', value=0.0)])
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
            Trigger, '/stable_vf_generator/reset')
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
        return np.allclose((p.x, p.y), self.node.logic.tracked.safe_position[:2], atol=0.0)

    def running(self) -> bool:
        return (self.node.logic.state is GeneratorState.RUNNING
                and all(received and not self.is_stop(received[-1])
                        for received in self.received))

    def stopped_last(self) -> bool:
        return (self.node.logic.state is GeneratorState.STOPPED
                and all(received and self.is_stop(received[-1]) for received in self.received))


@contextlib.contextmanager
def cell(models: dict[str, pathlib.Path], output: str, timer_mode: str) -> Iterator[Cell]:
    space = 'joint' if output.startswith('joint') else 'task'
    harness = Cell(models[space], output, timer_mode)
    try:
        assert harness.stream_until(harness.running), 'the generator never commanded'
        yield harness
    finally:
        harness.close()


@contextlib.contextmanager
def failing(stage: str, mode: str, node: Any, monkeypatch: pytest.MonkeyPatch,
            ) -> Iterator[None]:
    """Make ``stage`` raise (``mode`` 'raise') or give NaN ('nan') until the block ends."""
    def broken(*_: Any, **__: Any) -> Any:
        raise RuntimeError(f'injected fault in {stage}')

    model = node.logic.model
    with monkeypatch.context() as patch:
        if stage == 'state read':
            if mode == 'raise':
                patch.setattr(node, '_feed_state', broken)
            else:  # a NaN state: the state message itself carries it (see the test)
                pass
        elif stage == 'field':
            if mode == 'raise':
                patch.setattr(model, 'velocity_at', broken)
            else:
                patch.setattr(model, '_a_half', np.full_like(model._a_half, math.nan))
        elif stage == 'filter':
            fused = model._fused
            patch.setattr(model, '_fused', broken if mode == 'raise'
                          else lambda point: fused(point) * math.nan)
        elif stage == 'integration':
            real_step = command_law.step
            patch.setattr(command_law, 'step', broken if mode == 'raise'
                          else lambda *a, **k: real_step(*a, **k) + math.inf)
        elif stage == 'limits':
            patch.setattr(command_law, 'limit_factor', broken if mode == 'raise'
                          else lambda speed, limit: math.nan)
        elif stage == 'message build':
            build = node._message

            def bad_message(command: Any) -> Any:
                if command.is_stop:
                    return build(command)
                if mode == 'raise':
                    broken()
                for values in (command.linear, command.position, command.joint_velocities):
                    values[:] = math.inf
                return build(command)
            patch.setattr(node, '_message', bad_message)
        elif stage == 'publish':
            publish = node._cmd_pub.publish

            def bad_publish(message: Any) -> None:
                if node.logic.state is GeneratorState.RUNNING:
                    broken()
                publish(message)
            patch.setattr(node._cmd_pub, 'publish', bad_publish)
        yield


def applicable(output: str, stage: str, mode: str) -> bool:
    if stage == 'integration':
        return output in INTEGRATING
    return not (stage == 'publish' and mode == 'nan')  # publish returns nothing to corrupt


@pytest.mark.parametrize('timer_mode', ['executor', 'thread'])
@pytest.mark.parametrize('output', ['twist', 'pose', 'joint_velocity', 'joint_trajectory'])
def test_every_failing_stage_ends_in_the_stop_command_and_reset_waits_for_a_good_tick(
        models: dict[str, pathlib.Path], monkeypatch: pytest.MonkeyPatch, output: str,
        timer_mode: str) -> None:
    with cell(models, output, timer_mode) as harness:
        node = harness.node
        checked = []
        for stage in STAGES:
            for mode in ('raise', 'nan'):
                if not applicable(output, stage, mode):
                    continue
                nan_state = stage == 'state read' and mode == 'nan'
                position = (math.nan, START[1]) if nan_state else START
                with failing(stage, mode, node, monkeypatch):
                    assert harness.stream_until(harness.stopped_last, position), (
                        stage, mode, node.logic.stop_reason, [r[-1:] for r in harness.received])
                    reason = node.logic.stop_reason
                    expected = ({StopReason.INVALID_POSE} if nan_state else
                                {StopReason.FAULT, StopReason.INVALID_COMMAND})
                    assert reason in expected, (stage, mode, reason, node.logic.stop_detail)
                    if mode == 'raise':  # the reason names what raised, and where
                        assert reason is StopReason.FAULT and \
                            f'injected fault in {stage}' in node.logic.stop_detail, (
                                stage, node.logic.stop_detail)
                    # Silence after the stop: more states, and still the stop is the last word.
                    counts = [len(r) for r in harness.received]
                    harness.stream_until(lambda: False, position, timeout=0.2)
                    assert [len(r) for r in harness.received] == counts, (stage, mode)
                    assert node.logic.state is GeneratorState.STOPPED and not node.fault
                    if stage not in ('state read', 'publish'):
                        # The dry tick meets the same failure: the reset is refused.
                        answer = harness.reset()
                        assert not answer.success and 'reset refused' in answer.message, (
                            stage, mode, answer.message)
                # The failure is gone: a reset runs again.
                assert harness.stream_until(lambda: harness.reset().success), (stage, mode)
                assert harness.stream_until(harness.running), (stage, mode)
                checked.append((stage, mode))
        assert len(checked) == (13 if output in INTEGRATING else 11)


@pytest.mark.parametrize('timer_mode', ['executor', 'thread'])
def test_a_stop_command_that_cannot_be_sent_ends_the_node_with_the_fault(
        models: dict[str, pathlib.Path], monkeypatch: pytest.MonkeyPatch,
        timer_mode: str) -> None:
    with cell(models, 'twist', timer_mode) as harness:
        node = harness.node

        def broken(message: Any) -> None:
            raise RuntimeError('injected: the publisher is gone')
        monkeypatch.setattr(node._cmd_pub, 'publish', broken)
        assert harness.stream_until(lambda: bool(node.fault)), 'the fault was not reported'
        assert 'the stop command failed' in node.fault and 'injected' in node.fault
        assert wait_for(lambda: not harness.contexts[0].ok(), 5.0, spin=harness.spin)
