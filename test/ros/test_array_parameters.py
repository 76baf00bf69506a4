"""List parameters of the generator and of sim_arm are typed arrays over the parameter services.

rclpy types a value by its items: declared as is, an empty list read back as a BYTE_ARRAY and a
params file's ``joints: []`` as NOT_SET. Each node here runs in this process and is asked over
DDS, by a real client, through its ``get_parameters`` and ``describe_parameters`` services.
(The trainer does not join the graph: it has no parameter services.)
"""

from __future__ import annotations

import itertools
import pathlib
from typing import Any

import numpy as np
import pytest
from generator_cell import train_models
from numpy.testing import assert_allclose

pytestmark = pytest.mark.ros

STRING_ARRAY, DOUBLE_ARRAY = 9, 8  # rcl_interfaces/msg/ParameterType
NAMES = itertools.count()


@pytest.fixture(scope='module')
def models(tmp_path_factory: pytest.TempPathFactory) -> dict[str, pathlib.Path]:
    return train_models(tmp_path_factory.mktemp('models'))


def ask(ros: Any, node: str, names: list[str]) -> dict[str, tuple[int, bool, Any]]:
    """Return ``{name: (type, dynamic_typing, value)}`` from the node's parameter services."""
    from rcl_interfaces.srv import DescribeParameters, GetParameters
    from rclpy.parameter import parameter_value_to_python

    client = ros.create_node(f'array_parameter_reader_{next(NAMES)}')
    answers = []
    for service, name in ((GetParameters, 'get_parameters'),
                          (DescribeParameters, 'describe_parameters')):
        caller = client.create_client(service, f'/{node}/{name}')
        assert ros.spin_until(caller.service_is_ready, 20.0), f'/{node}/{name} is not there'
        future = caller.call_async(service.Request(names=names))
        assert ros.spin_until(future.done, 10.0), f'/{node}/{name} did not answer'
        answers.append(future.result())
    values, descriptors = answers[0].values, answers[1].descriptors
    return {name: (value.type, descriptor.dynamic_typing, parameter_value_to_python(value))
            for name, value, descriptor in zip(names, values, descriptors, strict=True)}


def generator(ros: Any, model: pathlib.Path, *, params_file: pathlib.Path | None = None,
              **values: Any) -> Any:
    """An in-process generator of a name of its own (an ended one's services may linger)."""
    from rclpy.parameter import Parameter

    from stable_vf_ros.ros.generator_node import GeneratorNode

    overrides = [Parameter(name, value=value) for name, value in
                 {'model_path': str(model), **values}.items()]
    arguments = ['--ros-args', '-r', f'__node:=stable_vf_generator_arrays_{next(NAMES)}']
    if params_file is not None:
        arguments += ['--params-file', str(params_file)]
    return ros.add_node(GeneratorNode(context=ros.context, parameter_overrides=overrides,
                                      cli_args=arguments))


def test_empty_string_arrays_of_the_generator_read_back_typed(
        ros: Any, models: dict[str, pathlib.Path]) -> None:
    node = generator(ros, models['task'])
    assert ask(ros, node.get_name(), ['joints', 'model_paths']) == {
        'joints': (STRING_ARRAY, False, []), 'model_paths': (STRING_ARRAY, False, [])}


def test_a_params_file_sets_an_empty_and_a_given_string_array(
        ros: Any, models: dict[str, pathlib.Path], tmp_path: pathlib.Path) -> None:
    params = tmp_path / 'generator.yaml'  # [] is NOT_SET to rcl's YAML parser
    params.write_text("/**:\n  ros__parameters:\n    model_paths: []\n"
                      "    joints: ['j1', 'j2']\n    output: joint_velocity\n")
    node = generator(ros, models['joint'], params_file=params)
    assert node.config.joints == ('j1', 'j2') and node.config.model_paths == ()
    assert ask(ros, node.get_name(), ['joints', 'model_paths']) == {
        'joints': (STRING_ARRAY, False, ['j1', 'j2']), 'model_paths': (STRING_ARRAY, False, [])}


def test_an_empty_list_set_the_way_an_rclpy_client_writes_it_is_a_string_array(
        ros: Any, models: dict[str, pathlib.Path]) -> None:
    node = generator(ros, models['task'], joints=[])  # rclpy: a BYTE_ARRAY
    assert node.config.joints == ()
    assert ask(ros, node.get_name(), ['joints']) == {'joints': (STRING_ARRAY, False, [])}


def test_a_list_of_the_wrong_item_type_is_refused_naming_the_parameter(
        ros: Any, models: dict[str, pathlib.Path]) -> None:
    from stable_vf_ros.ros.generator_node import GeneratorStartupError

    with pytest.raises(GeneratorStartupError, match='parameter joints: expected a list of '
                                                    'strings'):
        generator(ros, models['task'], joints=[1, 2])


def test_sim_arm_initial_positions_is_a_double_array_and_takes_integers(
        ros: Any, tmp_path: pathlib.Path) -> None:
    from stable_vf_ros.ros.sim_arm_node import SimArmNode, SimArmStartupError

    # Integers, as `-p initial_positions:=[0, 0, 0, -2, 0, 2, 1]` gives them.
    given = [0, 0, 0, -2, 0, 2, 1]
    node = ros.add_node(SimArmNode(context=ros.context, cli_args=[
        '--ros-args', '-r', f'__node:=stable_vf_sim_arm_{next(NAMES)}', '-p',
        f'initial_positions:={given}', '-p', 'publish_tf:=false']))
    kind, dynamic, value = ask(ros, node.get_name(), ['initial_positions'])['initial_positions']
    assert (kind, dynamic) == (DOUBLE_ARRAY, False)
    assert all(isinstance(item, float) for item in value)
    assert_allclose(value, given, rtol=0, atol=0)
    assert_allclose(node.config.initial_positions, np.array(given, dtype=float), rtol=0, atol=0)
    params = tmp_path / 'sim_arm.yaml'
    params.write_text('/**:\n  ros__parameters:\n    initial_positions: []\n')
    with pytest.raises(SimArmStartupError, match='initial_positions'):
        SimArmNode(context=ros.context, cli_args=['--ros-args', '--params-file', str(params)])
