"""``~/markers`` of a running generator over real DDS, checked by value."""

from __future__ import annotations

import pathlib
from typing import Any

import pytest
from generator_cell import FRAME, START, cell, train_models
from spiral_demos import SPIRAL_GOAL, SPIRAL_WORKSPACE

pytestmark = pytest.mark.ros


@pytest.fixture(scope='module')
def models(tmp_path_factory: pytest.TempPathFactory) -> dict[str, pathlib.Path]:
    return train_models(tmp_path_factory.mktemp('marker_models'))


def test_markers_show_omega_goal_field_and_state(models: dict[str, pathlib.Path]) -> None:
    from std_msgs.msg import Bool
    from visualization_msgs.msg import Marker, MarkerArray

    with cell(models, 'twist', 'executor', markers_rate_hz=20.0) as harness:
        arrays: list[Any] = []
        node = harness.controllers[1]
        node.create_subscription(MarkerArray, '/stable_vf_generator/markers', arrays.append, 10)

        def latest(text: str) -> dict[str, Any] | None:
            for array in reversed(arrays):
                markers = {m.ns: m for m in array.markers}
                if markers.get('state') is not None and markers['state'].text == text:
                    return markers
            return None
        assert harness.stream_until(lambda: latest('running') is not None)
        markers = latest('running')
        assert markers is not None
        omega, goal, field = markers['omega'], markers['goal'], markers['field']
        low, high = SPIRAL_WORKSPACE
        assert omega.type == Marker.CUBE and omega.header.frame_id == FRAME
        assert (omega.pose.position.x, omega.pose.position.y) == pytest.approx(
            tuple((low + high) / 2))
        assert (omega.scale.x, omega.scale.y) == pytest.approx(tuple(high - low))
        assert omega.color.g > omega.color.r  # running: green
        assert goal.type == Marker.SPHERE
        assert (goal.pose.position.x, goal.pose.position.y) == pytest.approx(tuple(SPIRAL_GOAL))
        assert field.type == Marker.LINE_LIST and len(field.points) == 2 * 49
        watchdog = harness.controllers[0].create_publisher(Bool, 'omega_exit', 10)
        watchdog.publish(Bool(data=True))
        assert harness.stream_until(lambda: latest('stopped: watchdog') is not None, START)
        stopped = latest('stopped: watchdog')
        assert stopped is not None and stopped['omega'].color.r > stopped['omega'].color.g
