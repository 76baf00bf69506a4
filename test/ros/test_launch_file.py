"""The shipped launch file, checked by parsing it (``launch`` is not installable here)."""

from __future__ import annotations

import ast
import re

from conftest import REPO_ROOT, install_prefix

from stable_vf_ros.core.settings import defaults
from stable_vf_ros.runtime.config import GeneratorConfig
from stable_vf_ros.trainer.config import TrainerConfig

SOURCE = REPO_ROOT / 'stable_vf_ros' / 'ros' / 'launch' / 'train_and_run.launch.py'


def test_launch_file_is_installed_and_defines_a_description() -> None:
    installed = (install_prefix() / 'stable_vf_ros' / 'share' / 'stable_vf_ros' / 'launch' /
                 SOURCE.name)
    assert installed.read_text() == SOURCE.read_text()
    tree = ast.parse(SOURCE.read_text())
    functions = {node.name for node in tree.body if isinstance(node, ast.FunctionDef)}
    assert 'generate_launch_description' in functions


def test_launch_file_names_real_executables_parameters_and_files() -> None:
    text = SOURCE.read_text()
    setup = (REPO_ROOT / 'setup.py').read_text()
    for executable in re.findall(r"executable='(\w+)'", text):
        assert f"'{executable} = " in setup, executable
    tree = ast.parse(text)
    keys = {node.value for d in ast.walk(tree) if isinstance(d, ast.Dict)
            for node in d.keys if isinstance(node, ast.Constant)}
    assert keys <= set(defaults(TrainerConfig)) | set(defaults(GeneratorConfig)), keys
    assert {'bags', 'output', 'model_path'} <= keys
    for name in re.findall(r"'(\w+\.yaml)'", text):
        assert (REPO_ROOT / 'config' / name).is_file(), name
    arguments = re.findall(r"DeclareLaunchArgument\('(\w+)'", text)
    used = re.findall(r"LaunchConfiguration\('(\w+)'\)", text)
    assert set(used) <= set(arguments) and len(set(arguments)) == len(arguments)
