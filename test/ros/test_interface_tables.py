"""The topic, service and action tables of doc/ are what the nodes create, both ways.

The generator is started in this process in each of its modes (every output, pose and TF input)
and the sim arm once; the union of what the ROS graph lists for each node is compared with the
table of doc/runtime.md and doc/sim_arm.md: every entity the code creates is a row, every row an
entity, with its type and direction. The parameters the nodes declare are the rows of their
tables in doc/parameters.md. The parameter services, ``/rosout`` and
``/parameter_events`` that every rclpy node has are left out (the pages say so).
"""

from __future__ import annotations

import fnmatch
import pathlib
import re
from collections.abc import Iterator
from typing import Any

import pytest
from conftest import REPO_ROOT
from generator_cell import train_models

#: What every rclpy node creates.
STANDARD_TOPICS = {'/rosout', '/parameter_events'}
STANDARD_SERVICES = {'describe_parameters', 'get_parameter_types', 'get_parameters',
                     'list_parameters', 'set_parameters', 'set_parameters_atomically',
                     'get_type_description'}
#: Parameters every rclpy node declares.
STANDARD_PARAMETERS = {'use_sim_time', 'start_type_description_service'}
KINDS = {'in': {'sub'}, 'out': {'pub'}, 'in + out': {'sub', 'pub'}, 'service': {'service'},
         'action': {'action'}}
ACTION_PART = re.compile(r'^(?P<action>.+)/_action/(?P<part>send_goal|get_result|cancel_goal|'
                         r'feedback|status)$')


def _plain_type(type_name: str) -> str:
    """``geometry_msgs/msg/PoseStamped`` and ``geometry_msgs/PoseStamped`` alike."""
    parts = type_name.strip().split('/')
    if len(parts) == 3 and parts[1] in ('msg', 'srv', 'action'):
        parts = [parts[0], parts[2]]
    return '/'.join(parts)


def documented(page: pathlib.Path, heading: str, node: str) -> dict[str, tuple[set[str], str]]:
    """``{resolved name: (kinds, type pattern)}`` of the table under ``## heading``."""
    section = page.read_text().split(f'\n## {heading}\n', 1)[1].split('\n## ', 1)[0]
    table: dict[str, tuple[set[str], str]] = {}
    for names, type_name, direction in re.findall(
            r'^\| (`[^|]+`) \| ([^|]+) \| (in|out|in \+ out|service|action) \|', section,
            flags=re.MULTILINE):
        for name in re.findall(r'`([^`]+)`', names):
            resolved = (f'/{node}/{name[2:]}' if name.startswith('~/')
                        else name if name.startswith('/') else f'/{name}')
            assert resolved not in table, f'{page.name}: {name} twice'
            table[resolved] = (KINDS[direction], _plain_type(type_name))
    assert table, f'{page.name} has no interface table under ## {heading}'
    return table


def parameter_rows(config_name: str) -> set[str]:
    """The parameter names of the doc/parameters.md table rendered from ``config_name``."""
    text = (REPO_ROOT / 'doc' / 'parameters.md').read_text()
    table = text.split(f'<!-- generated table: {config_name} ', 1)[1].split('<!-- end', 1)[0]
    return set(re.findall(r'^\| `(\w+)` \|', table, flags=re.MULTILINE))


def declared(node: Any) -> set[str]:
    """The parameters ``node`` declared, besides those of every node."""
    return set(node.list_parameters([], 0).names) - STANDARD_PARAMETERS


