"""The layer rule, read from the imports (ast): only ``ros`` imports rclpy; lower layers never
import higher ones.

Layers, lowest first: ``core``; ``recordings`` and ``sim`` (the simulated arm; side by side);
``trainer`` and ``runtime`` (side by side: neither imports the other); ``ros``. The package top
level re-exports ``core`` only.
"""

from __future__ import annotations

import ast
import pathlib

import pytest
from conftest import REPO_ROOT

PACKAGE = REPO_ROOT / 'stable_vf_ros'
ALLOWED = {
    'core': {'core'},
    'recordings': {'core', 'recordings'},
    'trainer': {'core', 'recordings', 'trainer'},
    'runtime': {'core', 'recordings', 'runtime'},
    'sim': {'core', 'sim'},
    'ros': {'core', 'recordings', 'trainer', 'runtime', 'sim', 'ros'},
    '': {'core', ''},  # stable_vf_ros/__init__.py
}
# Top-level modules of ROS 2 itself (rclpy, message packages, launch): only ros/ may use them.
ROS_MODULES = {'rclpy', 'rcl_interfaces', 'geometry_msgs', 'std_msgs', 'std_srvs', 'nav_msgs',
               'diagnostic_msgs', 'sensor_msgs', 'trajectory_msgs', 'builtin_interfaces',
               'launch', 'launch_ros', 'ament_index_python', 'rosidl_runtime_py', 'tf2_msgs',
               'stable_vf_ros_interfaces'}


def layer_of(path: pathlib.Path) -> str:
    parts = path.relative_to(PACKAGE).parts
    return parts[0] if len(parts) > 1 else ''


def imports_of(path: pathlib.Path) -> list[tuple[int, str]]:
    """(line, dotted module) of every import in a file, relative imports resolved."""
    tree = ast.parse(path.read_text(), filename=str(path))
    package = ['stable_vf_ros', *path.relative_to(PACKAGE).parts[:-1]]
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[:len(package) - node.level + 1]
                module = '.'.join([*base, node.module] if node.module else base)
            else:
                module = node.module or ''
            if module == 'stable_vf_ros':  # from stable_vf_ros import core, ...
                found += [(node.lineno, f'stable_vf_ros.{alias.name}') for alias in node.names]
            else:
                found.append((node.lineno, module))
    return found


def violations(path: pathlib.Path) -> list[str]:
    layer = layer_of(path)
    problems = []
    for line, module in imports_of(path):
        top = module.split('.')[0]
        where = f'{path.relative_to(REPO_ROOT)}:{line} imports {module}'
        if top in ROS_MODULES and layer != 'ros':
            problems.append(f'{where}: only stable_vf_ros/ros may import ROS')
        if top == 'stable_vf_ros':
            target = module.split('.')[1] if module.count('.') else ''
            if target not in ALLOWED[layer] and target in ALLOWED:
                problems.append(f'{where}: layer {layer or "top"} may import only '
                                f'{sorted(ALLOWED[layer])}')
    return problems


SOURCES = sorted(PACKAGE.rglob('*.py'))


def test_every_module_is_in_a_layer() -> None:
    assert {layer_of(path) for path in SOURCES} == set(ALLOWED)
    for layer in ALLOWED:
        if layer:
            assert (PACKAGE / layer / '__init__.py').is_file(), layer


@pytest.mark.parametrize('path', SOURCES, ids=[str(p.relative_to(PACKAGE)) for p in SOURCES])
def test_imports_follow_the_layers(path: pathlib.Path) -> None:
    assert violations(path) == []


def test_the_rule_catches_a_violation(tmp_path: pathlib.Path, monkeypatch: pytest.MonkeyPatch
                                      ) -> None:
    fake_package = tmp_path / 'stable_vf_ros'
    (fake_package / 'core').mkdir(parents=True)
    bad = fake_package / 'core' / 'bad.py'
    bad.write_text('import rclpy\nfrom stable_vf_ros.ros import replay\nfrom ..trainer import x\n')
    monkeypatch.setattr(__import__(__name__), 'PACKAGE', fake_package)
    monkeypatch.setattr(__import__(__name__), 'REPO_ROOT', tmp_path)
    found = violations(bad)
    assert len(found) == 3, found
