"""The README: its size, what a new user must find in it, and its tables against the code.

The shell blocks run in ``test_readme_shell.py``; links and repository paths of every page are
checked in ``test_docs.py``.
"""

from __future__ import annotations

import re

import yaml
from conftest import REPO_ROOT

README_PATH = REPO_ROOT / 'README.md'
README = README_PATH.read_text()
MAX_LINES = 250
MAX_BYTES = 20_000
MAX_LINE = 120


def _table(heading: str) -> str:
    """The text of the README section ``## heading``."""
    parts = re.split(r'^## ', README, flags=re.MULTILINE)
    matches = [part for part in parts if part.startswith(heading)]
    assert matches, f'README has no section "## {heading}"'
    return matches[0]


def test_the_readme_stays_short() -> None:
    lines = README.splitlines()
    assert len(lines) <= MAX_LINES, f'README has {len(lines)} lines (at most {MAX_LINES})'
    size = len(README_PATH.read_bytes())
    assert size <= MAX_BYTES, f'README has {size} bytes (at most {MAX_BYTES})'
    long = [(number, line) for number, line in enumerate(lines, 1)
            if len(line) > MAX_LINE and not line.startswith('|')]
    assert not long, f'README lines over {MAX_LINE} characters outside tables: {long}'


def test_the_two_fresh_machine_commands_exist() -> None:
    for command in ('bash .ci/demo', 'bash .ci/test'):
        assert command in README
        assert (REPO_ROOT / command.split()[1]).is_file()
    assert 'bash .ci/test' in (REPO_ROOT / '.ci' / 'run').read_text()


def test_a_new_user_finds_what_a_real_robot_needs() -> None:
    checklist = {
        'the MoveIt Servo command-type switch to TWIST':
            'ros2 service call /servo_node/switch_command_type moveit_msgs/srv/ServoCommandType '
            '"{command_type: 1}"',
        "Servo's twist input": 'cmd_twist:=/servo_node/delta_twist_cmds',
        'the ros2_control activation': 'ros2 control switch_controllers',
        'the forward velocity controller': '--activate forward_velocity_controller',
        'joint space': 'space:=joint',
        'the joint velocity output': 'output:=joint_velocity',
        'TF input': 'pose_source:=tf',
        'the TF base frame': 'base_frame:=',
        'the TF end-effector frame': 'ee_frame:=',
        'that the venv has no ros2 command line': 'no `ros2` command line',
        'the stop behaviour': '## With a real robot',
    }
    missing = [what for what, text in checklist.items() if text not in README]
    assert not missing, f'README does not show {missing}'
    stops = _table('With a real robot')
    for reason in ('omega_exit', 'stale_pose', '~/reset'):
        assert reason in stops, reason


def test_the_readme_links_every_page_of_doc() -> None:
    linked = set(re.findall(r'\]\((doc/[\w.-]+\.md)(?:#[^)]*)?\)', README))
    pages = {f'doc/{page.name}' for page in (REPO_ROOT / 'doc').glob('*.md')}
    assert pages <= linked, f'README links no {sorted(pages - linked)}'


def test_the_first_parameters_have_their_defaults() -> None:
    configs = {node: yaml.safe_load((REPO_ROOT / 'config' / f'{node}.yaml').read_text())
               for node in ('trainer', 'generator')}
    defaults = {node: next(iter(config.values()))['ros__parameters']
                for node, config in configs.items()}
    rows = re.findall(r'^\| (trainer|generator) \| (`[^|]+`) \| `([^`]*)` \|',
                      _table('The parameters you set first'), flags=re.MULTILINE)
    assert len(rows) >= 10, rows
    for node, names, default in rows:
        for name in re.findall(r'`(\w+)`', names):
            assert name in defaults[node], f'{node} has no parameter {name}'
            assert yaml.safe_load(default) == defaults[node][name], (
                f'README gives {node} {name} = {default}, config/{node}.yaml '
                f'{defaults[node][name]!r}')


def test_the_interface_rows_are_those_of_the_full_table() -> None:
    """Every README row is a row of doc/runtime.md's table (which test_interface_tables.py
    compares with the running node), with the same types."""
    def rows(text: str) -> dict[str, str]:
        found = {}
        for names, types in re.findall(r'^\| (`[^|]+`) \| ([^|]+) \| (?:in|out|in \+ out|service|'
                                       r'action) \|', text, flags=re.MULTILINE):
            names_list = re.findall(r'`([^`]+)`', names)
            types_list = [t.strip() for t in types.split(',')]
            if len(types_list) == 1:
                types_list *= len(names_list)
            found.update(zip(names_list, types_list, strict=True))
        return found
    full = rows((REPO_ROOT / 'doc' / 'runtime.md').read_text())
    short = rows(_table('Interfaces'))
    assert len(short) >= 15, short
    for name, type_name in short.items():
        assert name in full, f'README interface {name} is not in doc/runtime.md'
        assert full[name] == type_name, (name, type_name, full[name])
