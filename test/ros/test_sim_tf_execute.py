"""A robot cell end to end: the sim arm drives from TF, through the lifecycle and the action.

The installed sim_arm publishes its links on /tf and /tf_static as robot_state_publisher
would; the installed generator starts unconfigured (``autostart:=false``) with
``pose_source:=tf`` and reads the end effector's pose from TF. A task script (this test) brings
it up through ``~/change_state`` and runs ``~/execute`` goals: one preempted by a newer goal
that is reached, one canceled (the arm stops), one ended by a watchdog stop, then deactivates
and shuts the generator down.
"""

from __future__ import annotations

import pathlib
from typing import Any

import numpy as np
import pytest
from sim_loop import GENERATOR_PARAMETERS, NEW_STARTS, record_and_train
from sim_processes import ArmWatcher, installed_process

pytestmark = pytest.mark.ros

TIMEOUT = 60.0
NODE = 'cell_generator'


@pytest.fixture(scope='module')
def trained(tmp_path_factory: pytest.TempPathFactory) -> tuple[pathlib.Path, Any]:
    model_path, model, log = record_and_train(tmp_path_factory.mktemp('sim_tf'), '-p',
                                              'plot:=false')
    assert model.certified and model.space == 'pose', log
    return model_path, model


class Script:
    """Lifecycle client, action client and a watcher of the arm and the commands."""

    def __init__(self, ros: Any) -> None:
        from geometry_msgs.msg import TwistStamped
        from lifecycle_msgs.srv import ChangeState
        from rclpy.action import ActionClient

        from stable_vf_ros_interfaces.action import Execute

        self.ros = ros
        self.watcher = ArmWatcher(ros, name='cell_script')
        node = self.watcher.node
        self.execute = Execute
        # A node name of its own: an ended generator's services may still be discovered.
        self.lifecycle = node.create_client(ChangeState, f'/{NODE}/change_state')
        self.change_type = ChangeState
        self.action = ActionClient(node, Execute, f'/{NODE}/execute')
        self.commands: list[Any] = []
        node.create_subscription(TwistStamped, 'cmd_twist', self.commands.append, 100)

    def transition(self, label: str) -> bool:
        from lifecycle_msgs.msg import Transition

        assert self.ros.spin_until(self.lifecycle.service_is_ready, TIMEOUT)
        request = self.change_type.Request()
        request.transition.id = getattr(Transition, f'TRANSITION_{label.upper()}')
        future = self.lifecycle.call_async(request)
        assert self.ros.spin_until(future.done, TIMEOUT), label
        return bool(future.result().success)

    def send(self, position: np.ndarray | None = None,
             orientation: np.ndarray | None = None) -> Any:
        goal = self.execute.Goal()
        if position is not None:
            goal.use_goal = True
            goal.goal.header.frame_id = 'base'
            pose = goal.goal.pose
            pose.position.x, pose.position.y, pose.position.z = (float(v) for v in position)
            assert orientation is not None
            (pose.orientation.x, pose.orientation.y, pose.orientation.z,
             pose.orientation.w) = (float(v) for v in orientation)
        assert self.ros.spin_until(self.action.server_is_ready, TIMEOUT)
        future = self.action.send_goal_async(goal)
        assert self.ros.spin_until(future.done, TIMEOUT)
        handle = future.result()
        assert handle.accepted
        return handle

    def result(self, handle: Any) -> Any:
        future = handle.get_result_async()
        assert self.ros.spin_until(future.done, TIMEOUT), 'no result'
        return future.result()

    def moved(self, start: np.ndarray, distance: float) -> bool:
        return bool(np.linalg.norm(self.watcher.latest_position() - start) > distance)


def zero(twist: Any) -> bool:
    t = twist.twist
    return (t.linear.x, t.linear.y, t.linear.z, t.angular.x, t.angular.y, t.angular.z) == \
        (0.0,) * 6


def test_the_arm_runs_from_tf_through_the_lifecycle_and_the_execute_action(
        trained: tuple[pathlib.Path, Any], ros: Any, tmp_path: pathlib.Path) -> None:
    from action_msgs.msg import GoalStatus
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Bool

    model_path, model = trained
    goal_position, goal_q = model.goal[:3], model.goal_orientation
    script = Script(ros)
    with installed_process('sim_arm', tmp_path / 'sim_arm.log',
                           {'initial_positions': NEW_STARTS[0]}) as arm:
        script.watcher.wait_ready(arm)
        parameters = {'model_path': model_path, **GENERATOR_PARAMETERS, 'autostart': False,
                      'pose_source': 'tf', 'ee_frame': 'ee', 'goal_tolerance': 0.005,
                      'tf_timeout': 0.5}  # a loaded 2-core machine delays /tf by 0.2-0.3 s
        with installed_process('generator', tmp_path / 'generator.log', parameters,
                               remaps=[f'__node:={NODE}']) as generator:
            log = tmp_path / 'generator.log'
            assert script.transition('configure'), log.read_text()[-2000:]
            assert script.transition('activate'), log.read_text()[-2000:]
            start = script.watcher.latest_position()
            # A goal, then a newer one: the first is preempted, the second reached.
            first = script.send()
            assert ros.spin_until(lambda: script.moved(start, 0.01), TIMEOUT), 'no motion'
            shifted = goal_position + np.array([0.0, 0.03, 0.0])
            second = script.send(shifted, goal_q)
            answer = script.result(first)
            assert answer.status == GoalStatus.STATUS_ABORTED
            assert answer.result.stop_reason == 'preempted'
            answer = script.result(second)
            assert answer.status == GoalStatus.STATUS_SUCCEEDED, answer.result.message
            assert answer.result.reached and answer.result.final_distance <= 0.005
            assert np.linalg.norm(script.watcher.latest_position() - shifted) < 0.01
            # Back to the model's goal, canceled on the way: the arm gets the stop command.
            here = script.watcher.latest_position()
            third = script.send(goal_position, goal_q)
            assert ros.spin_until(lambda: script.moved(here, 0.005), TIMEOUT)
            cancel = third.cancel_goal_async()
            assert ros.spin_until(cancel.done, TIMEOUT)
            answer = script.result(third)
            assert answer.status == GoalStatus.STATUS_CANCELED
            assert answer.result.stop_reason == 'canceled'
            assert ros.spin_until(lambda: bool(script.commands) and zero(script.commands[-1]),
                                  TIMEOUT)
            # A watchdog stop ends the running goal with its reason.
            here = script.watcher.latest_position()
            fourth = script.send(goal_position, goal_q)
            assert ros.spin_until(lambda: script.moved(here, 0.005), TIMEOUT)
            latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                                 durability=DurabilityPolicy.TRANSIENT_LOCAL)
            watchdog = script.watcher.node.create_publisher(Bool, 'omega_exit', latched)
            watchdog.publish(Bool(data=True))
            answer = script.result(fourth)
            assert answer.status == GoalStatus.STATUS_ABORTED
            assert answer.result.stop_reason == 'watchdog', answer.result.message
            watchdog.publish(Bool(data=False))
            assert script.transition('deactivate') and script.transition('cleanup')
            assert script.transition('unconfigured_shutdown')
            assert generator.poll() is None  # finalized, still answering until it is ended
