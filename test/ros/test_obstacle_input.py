"""The ``obstacles`` MarkerArray adapter with real visualization_msgs messages (no DDS needed)."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest
from builtin_interfaces.msg import Duration, Time
from visualization_msgs.msg import Marker, MarkerArray

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / 'runtime'))
from test_generator_logic import FakeClock, spatial_model

from stable_vf_ros.ros.obstacle_input import ObstacleInput, marker_obstacle
from stable_vf_ros.runtime.obstacles import ObstacleAvoidance, ObstacleError


def marker(marker_id: int, kind: int = Marker.CUBE, *, ns: str = 'cell',
           position=(0.2, 0.1, 0.0), scale=(0.2, 0.1, 0.3), frame: str = 'world',
           stamp: float = 0.0, lifetime: float = 0.0, action: int = Marker.ADD,
           orientation=(0.0, 0.0, 0.0, 1.0)) -> Marker:
    message = Marker()
    message.header.frame_id = frame
    message.header.stamp = Time(sec=int(stamp), nanosec=round((stamp % 1.0) * 1e9))
    message.ns, message.id, message.type, message.action = ns, marker_id, kind, action
    message.pose.position.x, message.pose.position.y, message.pose.position.z = position
    (message.pose.orientation.x, message.pose.orientation.y, message.pose.orientation.z,
     message.pose.orientation.w) = orientation
    message.scale.x, message.scale.y, message.scale.z = scale
    message.lifetime = Duration(sec=int(lifetime), nanosec=round((lifetime % 1.0) * 1e9))
    return message


def array(*markers: Marker) -> MarkerArray:
    return MarkerArray(markers=list(markers))


@pytest.fixture
def adapter() -> tuple[ObstacleInput, FakeClock]:
    clock = FakeClock()
    return ObstacleInput(ObstacleAvoidance(spatial_model(), clock=clock), margin=0.01), clock


def test_markers_become_obstacles_with_their_shape_pose_and_size() -> None:
    half_turn = (0.0, 0.0, math.sin(math.pi / 8), math.cos(math.pi / 8))
    box = marker_obstacle(marker(1, Marker.CUBE, orientation=half_turn), 'world', 0.02)
    assert (box.name, box.shape, box.center) == ('cell/1', 'box', (0.2, 0.1, 0.0))
    assert box.half_extents == pytest.approx((0.1, 0.05, 0.15))
    assert box.orientation == pytest.approx(half_turn) and box.margin == 0.02
    ball = marker_obstacle(marker(2, Marker.SPHERE, scale=(0.2, 0.3, 0.2)), 'world')
    assert ball.shape == 'sphere' and ball.half_extents == pytest.approx((0.15,) * 3)
    can = marker_obstacle(marker(3, Marker.CYLINDER, scale=(0.1, 0.2, 0.4),
                                 orientation=(0.0, 0.0, 0.0, 0.0)), 'world')
    assert can.half_extents == pytest.approx((0.1, 0.1, 0.2))
    assert can.orientation == (0.0, 0.0, 0.0, 1.0)  # zero quaternion: unrotated


def test_bad_markers_are_refused_whole_with_the_marker_named(adapter) -> None:
    inputs, _ = adapter
    warnings = inputs.take(array(
        marker(1),
        marker(2, frame='camera'),
        marker(3, position=(math.nan, 0.0, 0.0)),
        marker(4, scale=(0.2, 0.0, 0.1)),
        marker(5, Marker.ARROW),
    ))
    for name, what in (('cell/2', 'frame'), ('cell/3', 'not finite'),
                       ('cell/4', 'degenerate'), ('cell/5', 'type')):
        assert any(f"'{name}'" in line and what in line for line in warnings), warnings
    assert [o.name for o in inputs.avoidance.obstacles] == ['cell/1']
    # A refused update of a known marker leaves its previous obstacle in place.
    warnings = inputs.take(array(marker(1, position=(math.inf, 0.0, 0.0))))
    assert any('previous obstacle stays' in line for line in warnings)
    assert inputs.avoidance.obstacles[0].center == (0.2, 0.1, 0.0)


def test_delete_deleteall_and_markers_kept_across_messages(adapter) -> None:
    inputs, _ = adapter
    inputs.take(array(marker(1), marker(2, ns='other')))
    inputs.take(array(marker(3, Marker.SPHERE, position=(-0.5, 0.0, 0.0))))
    assert sorted(inputs.names) == ['cell/1', 'cell/3', 'other/2']
    inputs.take(array(marker(1, action=Marker.DELETE)))
    assert sorted(o.name for o in inputs.avoidance.obstacles) == ['cell/3', 'other/2']
    inputs.take(array(marker(0, action=Marker.DELETEALL), marker(7, Marker.CYLINDER)))
    assert [o.name for o in inputs.avoidance.obstacles] == ['cell/7']


def test_lifetime_and_velocity_from_successive_stamps(adapter) -> None:
    inputs, clock = adapter
    inputs.take(array(marker(1, stamp=50.0, lifetime=0.3), marker(2, stamp=50.0)))
    clock.advance(0.1)
    inputs.take(array(marker(2, stamp=50.1, position=(0.23, 0.1, 0.0))))
    entries = {entry.obstacle.name: entry for entry in inputs.avoidance._compiled}
    np.testing.assert_allclose(entries['cell/2'].velocity, [0.3, 0.0, 0.0], rtol=1e-6)
    assert entries['cell/1'].velocity == [0.0, 0.0, 0.0]
    clock.advance(0.25)  # cell/1 was received 0.35 s ago: its lifetime is over
    assert [o.name for o in inputs.avoidance.obstacles] == ['cell/2']
    inputs.take(array())
    assert inputs.names == ['cell/2']


def test_wrong_frame_refusal_raises_for_a_single_marker() -> None:
    with pytest.raises(ObstacleError, match=r"marker 'cell/9'.*frame 'map'"):
        marker_obstacle(marker(9, frame='map'), 'world')
