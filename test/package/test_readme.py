"""The README's reference tables and commands match the code."""

from __future__ import annotations

import re

import pytest
import yaml
from conftest import REPO_ROOT

README = (REPO_ROOT / 'README.md').read_text()


def _yaml_literal(value: object) -> str:
    return yaml.safe_dump(value, default_flow_style=True).strip().removesuffix('...').strip()


def _section(heading: str) -> str:
    """Text of the README section whose ``###`` heading starts with ``heading``."""
    parts = re.split(r'^### ', README, flags=re.MULTILINE)
    matches = [part for part in parts if part.startswith(heading)]
    assert matches, f'README has no section "### {heading}"'
    return matches[0]


@pytest.mark.parametrize(('config_name', 'heading'),
                         [('trainer.yaml', 'Trainer'), ('generator.yaml', 'Generator'),
                          ('sim_arm.yaml', 'Simulated arm')])
def test_every_parameter_is_in_the_readme_with_its_default(config_name: str,
                                                           heading: str) -> None:
    config = yaml.safe_load((REPO_ROOT / 'config' / config_name).read_text())
    (node_name, section), = config.items()
    text = _section(heading)
    assert node_name in text, f'README section {heading} does not name the node {node_name}'
    rows = dict(re.findall(r'^\| `(\w+)` \| `([^`]*)` \|', text, flags=re.MULTILINE))
    for name, default in section['ros__parameters'].items():
        assert name in rows, f'{config_name}: parameter {name} missing from the README table'
        assert yaml.safe_load(rows[name]) == default, (
            f'{config_name}: README gives {name} = {rows[name]}, the file {_yaml_literal(default)}')


def test_the_two_fresh_machine_commands_exist() -> None:
    for command in ('bash .ci/demo', 'bash .ci/test'):
        assert command in README
        assert (REPO_ROOT / command.split()[1]).is_file()
    assert 'bash .ci/test' in (REPO_ROOT / '.ci' / 'run').read_text()
