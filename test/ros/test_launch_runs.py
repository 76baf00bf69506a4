"""Each launch table's processes run as the launch file describes them (``test/launch_runner.py``):
the installed executables over loopback DDS, in the table's order, with its arguments, parameters
files, parameters, remaps and conditions."""

from __future__ import annotations

import pathlib
import time
from typing import Any

import numpy as np
import pytest
import yaml
from conftest import run_installed
from launch_runner import launched
from sim_loop import (
    GENERATOR_PARAMETERS,
    NEW_STARTS,
    Run,
    distance_to_goal,
    omega_diagonal,
    position_part,
    record_and_train,
)
from sim_processes import ArmWatcher

import stable_vf_ros
from stable_vf_ros.recordings.example_bag import TOOL_DOWN
from stable_vf_ros.ros.launch_tables import SIM_LOOP, TRAIN_AND_RUN
from stable_vf_ros.sim import SimulatedArm

pytestmark = pytest.mark.ros

TRAINER, GENERATOR = 'stable_vf_trainer', 'stable_vf_generator'


@pytest.fixture(scope='module')
def example_bag(tmp_path_factory: pytest.TempPathFactory) -> pathlib.Path:
    bag = tmp_path_factory.mktemp('train_and_run') / 'lasa_demonstrations'
    result = run_installed('make_example_bag', str(bag), timeout=120)
    assert result.returncode == 0, result.stdout + result.stderr
    return bag


def commands_from_a_pose(ros: Any, generator: Any, model_path: pathlib.Path, pose_topic: str,
                         command_type: Any, command_topic: str, count: int = 5) -> list[Any]:
    """Publish a pose inside Omega on ``pose_topic``; return the commands heard on
    ``command_topic`` once ``count`` arrived (the generator must stay up)."""
    from geometry_msgs.msg import PoseStamped

    model = stable_vf_ros.load_model(model_path)
    node = ros.create_node(f'cell_{time.monotonic_ns()}')
    commands: list[Any] = []
    node.create_subscription(command_type, command_topic, commands.append, 10)
    publisher = node.create_publisher(PoseStamped, pose_topic, 10)
    pose = PoseStamped()
    pose.header.frame_id = model.frame_id
    middle = (np.asarray(model.workspace_low) + np.asarray(model.workspace_high)) / 2
    pose.pose.position.x, pose.pose.position.y, pose.pose.position.z = (float(v) for v in middle)
    (pose.pose.orientation.x, pose.pose.orientation.y, pose.pose.orientation.z,
     pose.pose.orientation.w) = (float(v) for v in TOOL_DOWN)
    deadline = time.monotonic() + 60.0  # discovery and the model's start on a loaded machine
    while len(commands) < count and generator.poll() is None and time.monotonic() < deadline:
        pose.header.stamp = node.get_clock().now().to_msg()
        publisher.publish(pose)
        ros.spin_for(0.02)
    assert generator.poll() is None, f'the generator exited with {generator.returncode}'
    assert len(commands) >= count, f'{len(commands)} commands on {command_topic}'
    assert all(command.header.frame_id == model.frame_id for command in commands)
    return commands


def test_train_and_run_trains_then_reuses_the_model_then_retrains_on_request(
        example_bag: pathlib.Path, ros: Any, tmp_path: pathlib.Path) -> None:
    from geometry_msgs.msg import PoseStamped, TwistStamped

    model = tmp_path / 'model.json'
    given = {'bags': f'[{example_bag}]', 'model': str(model), 'pose_topic': '/cell/ee_pose'}

    # 1. No model: the trainer runs, exits with 0, then the generator starts on its model and
    #    commands on the remapped topics.
    (tmp_path / 'first').mkdir()
    with launched(TRAIN_AND_RUN, tmp_path / 'first', cmd_twist_topic='/cell/servo_twist',
                  **given) as run:
        assert [step.node for step in run.steps] == [TRAINER, GENERATOR]
        assert run.exit_codes[TRAINER] == 0, run.logs()
        assert model.is_file()
        twists = commands_from_a_pose(ros, run.processes[GENERATOR], model, '/cell/ee_pose',
                                      TwistStamped, '/cell/servo_twist')
        assert max(np.hypot(t.twist.linear.x, np.hypot(t.twist.linear.y, t.twist.linear.z))
                   for t in twists) > 1e-3
    trained_at = model.stat().st_mtime_ns

    # 2. The model is newer than the bag: no trainer, the generator at once, here with the
    #    pose output on a remapped cmd_pose.
    (tmp_path / 'second').mkdir()
    with launched(TRAIN_AND_RUN, tmp_path / 'second', output='pose',
                  cmd_pose_topic='/cell/target', **given) as run:
        assert [(step.node, step.after) for step in run.steps] == [(GENERATOR, None)]
        commands_from_a_pose(ros, run.processes[GENERATOR], model, '/cell/ee_pose',
                             PoseStamped, '/cell/target')
    assert model.stat().st_mtime_ns == trained_at

    # 3. train:=always replaces it only with overwrite:=true; then the generator runs the new one.
    (tmp_path / 'third').mkdir()
    with launched(TRAIN_AND_RUN, tmp_path / 'third', train='always', overwrite='true',
                  **given) as run:
        assert run.exit_codes[TRAINER] == 0, run.logs()
        assert model.stat().st_mtime_ns > trained_at
        commands_from_a_pose(ros, run.processes[GENERATOR], model, '/cell/ee_pose',
                             TwistStamped, 'cmd_twist')