def created(node: Any) -> dict[str, tuple[set[str], str]]:
    """``{resolved name: (kinds, type)}`` of what ``node`` created, from the ROS graph."""
    name, namespace = node.get_name(), node.get_namespace()
    entities: dict[str, tuple[set[str], str]] = {}

    def add(entity: str, kind: str, type_name: str) -> None:
        part = ACTION_PART.match(entity)
        if part:
            entity, kind = part.group('action'), 'action'
            if part.group('part') != 'send_goal':
                entities.setdefault(entity, ({kind}, ''))
                return
            type_name = type_name.removesuffix('_SendGoal')
        kinds, _ = entities.get(entity, (set(), ''))
        entities[entity] = (kinds | {kind}, _plain_type(type_name))

    for topic, types in node.get_publisher_names_and_types_by_node(name, namespace):
        if topic not in STANDARD_TOPICS:
            add(topic, 'pub', types[0])
    for topic, types in node.get_subscriber_names_and_types_by_node(name, namespace):
        add(topic, 'sub', types[0])
    for service, types in node.get_service_names_and_types_by_node(name, namespace):
        if service.rsplit('/', 1)[-1] not in STANDARD_SERVICES:
            add(service, 'service', types[0])
    return entities


def _union(into: dict[str, tuple[set[str], str]],
           more: dict[str, tuple[set[str], str]]) -> None:
    for entity, (kinds, type_name) in more.items():
        old_kinds, old_type = into.get(entity, (set(), type_name))
        assert old_type in ('', type_name), (entity, old_type, type_name)
        into[entity] = (old_kinds | kinds, type_name or old_type)


def _compare(table: dict[str, tuple[set[str], str]], code: dict[str, tuple[set[str], str]],
             page: str) -> None:
    assert set(code) - set(table) == set(), f'created by the node, missing from {page}'
    assert set(table) - set(code) == set(), f'in {page}, not created by the node'
    for entity, (kinds, pattern) in table.items():
        code_kinds, code_type = code[entity]
        assert kinds == code_kinds, (f'{page}: {entity} is documented as {sorted(kinds)}, the '
                                     f'node has {sorted(code_kinds)}')
        assert fnmatch.fnmatch(code_type, pattern), (
            f'{page}: {entity} is documented as {pattern}, the node uses {code_type}')


@pytest.fixture
def context() -> Iterator[Any]:
    import rclpy
    from rclpy.context import Context

    ros_context = Context()
    rclpy.init(context=ros_context)
    yield ros_context
    rclpy.shutdown(context=ros_context)


def test_the_generator_table_is_what_the_generator_creates(context: Any,
                                                            tmp_path: pathlib.Path) -> None:
    from rclpy.parameter import Parameter

    from stable_vf_ros.ros.generator_node import GeneratorNode

    models = train_models(tmp_path)
    node_name = 'stable_vf_generator_interfaces'
    modes = [('task', {'output': 'twist'}), ('task', {'output': 'pose'}),
             ('joint', {'output': 'joint_velocity'}), ('joint', {'output': 'joint_trajectory'}),
             ('task', {'output': 'twist', 'pose_source': 'tf', 'ee_frame': 'ee'})]
    code: dict[str, tuple[set[str], str]] = {}
    for space, parameters in modes:
        node = GeneratorNode(context=context, cli_args=['--ros-args', '-r',
                                                        f'__node:={node_name}'],
                             parameter_overrides=[
            Parameter('model_path', value=str(models[space])),
            *(Parameter(name, value=value) for name, value in parameters.items())])
        try:
            _union(code, created(node))
            assert declared(node) == parameter_rows('GeneratorConfig')
        finally:
            node.destroy_node()
    table = documented(REPO_ROOT / 'doc' / 'runtime.md', 'Topics, services and actions',
                       node_name)
    _compare(table, code, 'doc/runtime.md')


def test_the_sim_arm_table_is_what_the_arm_creates(context: Any) -> None:
    from stable_vf_ros.ros.sim_arm_node import NODE_NAME, SimArmNode

    node = SimArmNode(context=context)
    try:
        code = created(node)
        assert declared(node) == parameter_rows('SimArmConfig')
    finally:
        node.destroy_node()
    _compare(documented(REPO_ROOT / 'doc' / 'sim_arm.md', 'Topics', NODE_NAME), code,
             'doc/sim_arm.md')
