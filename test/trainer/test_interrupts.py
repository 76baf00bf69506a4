"""Interrupts during a training run: raised once, held over file operations, ignored once committed.

Each case runs in a fresh interpreter (the handler's state is per process, as in the trainer)
that installs :func:`stable_vf_ros.trainer.interrupts.handler` and sends itself real signals.
"""

from __future__ import annotations

import pathlib
import subprocess
import sys
import textwrap

import pytest
from conftest import REPO_ROOT

PRELUDE = '''
import os, pathlib, signal, sys
from stable_vf_ros.trainer import interrupts
for number in (signal.SIGINT, signal.SIGTERM):
    signal.signal(number, interrupts.handler)
'''


def run_case(code: str) -> list[str]:
    """Run ``code`` after PRELUDE in a new interpreter; return its printed lines."""
    result = subprocess.run([sys.executable, '-c', PRELUDE + textwrap.dedent(code)],
                            cwd=REPO_ROOT, capture_output=True, text=True, timeout=60,
                            check=False)
    assert result.returncode == 0, result.stdout + result.stderr
    return result.stdout.split()


def test_the_first_interrupt_raises_and_later_ones_are_ignored() -> None:
    assert run_case('''
        try:
            signal.raise_signal(signal.SIGTERM)
            print('not-raised')
        except KeyboardInterrupt:
            print('raised')
        signal.raise_signal(signal.SIGINT)  # while cleaning up: ignored
        print('ignored')
    ''') == ['raised', 'ignored']


def test_an_interrupt_inside_held_waits_for_the_end_of_the_outermost_block() -> None:
    assert run_case('''
        try:
            with interrupts.held():
                with interrupts.held():
                    signal.raise_signal(signal.SIGINT)
                    print('inner-done')
                print('outer-done')
        except KeyboardInterrupt:
            print('raised')
    ''') == ['inner-done', 'outer-done', 'raised']


def test_after_finish_every_interrupt_is_ignored() -> None:
    assert run_case('''
        with interrupts.held():
            signal.raise_signal(signal.SIGINT)  # held ...
            interrupts.finish()  # ... and then dropped: the work is committed
        signal.raise_signal(signal.SIGINT)
        signal.raise_signal(signal.SIGTERM)
        print('finished')
    ''') == ['finished']


OUTPUT_SET = '''
from stable_vf_ros.trainer import outputs
from stable_vf_ros.trainer.data import OutputPaths
out = pathlib.Path(sys.argv[1])
paths = OutputPaths(model=out / 'model.json', report=out / 'model_report.yaml', plot=None)
at = sys.argv[2]
real_step = outputs._step
def step(number):
    if at == f'step {number}':
        signal.raise_signal(signal.SIGINT)
    real_step(number)
outputs._step = step
try:
    with outputs.output_set(paths, overwrite=True) as staged:
        for target, temporary in staged.items():
            temporary.write_text('new')
            if at == 'staging':
                signal.raise_signal(signal.SIGINT)
    print('committed')
except KeyboardInterrupt:
    print('interrupted')
'''


@pytest.mark.parametrize('at', ['staging', 'step 1', 'step 3', 'step 4', 'step 5'])
def test_the_output_set_is_all_old_when_interrupted_and_all_new_once_committing(
        tmp_path: pathlib.Path, at: str) -> None:
    """While staging: KeyboardInterrupt, the old set kept and no staging directory left. From
    the commit's first step on: the signal is ignored and the new set is written."""
    for name in ('model.json', 'model_report.yaml'):
        (tmp_path / name).write_text('old')
    result = subprocess.run(
        [sys.executable, '-c', PRELUDE + OUTPUT_SET, str(tmp_path), at], cwd=REPO_ROOT,
        capture_output=True, text=True, timeout=60, check=False)
    assert result.returncode == 0, result.stdout + result.stderr
    expected = 'interrupted' if at == 'staging' else 'committed'
    assert result.stdout.split() == [expected], result.stdout + result.stderr
    texts = {path.name: path.read_text() for path in tmp_path.iterdir()}
    assert texts == dict.fromkeys(('model.json', 'model_report.yaml'),
                                  'old' if at == 'staging' else 'new')
