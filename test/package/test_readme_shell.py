"""The README's shell blocks run as written.

Every fenced block of the README is preceded by an HTML comment that says what this test does with
it: ``<!-- docs-test: run -->`` runs it, ``<!-- docs-test: skip (reason) -->`` skips it and says
why (a fresh-machine command that CI runs itself, a real robot, a ROS install). A block with
neither fails the test. The blocks to run run in order, each in a fresh bash with ``set -e``, in
one temporary directory, with ``ros2 run stable_vf_ros X`` mapped to the installed executable
(what ``ros2 run`` executes) and this test process's loopback DDS settings.
"""

from __future__ import annotations

import os
import pathlib
import re
import signal
import subprocess
from dataclasses import dataclass

import pytest
from conftest import REPO_ROOT, install_prefix, ros_env

README = REPO_ROOT / 'README.md'
FENCE = re.compile(r'^```(\w*)\n(.*?)^```\n', flags=re.MULTILINE | re.DOTALL)
MARK = re.compile(r'<!-- docs-test: (run|skip \((?P<reason>[^)]+)\)) -->\n$')
ROS2_RUN = re.compile(r'\bros2 run stable_vf_ros (\w+)')
SHELLS = ('bash', 'sh', 'shell')
#: Longest a block may take (a hang, not a slow machine: about 15 s each idle here), s.
BLOCK_TIMEOUT_S = 180.0


@dataclass(frozen=True)
class Block:
    language: str
    text: str
    action: str  # 'run', 'skip' or '' (unmarked)
    reason: str
    line: int


def blocks(text: str) -> list[Block]:
    found = []
    for match in FENCE.finditer(text):
        before = text[:match.start()].rstrip('\n') + '\n'
        last = before.splitlines()[-1] + '\n' if before.strip() else ''
        mark = MARK.search(last)
        action = '' if mark is None else mark.group(1).split()[0]
        reason = '' if mark is None else (mark.group('reason') or '')
        found.append(Block(match.group(1), match.group(2), action, reason,
                           text[:match.start()].count('\n') + 1))
    return found


def mapped(script: str) -> str:
    """The block with ``ros2 run stable_vf_ros X`` replaced by the installed executable."""
    lib = install_prefix() / 'stable_vf_ros' / 'lib' / 'stable_vf_ros'
    return ROS2_RUN.sub(lambda match: str(lib / match.group(1)), script)


def test_every_block_is_run_or_skipped_with_a_reason() -> None:
    found = blocks(README.read_text())
    assert found, 'no fenced blocks found in the README'
    for block in found:
        assert block.action, (f'README line {block.line}: a ```{block.language} block without '
                              '<!-- docs-test: run --> or <!-- docs-test: skip (reason) --> '
                              'before it')
        if block.action == 'run':
            assert block.language in SHELLS, f'README line {block.line}: only shell blocks run'
            leftover = re.findall(r'\bros2 \w+', mapped(block.text))
            assert not leftover, (f'README line {block.line}: {leftover} cannot run here: skip '
                                  'the block with a reason')
    assert {block.action for block in found} == {'run', 'skip'}
    skipped = [block for block in found if block.action == 'skip']
    assert any('bash .ci/test' in block.text for block in skipped), (
        'the fresh-machine block must be skipped: it would run the suite from inside it')


def _run(script: str, cwd: pathlib.Path) -> subprocess.CompletedProcess[str]:
    with subprocess.Popen(['bash', '-e', '-c', script], cwd=cwd, env=ros_env(),
                          stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                          start_new_session=True) as process:
        try:
            output, _ = process.communicate(timeout=BLOCK_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            os.killpg(process.pid, signal.SIGKILL)
            output, _ = process.communicate()
            pytest.fail(f'timed out after {BLOCK_TIMEOUT_S} s:\n{script}\n{output[-3000:]}')
        finally:
            # nothing the block started in the background outlives it
            try:
                os.killpg(process.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
    return subprocess.CompletedProcess(script, process.returncode, output, '')


def test_the_blocks_run_as_written(tmp_path: pathlib.Path) -> None:
    to_run = [block for block in blocks(README.read_text()) if block.action == 'run']
    assert len(to_run) >= 2, 'the quick starts (task and joint space) run'
    for block in to_run:
        result = _run(mapped(block.text), tmp_path)
        assert result.returncode == 0, (f'README line {block.line} failed (exit '
                                        f'{result.returncode}):\n{block.text}\n'
                                        f'{result.stdout[-4000:]}')
    for expected in ('model.json', 'model_report.yaml', 'commands.mcap', 'joint_model.json'):
        assert (tmp_path / expected).is_file(), expected
