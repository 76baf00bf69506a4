"""The interface packages' types cross real DDS between two rclpy nodes.

Execute (stable_vf_ros_interfaces): goal, feedback, result and cancel through a real
ActionServer/ActionClient pair; TFMessage (tf2_msgs) on /tf and, latched, on /tf_static with
the QoS tf2 uses.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterator
from typing import Any

import pytest

pytestmark = pytest.mark.ros

TIMEOUT = 30.0  # s; generous for a loaded 2-core machine


class ConvergingExecuteServer:
    """Execute server whose distance to the goal halves each tick (rclpy timer, 50 Hz).

    The initial distance is the norm of the goal's position (when ``use_goal``) and its
    ``joint_goal`` together, so the client sees what crossed the wire in the goal's fields.
    The execute callback is a coroutine: it awaits the next tick, so the one executor thread
    also serves the cancel requests in between.
    """

    def __init__(self, node: Any, tolerance: float) -> None:
        from rclpy.action import ActionServer, CancelResponse

        from stable_vf_ros_interfaces.action import Execute

        self.node = node
        self.tolerance = tolerance
        self._waiting: list[Any] = []
        node.create_timer(0.02, self._tick)
        self.server = ActionServer(node, Execute, 'execute', execute_callback=self._execute,
                                   cancel_callback=lambda _request: CancelResponse.ACCEPT)

    def _tick(self) -> None:
        waiting, self._waiting = self._waiting, []
        for future in waiting:
            future.set_result(None)

    async def _next_tick(self) -> None:
        from rclpy.task import Future

        future = Future()
        self._waiting.append(future)
        await future

    async def _execute(self, goal_handle: Any) -> Any:
        from stable_vf_ros_interfaces.action import Execute

        goal = goal_handle.request
        position = goal.goal.pose.position
        offsets = [position.x, position.y, position.z] if goal.use_goal else []
        distance = math.hypot(*offsets, *goal.joint_goal)
        while True:
            if goal_handle.is_cancel_requested:
                goal_handle.canceled()
                return Execute.Result(reached=False, stop_reason='canceled',
                                      message='cancel requested', final_distance=distance)
            if distance <= self.tolerance:
                goal_handle.succeed()
                return Execute.Result(
                    reached=True, stop_reason='',
                    message=f'skill {goal.skill!r} in frame {goal.goal.header.frame_id!r}',
                    final_distance=distance)
            goal_handle.publish_feedback(Execute.Feedback(
                stamp=self.node.get_clock().now().to_msg(), lyapunov_value=distance**2,
                distance_to_goal=distance, state='running'))
            await self._next_tick()
            distance /= 2.0


@pytest.fixture
def execute_pair(ros: Any) -> Iterator[tuple[Any, Any]]:
    """(server, client): an Execute server node and a client node, connected."""
    from rclpy.action import ActionClient

    from stable_vf_ros_interfaces.action import Execute

    server = ConvergingExecuteServer(ros.create_node('execute_test_server'), tolerance=1e-3)
    client = ActionClient(ros.create_node('execute_test_client'), Execute, 'execute')
    try:
        assert ros.spin_until(client.server_is_ready, TIMEOUT), 'Execute server not discovered'
        yield server, client
    finally:
        client.destroy()
        server.server.destroy()


def _send(ros: Any, client: Any, goal: Any, feedback: list[Any]) -> Any:
    future = client.send_goal_async(goal, feedback_callback=lambda f: feedback.append(f.feedback))
    assert ros.spin_until(future.done, TIMEOUT), 'no answer to the Execute goal'
    goal_handle = future.result()
    assert goal_handle.accepted
    return goal_handle


def _stamp_seconds(stamp: Any) -> float:
    return stamp.sec + 1e-9 * stamp.nanosec


def test_execute_goal_feedback_and_result_cross_dds(ros: Any, execute_pair: Any) -> None:
    from action_msgs.msg import GoalStatus
    from geometry_msgs.msg import PoseStamped

    from stable_vf_ros_interfaces.action import Execute

    _, client = execute_pair
    pose = PoseStamped()
    pose.header.frame_id = 'base_link'
    pose.pose.position.x, pose.pose.position.y, pose.pose.position.z = 0.3, -0.4, 1.2
    goal = Execute.Goal(skill='reach', use_goal=True, goal=pose, joint_goal=[0.5, -1.5, 2.0])
    feedback: list[Any] = []
    goal_handle = _send(ros, client, goal, feedback)
    result_future = goal_handle.get_result_async()
    assert ros.spin_until(result_future.done, TIMEOUT), 'no Execute result'

    answer = result_future.result()
    assert answer.status == GoalStatus.STATUS_SUCCEEDED
    result = answer.result
    assert result.reached
    assert result.stop_reason == ''
    assert result.message == "skill 'reach' in frame 'base_link'"
    assert 0.0 < result.final_distance <= 1e-3
    # Each feedback is initial / 2**k, the initial distance computed by the server from every
    # goal field (k need not start at 0 nor step by 1: feedback is keep-last, depth 10).
    assert feedback, 'no Execute feedback before the result'
    initial = math.sqrt(0.3**2 + 0.4**2 + 1.2**2 + 0.5**2 + 1.5**2 + 2.0**2)
    halvings = [math.log2(initial / f.distance_to_goal) for f in feedback]
    assert halvings == pytest.approx([round(k) for k in halvings], abs=1e-9)
    assert all(earlier < later for earlier, later in itertools.pairwise(halvings))
    stamps = [_stamp_seconds(f.stamp) for f in feedback]
    assert all(earlier < later for earlier, later in itertools.pairwise(stamps))
    assert all(f.lyapunov_value == pytest.approx(f.distance_to_goal**2) for f in feedback)
    assert {f.state for f in feedback} == {'running'}


def test_execute_cancel_stops_the_goal_with_a_reason(ros: Any, execute_pair: Any) -> None:
    from action_msgs.msg import GoalStatus

    from stable_vf_ros_interfaces.action import Execute

    server, client = execute_pair
    server.tolerance = -1.0  # never reached: only the cancel ends this goal
    feedback: list[Any] = []
    goal_handle = _send(ros, client, Execute.Goal(joint_goal=[1.0, 1.0]), feedback)
    result_future = goal_handle.get_result_async()
    assert ros.spin_until(lambda: len(feedback) >= 2, TIMEOUT), 'no Execute feedback'
    assert feedback[0].distance_to_goal == pytest.approx(math.sqrt(2.0))

    cancel_future = goal_handle.cancel_goal_async()
    assert ros.spin_until(cancel_future.done, TIMEOUT), 'no answer to the cancel request'
    canceling = cancel_future.result().goals_canceling
    assert [bytes(g.goal_id.uuid) for g in canceling] == [bytes(goal_handle.goal_id.uuid)]
    assert ros.spin_until(result_future.done, TIMEOUT), 'no result after the cancel'
    answer = result_future.result()
    assert answer.status == GoalStatus.STATUS_CANCELED
    assert not answer.result.reached
    assert answer.result.stop_reason == 'canceled'
    # the server halved on after the last feedback the client saw, never the other way
    assert answer.result.final_distance <= feedback[-1].distance_to_goal


def _chain(stamp: Any) -> Any:
    """TFMessage base_link -> link_1 -> tool0, stamped ``stamp``."""
    from geometry_msgs.msg import TransformStamped
    from tf2_msgs.msg import TFMessage

    transforms = []
    for parent, child, z, half_angle in (('base_link', 'link_1', 0.3, 0.25),
                                         ('link_1', 'tool0', 0.5, -0.1)):
        transform = TransformStamped()
        transform.header.stamp = stamp
        transform.header.frame_id = parent
        transform.child_frame_id = child
        transform.transform.translation.z = z
        transform.transform.rotation.z = math.sin(half_angle)
        transform.transform.rotation.w = math.cos(half_angle)
        transforms.append(transform)
    return TFMessage(transforms=transforms)


def _assert_is_chain(message: Any, stamp: Any) -> None:
    assert [(t.header.frame_id, t.child_frame_id) for t in message.transforms] == [
        ('base_link', 'link_1'), ('link_1', 'tool0')]
    assert [t.transform.translation.z for t in message.transforms] == [0.3, 0.5]
    assert [t.transform.rotation.w for t in message.transforms] == [math.cos(0.25),
                                                                    math.cos(-0.1)]
    assert all(t.header.stamp == stamp for t in message.transforms)


def test_tf_message_crosses_dds_on_tf(ros: Any) -> None:
    from rclpy.qos import QoSProfile
    from tf2_msgs.msg import TFMessage

    qos = QoSProfile(depth=100)  # tf2's TransformListener profile for /tf
    publisher_node = ros.create_node('tf_test_publisher')
    publisher = publisher_node.create_publisher(TFMessage, '/tf', qos)
    received: list[Any] = []
    ros.create_node('tf_test_listener').create_subscription(TFMessage, '/tf', received.append,
                                                            qos)
    assert ros.spin_until(lambda: publisher.get_subscription_count() > 0, TIMEOUT)
    stamp = publisher_node.get_clock().now().to_msg()

    def published_until_received() -> bool:
        # volatile: a message sent before the reader's side of discovery is done is lost
        if received:
            return True
        publisher.publish(_chain(stamp))
        return False

    assert ros.spin_until(published_until_received, TIMEOUT), 'no TFMessage on /tf'
    _assert_is_chain(received[0], stamp)


def test_tf_static_reaches_a_subscriber_that_comes_later(ros: Any) -> None:
    from rclpy.qos import DurabilityPolicy, QoSProfile
    from tf2_msgs.msg import TFMessage

    # tf2's StaticTransformBroadcaster / listener profile for /tf_static
    qos = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    publisher_node = ros.create_node('tf_static_test_broadcaster')
    stamp = publisher_node.get_clock().now().to_msg()
    publisher_node.create_publisher(TFMessage, '/tf_static', qos).publish(_chain(stamp))
    received: list[Any] = []
    ros.create_node('tf_static_test_listener').create_subscription(
        TFMessage, '/tf_static', received.append, qos)
    assert ros.spin_until(lambda: bool(received), TIMEOUT), 'latched /tf_static not delivered'
    assert len(received) == 1
    _assert_is_chain(received[0], stamp)
