"""The sim arm goes around a box on its path, static and moving (installed executables, real DDS).

The box sits on the straight line from the start to the goal: as an obstacles file (static),
then as a marker on the ``obstacles`` topic that slides across the path (moving, slower than the
stated fraction of the speed limit). The arm must reach the goal both times without its end
effector ever entering the inflated box (judged at every published ee pose).
"""

from __future__ import annotations

import pathlib
from typing import Any

import numpy as np
import pytest
import yaml
from conftest import wait_for
from sim_loop import GENERATOR_PARAMETERS, NEW_STARTS, record_and_train
from sim_processes import ArmWatcher, installed_process

from stable_vf_ros.sim import SimulatedArm

pytestmark = pytest.mark.ros

TIMEOUT = 60.0
TOLERANCE = 0.01


@pytest.fixture(scope='module')
def trained(tmp_path_factory: pytest.TempPathFactory) -> tuple[pathlib.Path, Any]:
    model_path, model, log = record_and_train(tmp_path_factory.mktemp('sim_obstacles'), '-p',
                                              'plot:=false')
    assert model.certified, log
    return model_path, model


def inside_box(points: np.ndarray, centre: np.ndarray, half: np.ndarray) -> np.ndarray:
    return np.all(np.abs(points - centre) < half, axis=1)


@pytest.mark.parametrize('moving', [False, True])
def test_the_arm_goes_around_a_box_on_its_path(trained: tuple[pathlib.Path, Any], ros: Any,
                                               tmp_path: pathlib.Path, moving: bool) -> None:
    from visualization_msgs.msg import Marker, MarkerArray

    model_path, model = trained
    start, _ = SimulatedArm(NEW_STARTS[0]).ee_pose()
    goal = model.goal[:3]
    centre = (start + goal) / 2
    half = np.full(3, 0.15 * np.linalg.norm(goal - start))
    parameters = {'model_path': model_path, **GENERATOR_PARAMETERS, 'goal_tolerance': 0.005,
                  'max_linear_speed': 0.1}
    watcher = ArmWatcher(ros, name=f'obstacle_watcher_{int(moving)}')
    publisher = watcher.node.create_publisher(MarkerArray, 'obstacles', 10)
    box = centre.copy()
    velocity = np.array([0.0, 0.0, 0.0])
    if moving:  # across the path, at 20 % of the speed limit (the guarantee holds below 25 %)
        direction = np.cross(goal - start, [0.0, 0.0, 1.0])
        velocity = 0.02 * direction / np.linalg.norm(direction)
        box = centre - 1.0 * velocity  # it crosses the path 1 s after the start
    else:
        cell = tmp_path / 'cell.yaml'
        cell.write_text(yaml.safe_dump({'obstacles': [
            {'name': 'box', 'shape': 'box', 'center': centre.tolist(), 'size': half.tolist()}]}))
        parameters['obstacles_file'] = str(cell)

    def publish_box(dt: float) -> None:
        nonlocal box
        box = box + velocity * dt
        marker = Marker()
        marker.header.frame_id = 'base'
        marker.header.stamp = watcher.node.get_clock().now().to_msg()
        marker.ns, marker.id, marker.type, marker.action = 'cell', 0, Marker.CUBE, Marker.ADD
        marker.pose.position.x, marker.pose.position.y, marker.pose.position.z = (
            float(v) for v in box)
        marker.pose.orientation.w = 1.0
        marker.scale.x, marker.scale.y, marker.scale.z = (float(2 * h) for h in half)
        publisher.publish(MarkerArray(markers=[marker]))

    closest = [np.inf]  # the smallest margin of the ee outside the (moving) box, per step

    def step() -> None:
        if moving:
            publish_box(0.02)
        ros.spin_for(0.02)
        if watcher.poses:
            gap = float(np.max(np.abs(watcher.latest_position() - box) - half))
            closest[0] = min(closest[0], gap)

    with installed_process('sim_arm', tmp_path / 'sim_arm.log',
                           {'initial_positions': NEW_STARTS[0]}) as arm:
        watcher.wait_ready(arm)
        with installed_process('generator', tmp_path / 'generator.log', parameters,
                               remaps=['current_pose:=ee_pose', '__node:=obstacle_generator']):
            reached = wait_for(
                lambda: np.linalg.norm(watcher.latest_position() - goal) < TOLERANCE,
                TIMEOUT, spin=step)
            log = (tmp_path / 'generator.log').read_text()
            assert reached, (f'{np.linalg.norm(watcher.latest_position() - goal):.4f} m from '
                             'the goal; ' + log[-1500:])
    positions = np.array([p for _, p, _ in watcher.poses])
    assert closest[0] > 0.0, f'the ee entered the box ({closest[0]:.4f})'
    if not moving:
        assert not inside_box(positions, centre, half).any(), 'the ee entered the box'
        # The box was in the way: the straight line would have crossed it.
        line = start + np.linspace(0.0, 1.0, 50)[:, None] * (goal - start)
        assert inside_box(line, centre, half).any()
