"""Closed loop in task space: demonstrations recorded with the simulated arm, a model trained
by the installed trainer, the installed generator driving the installed sim_arm over DDS."""

from __future__ import annotations

import pathlib
from typing import Any

import numpy as np
import pytest
from sim_loop import (
    NEW_STARTS,
    closed_loop,
    distance_to_goal,
    inside_omega,
    joint_positions,
    omega_diagonal,
    position_part,
    record_and_train,
)

from stable_vf_ros.core.quaternion import world_error
from stable_vf_ros.sim import SimulatedArm

pytestmark = pytest.mark.ros


@pytest.fixture(scope='module')
def recordings(tmp_path_factory: pytest.TempPathFactory) -> pathlib.Path:
    return tmp_path_factory.mktemp('sim_loop')


@pytest.fixture(scope='module')
def trained(recordings: pathlib.Path) -> tuple[pathlib.Path, Any]:
    model_path, model, log = record_and_train(recordings, '-p', 'plot:=false')
    assert model.certified, log
    # The taught reaches turn the hand: position and orientation are learned as one field.
    assert model.space == 'pose' and model.frame_id == 'base', log
    assert tuple(model.axes) == ('x', 'y', 'z', 'rx', 'ry', 'rz')
    return model_path, model


def test_the_arm_reaches_the_goal_from_a_new_start_inside_omega(
        trained: tuple[pathlib.Path, Any], ros: Any, tmp_path: pathlib.Path) -> None:
    model_path, model = trained
    start = NEW_STARTS[0]
    start_position, _ = SimulatedArm(start).ee_pose()
    assert inside_omega(start_position[None], model).all()
    tolerance = 0.01 * omega_diagonal(model)
    assert np.linalg.norm(start_position - position_part(model)[0]) > 10 * tolerance  # a real reach
    with closed_loop(ros, model_path, start, tmp_path) as run:
        reached = ros.spin_until(lambda: distance_to_goal(run, model) < tolerance, 30.0)
        positions = run.positions()
        assert reached, f'ended {distance_to_goal(run, model):.4f} m from the goal'
        ros.spin_for(0.5)  # it stays there
        assert distance_to_goal(run, model) < tolerance
        orientation = run.watcher.poses[-1][2]
    assert inside_omega(positions, model).all(), 'the end effector left Omega'
    assert True not in run.omega_exit
    assert np.linalg.norm(positions[0] - start_position) < 0.01  # the run started at the start
    # The learned field turned the hand to the demonstrations' goal orientation.
    assert np.degrees(np.linalg.norm(world_error(orientation, model.goal_orientation))) < 3.0


def test_the_arm_stops_when_omega_exit_fires(trained: tuple[pathlib.Path, Any], ros: Any,
                                             tmp_path: pathlib.Path) -> None:
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Bool

    model_path, model = trained
    start, _ = SimulatedArm(NEW_STARTS[1]).ee_pose()
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
    supervisor = ros.create_node('omega_supervisor').create_publisher(Bool, 'omega_exit',
                                                                      latched)

    def moving_and_heard(run: Any) -> bool:
        # The generator drives the arm (2 cm on its way) and will hear the supervisor (its
        # two omega_exit subscriptions and the test node's are matched).
        return (np.linalg.norm(run.watcher.latest_position() - start) > 0.02
                and supervisor.get_subscription_count() >= 3)

    # Slowed down so that the stop lands mid-way even when discovery takes seconds.
    with closed_loop(ros, model_path, NEW_STARTS[1], tmp_path, ready=moving_and_heard,
                     speed_scale=0.3) as run:
        assert distance_to_goal(run, model) > 0.1
        supervisor.publish(Bool(data=True))
        # Stopped: zero twist from the generator, the arm at rest, short of the goal.
        assert ros.spin_until(lambda: len(run.watcher.joints) > 5 and all(
            np.abs(qd).max() < 1e-3 for _, _, qd in run.watcher.joints[-5:]), 5.0)
        held = run.watcher.latest_position()
        ros.spin_for(1.0)
        assert np.linalg.norm(run.watcher.latest_position() - held) < 1e-4
        assert distance_to_goal(run, model) > 0.02
    log = (tmp_path / 'generator.log').read_text()
    assert 'a true arrived on omega_exit' in log, log


def test_the_arm_reaches_the_joint_goal_in_joint_space(recordings: pathlib.Path, ros: Any,
                                                      tmp_path: pathlib.Path) -> None:
    """Joint space: a 7-joint model (certified by the run-time filter) drives the arm's joints
    through the forward velocity controller's topic from a new start."""
    model_path, model, log = record_and_train(recordings, '-p', 'plot:=false', '-p',
                                              'space:=joint', topic='/joint_states')
    assert model.space == 'joint' and len(model.axes) == 7, log
    assert model.certified and model.certificate.proof == 'filter', log
    start = NEW_STARTS[2]
    assert inside_omega(start[None], model).all()
    tolerance = 0.01 * omega_diagonal(model)
    assert np.linalg.norm(start - model.goal) > 10 * tolerance  # a real reach
    with closed_loop(ros, model_path, start, tmp_path, output='joint_velocity') as run:
        reached = ros.spin_until(lambda: distance_to_goal(run, model) < tolerance, 40.0)
        assert reached, f'ended {distance_to_goal(run, model):.4f} rad from the goal'
        positions = joint_positions(run)
    assert inside_omega(positions, model).all(), 'the joints left Omega'
    assert True not in run.omega_exit
    assert np.linalg.norm(positions[0] - start) < 0.02  # the run started at the start
