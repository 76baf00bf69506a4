"""What the generator shows in RViz, by value (no DDS): Omega, goal, arrow field, state."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose
from test_generator_logic import IDENTITY, make_logic, planar_model, spatial_model

from stable_vf_ros.runtime.markers import BOX_ALPHA, STATUS_COLOURS, scene


def by_namespace(shapes: list) -> dict:
    return {shape.namespace: shape for shape in shapes}


def test_a_planar_model_shows_omega_goal_arrows_and_the_state_at_the_pose_height() -> None:
    logic, _ = make_logic(planar_model())
    shapes = by_namespace(scene(logic))
    assert shapes['state'].text == 'waiting'
    logic.on_pose('world', (0.2, -0.3, 0.7), IDENTITY)
    logic.tick()
    shapes = by_namespace(scene(logic, arrows_per_side=5))
    omega, goal, field = shapes['omega'], shapes['goal'], shapes['field']
    assert_allclose(omega.position, [0.0, 0.0, 0.7])  # the box of [-1, 1]^2 at the pose's z
    assert_allclose(omega.scale[:2], [2.0, 2.0]) and omega.scale[2] < 0.01
    assert omega.colour == (*STATUS_COLOURS['running'][:3], BOX_ALPHA)
    assert_allclose(goal.position, [0.5, 0.2, 0.7])
    assert shapes['state'].text == 'running' and shapes['state'].colour == STATUS_COLOURS['running']
    segments = field.segments
    assert segments.shape == (25, 2, 3)
    starts, ends = segments[:, 0], segments[:, 1]
    assert np.all(np.abs(starts[:, :2]) < 1.0) and np.all(segments[:, :, 2] == 0.7)
    # Every arrow points along the field at its start, lengths to one scale.
    model = planar_model()
    expected = np.array([model.velocity_at(point) for point in starts[:, :2]])
    directions = ends[:, :2] - starts[:, :2]
    ratios = np.linalg.norm(directions, axis=1) / np.linalg.norm(expected, axis=1)
    assert_allclose(directions, ratios[:, None] * expected, atol=1e-12)
    assert_allclose(ratios, ratios[0])
    assert np.max(np.linalg.norm(directions, axis=1)) == pytest.approx(0.8 * 2.0 / 5, rel=1e-12)
    logic.on_omega_exit(True)
    logic.tick()
    shapes = by_namespace(scene(logic))
    assert shapes['state'].text == 'stopped: watchdog'
    assert shapes['omega'].colour[:3] == STATUS_COLOURS['stopped'][:3]


def test_a_moved_goal_moves_the_box_and_the_arrows_follow_the_moved_field() -> None:
    logic, _ = make_logic(spatial_model())
    assert logic.on_goal('world', (0.3, 0.0, 0.3))[0]  # shifts by (0.2, 0.2, 0)
    logic.on_pose('world', (0.0, 0.1, 0.25), IDENTITY)
    shapes = by_namespace(scene(logic, arrows_per_side=3))
    assert_allclose(shapes['omega'].position, [0.2, 0.2, 0.0])
    assert_allclose(shapes['omega'].scale, [2.0, 2.0, 2.0])
    assert_allclose(shapes['goal'].position, [0.3, 0.0, 0.3])
    start, end = shapes['field'].segments[4]  # the middle arrow, at the box centre's x, y
    assert_allclose(start, [0.2, 0.2, 0.25])
    v = spatial_model().velocity_at(start - np.array([0.2, 0.2, 0.0]))
    direction = (end - start)[:2]
    assert_allclose(direction / np.linalg.norm(direction), v[:2] / np.linalg.norm(v[:2]))