def test_a_failed_training_never_starts_the_generator(tmp_path: pathlib.Path) -> None:
    broken = tmp_path / 'broken.mcap'
    broken.write_bytes(b'not a recording')
    model = tmp_path / 'model.json'
    with launched(TRAIN_AND_RUN, tmp_path, bags=f'[{broken}]', model=str(model)) as run:
        assert run.exit_codes[TRAINER] not in (None, 0)
        assert run.not_started == [GENERATOR]
        assert GENERATOR not in run.processes
        assert 'broken.mcap' in run.log(TRAINER)
    assert not model.exists()


def node_parameters(ros: Any, node: str, names: list[str]) -> dict[str, Any]:
    """Values of a running node's parameters (its ``get_parameters`` service)."""
    from rcl_interfaces.srv import GetParameters
    from rclpy.parameter import parameter_value_to_python

    client = ros.create_node(f'parameter_reader_{time.monotonic_ns()}').create_client(
        GetParameters, f'/{node}/get_parameters')
    assert ros.spin_until(client.service_is_ready, 30.0), f'{node} has no get_parameters'
    future = client.call_async(GetParameters.Request(names=names))
    assert ros.spin_until(future.done, 10.0), f'{node}/get_parameters did not answer'
    return {name: parameter_value_to_python(value)
            for name, value in zip(names, future.result().values, strict=True)}


def test_sim_loop_drives_the_arm_to_the_goal(ros: Any, tmp_path: pathlib.Path) -> None:
    model_path, model, log = record_and_train(tmp_path, '-p', 'plot:=false')
    assert model.certified, log
    # The closed-loop test's generator settings, given as a parameters file.
    generator_params = tmp_path / 'generator.yaml'
    generator_params.write_text(yaml.safe_dump(
        {GENERATOR: {'ros__parameters': GENERATOR_PARAMETERS}}))
    start = NEW_STARTS[0]
    tolerance = 0.01 * omega_diagonal(model)
    start_position, _ = SimulatedArm(start).ee_pose()
    assert np.linalg.norm(start_position - position_part(model)[0]) > 10 * tolerance  # a reach
    watcher = ArmWatcher(ros, name='sim_loop_watcher')
    with launched(SIM_LOOP, tmp_path, model=str(model_path), generator_params=str(
            generator_params), initial_positions=str([float(q) for q in start])) as run:
        assert [step.node for step in run.steps] == ['stable_vf_sim_arm', GENERATOR]
        watcher.wait_ready(run.processes['stable_vf_sim_arm'])
        # The arguments and the parameters file reached the nodes (the arm may have moved
        # before the watcher heard it: its parameter says where it started).
        arm = node_parameters(ros, 'stable_vf_sim_arm', ['initial_positions', 'frame_id'])
        np.testing.assert_allclose(arm['initial_positions'], start, rtol=0, atol=1e-12)
        assert arm['frame_id'] == 'base'  # from config/sim_arm.yaml
        generator = node_parameters(ros, GENERATOR, ['model_path', *GENERATOR_PARAMETERS])
        assert generator == {'model_path': str(model_path), **GENERATOR_PARAMETERS}
        loop = Run(watcher)
        reached = ros.spin_until(lambda: distance_to_goal(loop, model) < tolerance
                                 or run.processes[GENERATOR].poll() is not None, 40.0)
        assert reached and run.processes[GENERATOR].poll() is None, run.logs()
        ros.spin_for(0.5)  # it stays there
        assert distance_to_goal(loop, model) < tolerance
