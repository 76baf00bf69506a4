"""Obstacles on the ``obstacles`` topic (visualization_msgs/MarkerArray) of a running generator.

The generator runs in this process (its own context) on the 2-D spiral model; a kinematic robot
integrates its twist commands (a fixed 0.01 s of motion per published pose, so the path does
not depend on the machine's speed) and a controller node publishes the obstacles, as a
perception node would: a sphere on the path is gone around and the goal reached, a sphere over
the goal stops the generator at its surface (``goal_blocked``), a marker in another frame is
refused with a warning and not applied.
"""

from __future__ import annotations

import pathlib

import numpy as np
import pytest
from conftest import wait_for
from generator_cell import FRAME, START, Cell, KinematicRobot, cell, train_models
from spiral_demos import SPIRAL_GOAL

pytestmark = pytest.mark.ros

STEP_S = 0.01
RADIUS = 0.1


@pytest.fixture(scope='module')
def models(tmp_path_factory: pytest.TempPathFactory) -> dict[str, pathlib.Path]:
    return train_models(tmp_path_factory.mktemp('obstacle_models'))


class Robot(KinematicRobot):
    """A robot that follows the received twists and publishes the obstacle markers."""

    def __init__(self, harness: Cell) -> None:
        from visualization_msgs.msg import MarkerArray

        super().__init__(harness, STEP_S)
        self.markers = harness.controllers[0].create_publisher(MarkerArray, 'obstacles', 10)
        self.marker_array = MarkerArray

    def sphere(self, centre: np.ndarray, *, frame: str = FRAME, action: int | None = None
               ) -> None:
        from visualization_msgs.msg import Marker

        marker = Marker()
        marker.header.frame_id = frame
        marker.header.stamp = self.harness.controllers[0].get_clock().now().to_msg()
        marker.ns, marker.id, marker.type = 'perception', 0, Marker.SPHERE
        marker.action = Marker.ADD if action is None else action
        marker.pose.position.x, marker.pose.position.y = (float(c) for c in centre)
        marker.pose.orientation.w = 1.0
        marker.scale.x = marker.scale.y = marker.scale.z = 2 * RADIUS
        self.markers.publish(self.marker_array(markers=[marker]))


def obstacles_held(harness: Cell) -> int:
    return len(harness.node.logic.law.modifiers[0].obstacles)


def test_the_robot_goes_around_a_sphere_and_a_blocked_goal_stops_it(
        models: dict[str, pathlib.Path]) -> None:
    with cell(models, 'twist', 'executor', goal_tolerance=0.01) as harness:
        robot = Robot(harness)
        # On the straight line from the start to the goal.
        centre = (np.array(START) + SPIRAL_GOAL) / 2
        assert wait_for(lambda: obstacles_held(harness) == 1, 10.0,
                        spin=lambda: (robot.sphere(centre), robot.step()))
        assert wait_for(lambda: np.linalg.norm(robot.position - SPIRAL_GOAL) < 0.01, 60.0,
                        spin=robot.step), f'ended at {robot.position}'
        clearance = min(np.linalg.norm(p - centre) for p in robot.path)
        assert clearance >= RADIUS, f'entered the sphere: {clearance:.4f} < {RADIUS}'
        # A marker in another frame is refused whole; the one held stays.
        robot.sphere(np.array([0.9, 0.9]), frame='camera')
        for _ in range(20):
            robot.step()
        assert obstacles_held(harness) == 1
        # A sphere over the goal: the generator stops at its surface, with the reason.
        from visualization_msgs.msg import Marker

        robot.sphere(centre, action=Marker.DELETE)
        assert harness.reset().success or harness.node.logic.state.value != 'stopped'
        robot.position = np.array(START, dtype=float)
        robot.path = [robot.position.copy()]
        robot.sphere(SPIRAL_GOAL)
        assert wait_for(lambda: harness.node.logic.state.value == 'stopped', 60.0,
                        spin=robot.step), ('no stop at the blocked goal', robot.position,
                                           obstacles_held(harness),
                                           harness.node.logic.status(),
                                           np.linalg.norm(robot.position - SPIRAL_GOAL))
        assert harness.node.logic.stop_reason.value == 'goal_blocked'
        assert np.linalg.norm(robot.position - SPIRAL_GOAL) >= RADIUS
        assert wait_for(lambda: all(r and harness.is_stop(r[-1]) for r in harness.received),
                        5.0, spin=harness.spin)
        statement = harness.node.logic.certificate_statement()
        assert 'perception/0' in statement, statement
