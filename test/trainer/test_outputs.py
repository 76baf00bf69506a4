"""The trainer's output set: all old or all new, at every step of the commit, even if killed."""

from __future__ import annotations

import os
import pathlib
import signal
import subprocess
import sys
import textwrap

import pytest
from conftest import REPO_ROOT

from stable_vf_ros.trainer import outputs
from stable_vf_ros.trainer.data import OutputPaths

OLD = {'model.json': 'old model', 'model_report.yaml': 'old report',
       'model_report.png': 'old png'}
NEW = {name: text.replace('old', 'new') for name, text in OLD.items()}


def output_paths(directory: pathlib.Path) -> OutputPaths:
    return OutputPaths(model=directory / 'model.json', report=directory / 'model_report.yaml',
                       plot=directory / 'model_report.png')


def contents(directory: pathlib.Path) -> dict[str, str]:
    return {path.name: path.read_text() for path in sorted(directory.iterdir())}


def write_set(paths: OutputPaths, texts: dict[str, str], *, overwrite: bool) -> None:
    with outputs.output_set(paths, overwrite=overwrite) as staged:
        for target, temporary in staged.items():
            temporary.write_text(texts[target.name])


def test_a_new_set_appears_whole_and_leaves_nothing_else(tmp_path: pathlib.Path) -> None:
    write_set(output_paths(tmp_path), NEW, overwrite=False)
    assert contents(tmp_path) == NEW
    write_set(output_paths(tmp_path), OLD, overwrite=True)
    assert contents(tmp_path) == OLD


def test_a_failure_before_the_commit_leaves_the_previous_set(tmp_path: pathlib.Path) -> None:
    for name, text in OLD.items():
        (tmp_path / name).write_text(text)
    with pytest.raises(RuntimeError, match='plot failed'), \
            outputs.output_set(output_paths(tmp_path), overwrite=True) as staged:
        staged[tmp_path / 'model.json'].write_text('new model')
        raise RuntimeError('plot failed')
    assert contents(tmp_path) == OLD


def test_a_failure_during_the_renames_puts_the_previous_set_back(
        tmp_path: pathlib.Path, monkeypatch: pytest.MonkeyPatch) -> None:
    for name, text in OLD.items():
        (tmp_path / name).write_text(text)
    real_replace = os.replace
    calls: list[object] = []

    def replace_then_fail(source: object, target: object) -> None:
        calls.append(target)
        if len(calls) == 2:  # the report is already in place when the PNG fails
            raise OSError('disk full')
        real_replace(source, target)  # type: ignore[arg-type]

    monkeypatch.setattr(outputs.os, 'replace', replace_then_fail)
    with pytest.raises(OSError, match='disk full'):
        write_set(output_paths(tmp_path), NEW, overwrite=True)
    monkeypatch.undo()
    assert contents(tmp_path) == OLD


def test_a_failed_overwrite_puts_a_symlinked_output_back_as_the_link(
        tmp_path: pathlib.Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The backup is the link itself: undoing restores the link, and its target is untouched."""
    out, theirs = tmp_path / 'out', tmp_path / 'theirs'
    out.mkdir()
    theirs.mkdir()
    for name, text in OLD.items():
        (theirs / name).write_text(text)
        (out / name).symlink_to(theirs / name)
    real_replace = os.replace
    calls: list[object] = []

    def replace_then_fail(source: object, target: object) -> None:
        calls.append(target)
        if len(calls) == 3:  # report and PNG are in place when the model fails
            raise OSError('disk full')
        real_replace(source, target)  # type: ignore[arg-type]

    monkeypatch.setattr(outputs.os, 'replace', replace_then_fail)
    with pytest.raises(OSError, match='disk full'):
        write_set(output_paths(out), NEW, overwrite=True)
    monkeypatch.undo()
    assert {p.name: os.readlink(p) for p in out.iterdir()} == {
        name: str(theirs / name) for name in OLD}
    assert contents(theirs) == OLD
    write_set(output_paths(out), NEW, overwrite=True)  # the links are replaced, not followed
    assert not any(p.is_symlink() for p in out.iterdir())
    assert contents(out) == NEW and contents(theirs) == OLD


def test_without_overwrite_nothing_is_replaced(tmp_path: pathlib.Path) -> None:
    (tmp_path / 'model_report.yaml').write_text('theirs')
    with pytest.raises(outputs.OutputError, match='appeared while training'):
        write_set(output_paths(tmp_path), NEW, overwrite=False)
    assert contents(tmp_path) == {'model_report.yaml': 'theirs'}


def test_an_unwritable_directory_is_found_before_any_work() -> None:
    with pytest.raises(outputs.OutputError, match='/sys is not writable'):
        outputs.check_writable(output_paths(pathlib.Path('/sys')))


KILLED_WRITER = textwrap.dedent('''
    import pathlib, sys
    sys.path[:0] = [{root!r}, {test!r}, {test!r} + '/..']
    from test_outputs import NEW, output_paths, write_set
    write_set(output_paths(pathlib.Path(sys.argv[1])), NEW, overwrite=True)
''')


@pytest.mark.parametrize('step', range(1, 7))
def test_killed_at_any_commit_step_the_next_run_finds_all_old_or_all_new(
        tmp_path: pathlib.Path, step: int) -> None:
    for name, text in OLD.items():
        (tmp_path / name).write_text(text)
    script = KILLED_WRITER.format(root=str(REPO_ROOT), test=str(pathlib.Path(__file__).parent))
    result = subprocess.run([sys.executable, '-c', script, str(tmp_path)],
                            env={**os.environ, outputs.KILL_AT_STEP_VARIABLE: str(step)},
                            capture_output=True, text=True, timeout=60, check=False)
    assert result.returncode == -signal.SIGKILL, result.stderr
    notes = outputs.recover(output_paths(tmp_path))  # what the next trainer run does first
    assert contents(tmp_path) in (OLD, NEW), (step, contents(tmp_path), notes)
    assert contents(tmp_path) == (OLD if step <= 2 else NEW)  # the journal is the point
    assert any('interrupted run' in note for note in notes)
    assert outputs.recover(output_paths(tmp_path)) == []  # nothing is left to recover
