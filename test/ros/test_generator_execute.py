"""The generator's ``~/execute`` action over real DDS: reached, moved, canceled, preempted, stopped.

A kinematic robot in the test integrates the generator's twist commands with a fixed step per
published pose (0.01 s of motion each), so the path does not depend on the machine's speed; an
action client sends goals as a task script (behaviour tree, state machine) would.
"""

from __future__ import annotations

import math
import pathlib
from typing import Any

import numpy as np
import pytest
from conftest import wait_for
from generator_cell import FRAME, Cell, KinematicRobot, cell, train_models

pytestmark = pytest.mark.ros

TOLERANCE = 0.02
STEP_S = 0.01


@pytest.fixture(scope='module')
def models(tmp_path_factory: pytest.TempPathFactory) -> dict[str, pathlib.Path]:
    return train_models(tmp_path_factory.mktemp('execute_models'))


class Task(KinematicRobot):
    """The action client, on a robot that follows the commands it receives."""

    def __init__(self, harness: Cell) -> None:
        from rclpy.action import ActionClient

        from stable_vf_ros_interfaces.action import Execute

        super().__init__(harness, STEP_S)
        self.execute = Execute
        self.client = ActionClient(harness.controllers[1], Execute, f'/{harness.name}/execute')
        assert wait_for(self.client.server_is_ready, 20.0, spin=harness.spin)
        self.feedback: list[Any] = []

    def send(self, goal_position: tuple[float, float] | None = None) -> Any:
        goal = self.execute.Goal()
        if goal_position is not None:
            goal.use_goal = True
            goal.goal.header.frame_id = FRAME
            goal.goal.pose.position.x, goal.goal.pose.position.y = goal_position
        future = self.client.send_goal_async(goal, feedback_callback=self.feedback.append)
        assert wait_for(future.done, 10.0, spin=self.step)
        handle = future.result()
        assert handle.accepted
        return handle

    def result(self, handle: Any, timeout: float = 60.0) -> Any:
        future = handle.get_result_async()
        assert wait_for(future.done, timeout, spin=self.step), 'no result'
        return future.result()


def test_a_goal_is_reached_with_feedback_and_a_moved_goal_too(
        models: dict[str, pathlib.Path]) -> None:
    from action_msgs.msg import GoalStatus

    with cell(models, 'twist', 'executor', goal_tolerance=TOLERANCE) as harness:
        task = Task(harness)
        answer = task.result(task.send())
        assert answer.status == GoalStatus.STATUS_SUCCEEDED, answer.result.message
        assert answer.result.reached and answer.result.final_distance <= TOLERANCE
        distances = [f.feedback.distance_to_goal for f in task.feedback]
        values = [f.feedback.lyapunov_value for f in task.feedback]
        assert len(distances) > 5 and distances[-1] < distances[0]
        assert values[-1] < values[0] and all(math.isfinite(v) for v in values)
        assert {f.feedback.state for f in task.feedback} <= {'running', 'reached'}
        stamps = [f.feedback.stamp.sec + f.feedback.stamp.nanosec * 1e-9 for f in task.feedback]
        assert stamps == sorted(stamps)
        # A goal pose moves the attractor; the robot follows it there.
        answer = task.result(task.send((0.6, 0.5)))
        assert answer.status == GoalStatus.STATUS_SUCCEEDED, answer.result.message
        assert np.linalg.norm(task.position - (0.6, 0.5)) <= TOLERANCE + 0.01
        assert harness.node.logic.goal.tolist() == pytest.approx([0.6, 0.5])


def test_cancel_sends_the_stop_command_and_a_new_goal_preempts(
        models: dict[str, pathlib.Path]) -> None:
    from action_msgs.msg import GoalStatus

    with cell(models, 'twist', 'executor', goal_tolerance=TOLERANCE) as harness:
        task = Task(harness)
        first = task.send()
        for _ in range(20):
            task.step()
        second = task.send((0.6, 0.5))
        answer = task.result(first, timeout=10.0)
        assert answer.status == GoalStatus.STATUS_ABORTED
        assert answer.result.stop_reason == 'preempted' and not answer.result.reached
        for _ in range(20):
            task.step()
        cancel = second.cancel_goal_async()
        assert wait_for(cancel.done, 10.0, spin=task.step)
        answer = task.result(second, timeout=10.0)
        assert answer.status == GoalStatus.STATUS_CANCELED
        assert answer.result.stop_reason == 'canceled'
        assert wait_for(lambda: all(r and harness.is_stop(r[-1]) for r in harness.received),
                        5.0, spin=harness.spin)
        # A new goal after the cancel releases the stop and runs again.
        answer = task.result(task.send((0.6, 0.5)))
        assert answer.status == GoalStatus.STATUS_SUCCEEDED, answer.result.message


def test_a_stop_ends_the_goal_with_its_reason_and_bad_goals_are_refused(
        models: dict[str, pathlib.Path]) -> None:
    from action_msgs.msg import GoalStatus
    from std_msgs.msg import Bool

    with cell(models, 'twist', 'executor', goal_tolerance=TOLERANCE) as harness:
        task = Task(harness)
        handle = task.send()
        watchdog = harness.controllers[0].create_publisher(Bool, 'omega_exit', 10)
        for _ in range(10):
            task.step()
        watchdog.publish(Bool(data=True))
        answer = task.result(handle, timeout=10.0)
        assert answer.status == GoalStatus.STATUS_ABORTED
        assert answer.result.stop_reason == 'watchdog', answer.result.message
        for goal_position, reason in (((5.0, 5.0), 'outside the moved workspace'),):
            answer = task.result(task.send(goal_position), timeout=10.0)
            assert answer.status == GoalStatus.STATUS_ABORTED
            assert answer.result.stop_reason == 'refused' and reason in answer.result.message
        goal = task.execute.Goal(skill='another_skill')
        future = task.client.send_goal_async(goal)
        assert wait_for(future.done, 10.0, spin=task.step)
        answer = task.result(future.result(), timeout=10.0)
        assert answer.result.stop_reason == 'refused' and 'unknown skill' in answer.result.message
