"""Learned orientation end to end: a bag of turning reaches, the installed trainer and generator.

The installed trainer learns a pose-space model (position + rotation vector) from a recording
whose orientation turns through 90 degrees (``orientation`` left at ``auto``); the installed
generator runs it over loopback DDS against a test node that publishes ``current_pose`` and
records ``cmd_twist`` / ``cmd_pose``.
"""

from __future__ import annotations

import pathlib
import subprocess
import time
from typing import Any

import numpy as np
import pytest
from conftest import installed_executable, ros_env
from numpy.testing import assert_allclose
from orientation_demos import GOAL_Q, START_R, orientation_demonstrations, write_orientation_bag
from test_generator_node import Robot, generator_process, stamp_seconds

import stable_vf_ros
from stable_vf_ros.core import quaternion as quat
from stable_vf_ros.core.evaluation import orientation_fidelity

pytestmark = pytest.mark.ros

FRAME = 'base_link'


@pytest.fixture(scope='module')
def pose_model(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    directory = tmp_path_factory.mktemp('pose_model')
    bag = write_orientation_bag(directory / 'turns')
    output = directory / 'pose.json'
    run = subprocess.run(
        [str(installed_executable('trainer')), '--ros-args', '-p', f'bags:=[{bag}]',
         '-p', 'plot:=false', '-p', f'output:={output}'],
        env=ros_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        timeout=300)
    assert run.returncode == 0, run.stdout
    assert 'orientation: learned (orientation:=auto' in run.stdout, run.stdout
    model = stable_vf_ros.load_model(output)
    assert model.space == 'pose' and model.certified, model.certificate_statement()
    return {'path': output, 'model': model}


def start_pose(model: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A pose between the goal and a demonstration start: position, r, quaternion."""
    x = model.goal + 0.6 * (np.concatenate([[0.25, 0.15, 0.4], START_R[0]]) - model.goal)
    return x[:3], x[3:], quat.multiply(model.goal_orientation, quat.exp_map(x[3:]))


def stream(robot: Robot, position: np.ndarray, orientation: np.ndarray, condition: Any, *,
           timeout: float = 15.0) -> bool:
    """Publish one pose at about 100 Hz until ``condition()`` holds."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if condition():
            return True
        robot.publish_pose(tuple(position), FRAME, tuple(float(v) for v in orientation))
        robot.ros.spin_for(0.01)
    return bool(condition())


def settled(robot: Robot, position: np.ndarray, orientation: np.ndarray) -> Any:
    """The command computed from this pose (the fifth after streaming started, and later)."""
    start = len(robot.commands)
    assert stream(robot, position, orientation, lambda: len(robot.commands) >= start + 8)
    return robot.commands[-1][1]


def test_twist_carries_the_learned_angular_velocity(ros: Any, pose_model: dict[str, Any],
                                                    tmp_path: pathlib.Path) -> None:
    model = pose_model['model']
    log = tmp_path / 'generator.log'
    robot = Robot(ros, output='twist')
    robot.subscribe_omega_exit()
    with generator_process(pose_model['path'], log, output='twist', max_linear_speed=0.0,
                           max_angular_speed=0.0) as process:
        robot.wait_ready(process)
        p, r, q = start_pose(model)
        msg = settled(robot, p, -q)  # the other sign of the same orientation
        v = model.velocity(np.concatenate([p, r]))
        assert msg.header.frame_id == FRAME
        assert_allclose([msg.twist.linear.x, msg.twist.linear.y, msg.twist.linear.z], v[:3],
                        rtol=1e-6, atol=1e-9)
        angular = np.array([msg.twist.angular.x, msg.twist.angular.y, msg.twist.angular.z])
        # The world-frame rate of q = q_goal exp(r) along r_dot, by finite differences.
        h = 1e-6
        q_next = quat.multiply(model.goal_orientation, quat.exp_map(r + h * v[3:]))
        assert_allclose(angular, quat.log_map(quat.multiply(q_next, quat.conjugate(q))) / h,
                        rtol=1e-4, atol=1e-6)
        assert np.linalg.norm(angular) > 0.05  # it turns
        # The orientation leaving its box (position unchanged) stops with omega_exit.
        beyond = quat.multiply(model.goal_orientation,
                               quat.exp_map([0.0, model.workspace_high[4] + 0.2, 0.0]))
        assert stream(robot, p, beyond, lambda: True in robot.omega_values)
    text = log.read_text()
    assert 'orientation_gain 1 is unused' in text
    assert 'left the workspace' in text


def test_pose_mode_target_orientation_is_the_rk4_state_on_so3(
        ros: Any, pose_model: dict[str, Any], tmp_path: pathlib.Path) -> None:
    model = pose_model['model']
    robot = Robot(ros, output='pose')
    with generator_process(pose_model['path'], tmp_path / 'generator.log', output='pose',
                           lookahead=0.2, substeps=4, max_linear_speed=0.0,
                           max_angular_speed=0.0) as process:
        robot.wait_ready(process)
        p, r, q = start_pose(model)
        msg = settled(robot, p, q)
        target = stable_vf_ros.rollout(model, np.concatenate([p, r]), 0.05, 4)[-1]
        position = msg.pose.position
        assert_allclose([position.x, position.y, position.z], target[:3], rtol=1e-9)
        o = msg.pose.orientation
        published = np.array([o.x, o.y, o.z, o.w])
        expected = quat.multiply(model.goal_orientation, quat.exp_map(target[3:]))
        assert 2 * np.arccos(min(1.0, abs(float(published @ expected)))) < 1e-6
        # It turned from q towards the goal orientation along the learned field.
        turned = 2 * np.arccos(min(1.0, abs(float(published @ q))))
        assert turned > 1e-3
        angle_to_goal = 2 * np.arccos(min(1.0, abs(float(published @ GOAL_Q))))
        assert angle_to_goal < 2 * np.arccos(min(1.0, abs(float(q @ GOAL_Q))))


def test_closed_loop_twist_reaches_the_goal_pose_along_the_demonstrated_profile(
        ros: Any, pose_model: dict[str, Any], tmp_path: pathlib.Path) -> None:
    """A kinematic robot integrates the twists (time from the command stamps) from a start."""
    model = pose_model['model']
    stamps, positions, orientations, _ = orientation_demonstrations()
    per_demo = len(stamps) // 3
    demo = slice(0, per_demo)  # demonstration #0 from its start
    moving = np.flatnonzero(np.linalg.norm(np.diff(positions[demo], axis=0), axis=1) > 1e-6)
    first, last = int(moving[0]), int(moving[-1]) + 1
    demonstrated = quat.hemisphere_continuous(orientations[demo][first:last + 1])
    robot = Robot(ros, output='twist')
    with generator_process(pose_model['path'], tmp_path / 'generator.log', output='twist',
                           speed_scale=2.0, max_linear_speed=1.0, max_angular_speed=3.0,
                           goal_tolerance=0.005) as process:
        robot.wait_ready(process)
        p, q = positions[demo][first].copy(), quat.normalized(demonstrated[0])
        travelled = [q]
        robot.publish_pose(tuple(p), FRAME, tuple(q))
        robot.ros.spin_for(0.05)
        handled, last_stamp = len(robot.commands), None
        deadline = time.monotonic() + 60.0
        while time.monotonic() < deadline:
            robot.ros.spin_once(0.005)
            for _, msg in robot.commands[handled:]:
                stamp = stamp_seconds(msg)
                if last_stamp is not None:
                    dt = stamp - last_stamp
                    t = msg.twist
                    p = p + dt * np.array([t.linear.x, t.linear.y, t.linear.z])
                    omega = np.array([t.angular.x, t.angular.y, t.angular.z])
                    q = quat.normalized(quat.multiply(quat.exp_map(dt * omega), q))
                    travelled.append(q)
                last_stamp = stamp
            handled = len(robot.commands)
            robot.publish_pose(tuple(p), FRAME, tuple(q))
            if robot.commands and robot.commands[-1][1].twist.angular.x == 0.0 and \
                    robot.commands[-1][1].twist.linear.x == 0.0:
                break
        assert process.poll() is None
    angle_to_goal = np.degrees(2 * np.arccos(min(1.0, abs(float(q @ model.goal_orientation)))))
    assert np.linalg.norm(p - model.goal[:3]) < 0.01 and angle_to_goal < 1.0, (p, angle_to_goal)
    fidelity = orientation_fidelity(np.stack(travelled), demonstrated)
    # Over DDS each command comes from a pose one loop latency old, and the latency follows
    # the scheduler (1.8 deg idle, 5.2 deg beside four busy loops): the bound separates the
    # learned profile from the goal law's ~30 deg; the 5 deg target is the benchmark's
    # (test/benchmarks/benchmark_orientation.py, 1.2-1.6 deg).
    assert fidelity['frechet_deg'] < 10.0, fidelity
