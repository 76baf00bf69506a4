"""doc/parameters.md: the parameter tables are rendered from the settings dataclasses.

The columns that can go stale (name, default, range, live or read-only) come from the one source
of every parameter (:func:`stable_vf_ros.core.settings.specs`); the meaning column is kept from
the page as it is written, and a new parameter gets its description from the settings. After
changing a setting, regenerate the tables with

    PYTHONPATH=test:. python test/package/test_parameter_tables.py
"""

from __future__ import annotations

import re
import sys

from conftest import REPO_ROOT

from stable_vf_ros.core.settings import SettingSpec, _yaml_literal, specs
from stable_vf_ros.runtime.config import GeneratorConfig
from stable_vf_ros.sim.config import SimArmConfig
from stable_vf_ros.trainer.config import TrainerConfig

PAGE = REPO_ROOT / 'doc' / 'parameters.md'
CONFIGS = {config.__name__: config
           for config in (TrainerConfig, GeneratorConfig, SimArmConfig)}
HEADER = '| parameter | default | range | changes | meaning |\n|---|---|---|---|---|\n'
TABLE = re.compile(r'(<!-- generated table: (\w+) [^>]*-->\n)(.*?)'
                   r'(<!-- end of generated table -->)', flags=re.DOTALL)
ROW = re.compile(r'^\| `(\w+)` \| `(.*?)` \| (.*?) \| (live|read-only) \| (.*) \|$',
                 flags=re.MULTILINE)


def row(spec: SettingSpec, meaning: str) -> str:
    changes = 'read-only' if spec.read_only else 'live'
    return (f'| `{spec.name}` | `{_yaml_literal(spec.plain_default)}` | '
            f'{spec.range_text() or "any"} | {changes} | {meaning} |\n')


def render_table(config: type, old_rows: str) -> str:
    meanings = {match.group(1): match.group(5) for match in ROW.finditer(old_rows)}
    return HEADER + ''.join(row(spec, meanings.get(spec.name, spec.description))
                            for spec in specs(config))


def rendered(text: str) -> str:
    """Return the page with every generated table rendered afresh from its settings class."""
    def replace(match: re.Match[str]) -> str:
        return (match.group(1) + render_table(CONFIGS[match.group(2)], match.group(3))
                + match.group(4))
    return TABLE.sub(replace, text)


def test_every_settings_class_has_its_table() -> None:
    names = [match.group(2) for match in TABLE.finditer(PAGE.read_text())]
    assert sorted(names) == sorted(CONFIGS), names


def test_the_tables_are_rendered_from_the_settings() -> None:
    text = PAGE.read_text()
    assert rendered(text) == text, (
        'doc/parameters.md is stale: run PYTHONPATH=test:. python '
        'test/package/test_parameter_tables.py')


def test_every_table_row_is_a_parameter_and_every_parameter_a_row() -> None:
    for match in TABLE.finditer(PAGE.read_text()):
        rows = [found.group(1) for found in ROW.finditer(match.group(3))]
        assert rows == [spec.name for spec in specs(CONFIGS[match.group(2)])], match.group(2)


if __name__ == '__main__':
    PAGE.write_text(rendered(PAGE.read_text()))
    print(f'wrote {PAGE.relative_to(REPO_ROOT)}')
    sys.exit(0)
