"""config/*.yaml are rendered from the settings dataclasses, the one source of every default.

After changing a setting, regenerate the files with ``python test/package/test_config_files.py``.
"""

from __future__ import annotations

import sys

import pytest
import yaml
from conftest import REPO_ROOT

from stable_vf_ros.core.settings import defaults, params_file_text
from stable_vf_ros.runtime.config import GeneratorConfig
from stable_vf_ros.sim.config import SimArmConfig
from stable_vf_ros.trainer.config import TrainerConfig

FILES = {
    'trainer.yaml': (TrainerConfig, 'stable_vf_trainer', [
        'Parameters of the trainer node, every one with its default:',
        '  ros2 run stable_vf_ros trainer --ros-args --params-file trainer.yaml '
        '-p "bags:=[demo_bag]" -p output:=model.json',
        'Rendered from stable_vf_ros/trainer/config.py (test/package/test_config_files.py).']),
    'generator.yaml': (GeneratorConfig, 'stable_vf_generator', [
        'Parameters of the generator node, every one with its default:',
        '  ros2 run stable_vf_ros generator --ros-args --params-file generator.yaml '
        '-p model_path:=model.json',
        'Rendered from stable_vf_ros/runtime/config.py (test/package/test_config_files.py).']),
    'sim_arm.yaml': (SimArmConfig, 'stable_vf_sim_arm', [
        'Parameters of the simulated arm node, every one with its default:',
        '  ros2 run stable_vf_ros sim_arm --ros-args --params-file sim_arm.yaml',
        'Rendered from stable_vf_ros/sim/config.py (test/package/test_config_files.py).']),
}


def rendered(name: str) -> str:
    config_type, node, header = FILES[name]
    return params_file_text(config_type, node, header)


@pytest.mark.parametrize('name', sorted(FILES))
def test_config_file_is_rendered_from_the_settings(name: str) -> None:
    assert (REPO_ROOT / 'config' / name).read_text() == rendered(name), (
        f'config/{name} is stale: run python test/package/test_config_files.py')
    config_type, node, _ = FILES[name]
    values = yaml.safe_load(rendered(name))[node]['ros__parameters']
    assert values == defaults(config_type)
    for key, value in defaults(config_type).items():
        assert type(values[key]) is type(value), key  # 100.0 stays a float in YAML


if __name__ == '__main__':
    for file_name in FILES:
        (REPO_ROOT / 'config' / file_name).write_text(rendered(file_name))
        print(f'wrote config/{file_name}')
    sys.exit(0)
