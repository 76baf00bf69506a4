"""The shipped launch files are their tables turned into actions, checked by parsing (``launch``
is not installable here; ``test_launch_runs.py`` runs the tables' processes)."""

from __future__ import annotations

import ast
import dataclasses
import re

import pytest
import yaml
from conftest import REPO_ROOT, install_prefix

from stable_vf_ros.core.settings import defaults
from stable_vf_ros.ros import launch_tables
from stable_vf_ros.ros.launch_tables import (
    GENERATOR_REMAPS,
    TABLES,
    TRAIN_AND_RUN,
    Argument,
    LaunchTable,
    PackageFile,
    Step,
)
from stable_vf_ros.ros.topics import JOINT_TRAJECTORY_TOPIC, JOINT_VELOCITY_TOPIC

LAUNCH_DIR = REPO_ROOT / 'stable_vf_ros' / 'ros' / 'launch'
ACTIONS = REPO_ROOT / 'stable_vf_ros' / 'ros' / 'launch_actions.py'
TABLE_NAMES = {table.file: name for name, table in vars(launch_tables).items()
               if isinstance(table, LaunchTable)}


def test_every_launch_file_has_a_table_and_is_installed() -> None:
    shipped = {path.name for path in LAUNCH_DIR.glob('*.launch.py')}
    assert shipped == set(TABLES) == set(TABLE_NAMES)
    installed = install_prefix() / 'stable_vf_ros' / 'share' / 'stable_vf_ros' / 'launch'
    for name in shipped:
        assert (installed / name).read_text() == (LAUNCH_DIR / name).read_text(), name


@pytest.mark.parametrize('name', sorted(TABLES))
def test_a_launch_file_only_hands_its_table_to_the_conversion(name: str) -> None:
    tree = ast.parse((LAUNCH_DIR / name).read_text())
    imports = {(node.module, alias.name) for node in tree.body
               if isinstance(node, ast.ImportFrom) for alias in node.names}
    assert imports == {('launch', 'LaunchDescription'),
                       ('stable_vf_ros.ros.launch_actions', 'launch_description'),
                       ('stable_vf_ros.ros.launch_tables', TABLE_NAMES[name])}
    functions = [node for node in tree.body if isinstance(node, ast.FunctionDef)]
    assert [function.name for function in functions] == ['generate_launch_description']
    assert len(tree.body) == 5  # docstring, three imports, the function
    body = [statement for statement in functions[0].body
            if not (isinstance(statement, ast.Expr) and isinstance(statement.value, ast.Constant))]
    assert ast.unparse(body[0]) == f'return launch_description({TABLE_NAMES[name]})'


def test_the_conversion_uses_every_field_of_the_table_and_the_plan() -> None:
    """Nothing a table says is dropped on the way to the launch actions."""
    tree = ast.parse(ACTIONS.read_text())
    attributes = {node.attr for node in ast.walk(tree) if isinstance(node, ast.Attribute)}
    for data in (Argument, PackageFile, Step):
        missing = {field.name for field in dataclasses.fields(data)} - attributes
        assert not missing, f'launch_actions ignores {data.__name__}.{missing}'
    assert 'arguments' in attributes  # the table's arguments are declared
    called = {node.func.id for node in ast.walk(tree)
              if isinstance(node, ast.Call) and isinstance(node.func, ast.Name)}
    # The processes reach the actions only through plan (conditions, values, remaps, order).
    assert {'plan', 'DeclareLaunchArgument', 'Node', 'RegisterEventHandler', 'OnProcessExit',
            'OpaqueFunction'} <= called
    assert 'processes' not in attributes


@pytest.mark.parametrize('name', sorted(TABLES))
def test_a_table_names_real_executables_nodes_parameters_and_files(name: str) -> None:
    table = TABLES[name]
    setup = (REPO_ROOT / 'setup.py').read_text()
    arguments = [argument.name for argument in table.arguments]
    assert len(set(arguments)) == len(arguments)
    for argument in table.arguments:
        if isinstance(argument.default, PackageFile):
            assert (REPO_ROOT / argument.default.path).is_file(), argument
        if argument.choices and argument.default is not None:
            assert argument.default in argument.choices, argument
    for process in table.processes:
        assert f"'{process.executable} = " in setup, process.executable
        params_file = next(argument for argument in table.arguments
                           if argument.name == process.params_file)
        assert isinstance(params_file.default, PackageFile)
        # The node name is the file's top key, so the file applies to the node.
        assert list(yaml.safe_load((REPO_ROOT / params_file.default.path).read_text())) == [
            process.node]
        assert {p.name for p in process.parameters} <= set(defaults(process.config))
        used = {p.argument for p in process.parameters} | {r.argument for r in process.remaps
                                                           if r.argument}
        assert used <= set(arguments), used - set(arguments)
        assert all(bool(r.argument) != bool(r.to) for r in process.remaps)


def test_every_topic_of_the_generator_can_be_remapped() -> None:
    """Every topic of the generator's interface table in doc/runtime.md has a remap argument
    (its private names, the services and the ROS-wide /diagnostics and /tf excepted)."""
    runtime = (REPO_ROOT / 'doc' / 'runtime.md').read_text()
    table = runtime.split('## Topics, services and actions', 1)[1].split('\n#', 1)[0]
    rows = re.findall(r'^\| `([^`]+)` \| [^|]+ \| ([^|]+) \|', table, flags=re.MULTILINE)
    topics = {name for name, direction in rows
              if direction.strip() in ('in', 'out', 'in + out') and not name.startswith('~/')
              and name not in ('/diagnostics', '/tf', '/tf_static')}
    assert {'current_pose', 'cmd_twist', JOINT_VELOCITY_TOPIC, JOINT_TRAJECTORY_TOPIC} <= topics
    assert topics <= {remap.topic for remap in GENERATOR_REMAPS}, topics
    generator = next(p for p in TRAIN_AND_RUN.processes if p.executable == 'generator')
    assert generator.remaps == GENERATOR_REMAPS


@pytest.mark.parametrize('name', sorted(TABLES))
def test_every_argument_is_in_the_docs_with_its_default(name: str) -> None:
    runtime = (REPO_ROOT / 'doc' / 'runtime.md').read_text()
    section = runtime.split(f'### `{name}`', 1)
    assert len(section) == 2, f'doc/runtime.md has no section ### `{name}`'
    rows = dict(re.findall(r'^\| `(\w+)` \| ([^|]*) \|', section[1].split('\n#', 1)[0],
                           flags=re.MULTILINE))
    for argument in TABLES[name].arguments:
        assert argument.name in rows, (
            f'{name}: argument {argument.name} missing from doc/runtime.md')
        if isinstance(argument.default, PackageFile):
            expected = f'`{argument.default.path}`'
        elif argument.default is None:
            expected = 'required'
        else:
            expected = f'`{argument.default}`' if argument.default else "`''`"
        assert rows[argument.name].strip() == expected, (argument.name, rows[argument.name])
