"""The trainer's output set (model, YAML report, PNG): committed together, or not at all.

Protocol
--------
1. **Stage**: every output is written under a staging directory beside its target
   (``.stable_vf.<model name>.set/`` in each output directory) and flushed to disk.
2. **Back up**: existing outputs are hard-linked into the staging directory (``overwrite``).
3. **Commit point**: a ``COMMIT`` journal naming every rename is written and flushed. Before it,
   the previous set is untouched.
4. **Rename** the report, the PNG and, last, the model into place (one ``rename`` each).
5. **Clean**: the staging directories are removed.

A failure raised during step 4 puts the previous files back from the backups. A run *killed*
before step 3 leaves only staging directories; one killed during step 4 leaves a journal.
:func:`recover` (run by every trainer start, before any recording is read) rolls a journal
forward and removes every leftover, so after it the outputs are all old or all new. Readers of
the model (the generator) never see a half-written file: each file is renamed in one step.
"""

from __future__ import annotations

import contextlib
import json
import os
import pathlib
import shutil
import signal
from collections.abc import Iterator

from stable_vf_ros.core.files import STAGING_PREFIX, file_mode, fsync_directory, fsync_tree
from stable_vf_ros.trainer import interrupts
from stable_vf_ros.trainer.data import OutputPaths

JOURNAL = 'COMMIT'
SET_SUFFIX = '.set'
#: Fault injection for the kill test: SIGKILL this process right before commit step N.
KILL_AT_STEP_VARIABLE = 'STABLE_VF_ROS_TEST_KILL_AT_STEP'


class OutputError(ValueError):
    """An output cannot be written (the message names the path)."""


def _staging_dir(directory: pathlib.Path, model: pathlib.Path) -> pathlib.Path:
    return directory / f'{STAGING_PREFIX}{model.name}{SET_SUFFIX}'


def _step(number: int) -> None:
    """Commit step ``number`` begins (the kill test stops the process here)."""
    if os.environ.get(KILL_AT_STEP_VARIABLE) == str(number):
        os.kill(os.getpid(), signal.SIGKILL)


def check_writable(paths: OutputPaths) -> None:
    """Fail now, not after training, when an output directory cannot be written.

    Raises
    ------
    OutputError
        Naming the directory.
    """
    for directory in {path.parent for path in paths.all()}:
        probe = directory / f'{STAGING_PREFIX}probe.{os.getpid()}'
        try:
            with interrupts.held():  # never leave the probe behind
                probe.mkdir()
                probe.rmdir()
        except OSError as error:
            raise OutputError(f'output directory {directory} is not writable: '
                              f'{error.strerror or error}') from None


def recover(paths: OutputPaths) -> list[str]:
    """Finish or undo what a killed run left for these outputs; return what was done.

    A staging directory with a journal is rolled forward (its renames are completed, so the
    new set wins); one without is removed (the previous set was never touched). An interrupt
    waits until this is done.
    """
    with interrupts.held():
        return _recover(paths)


def _recover(paths: OutputPaths) -> list[str]:
    done: list[str] = []
    directories = sorted({path.parent for path in paths.all()})
    stages = [_staging_dir(directory, paths.model) for directory in directories]
    journal = next((stage / JOURNAL for stage in stages if (stage / JOURNAL).is_file()), None)
    if journal is not None:
        try:
            renames = json.loads(journal.read_text(encoding='utf-8'))
        except (OSError, ValueError):
            renames = []
        moved = 0
        for source, target in renames:
            if pathlib.Path(source).exists():
                os.replace(source, target)
                moved += 1
        if moved:
            done.append(f'completed the output set of {paths.model} that an interrupted run '
                        f'had committed ({moved} file(s) moved into place)')
    for stage in stages:
        if stage.exists():
            shutil.rmtree(stage, ignore_errors=True)
            done.append(f'removed {stage}, left by an interrupted run')
    return done


@contextlib.contextmanager
def output_set(paths: OutputPaths, *, overwrite: bool
               ) -> Iterator[dict[pathlib.Path, pathlib.Path]]:
    """Yield a staging path for every output; commit them as a set when the block ends.

    If the commit fails in this process (an exception), what was already renamed is put back
    as it was, so the previous set stays whole; if the process is killed during the renames,
    the next run completes them (:func:`recover`).

    Interrupts (:mod:`~stable_vf_ros.trainer.interrupts`): only the writing into the staging
    paths (the block) can be interrupted. Making and removing the staging directories and
    putting the previous set back wait for their end; an interrupt during the commit (journal
    and renames) is ignored, as is any later one: the set is written, the run ends normally.

    Parameters
    ----------
    paths : OutputPaths
        The targets.
    overwrite : bool
        Replace existing outputs; otherwise an output that exists (or appears meanwhile) is
        an error and nothing is replaced.

    Yields
    ------
    dict
        Target path -> where to write it.

    Raises
    ------
    OutputError
        An output exists without ``overwrite``.
    """
    stages: dict[pathlib.Path, pathlib.Path] = {}
    # Model last: it is what the generator reads.
    order = [path for path in paths.all() if path != paths.model] + [paths.model]
    backups: dict[pathlib.Path, pathlib.Path | None] = {}
    placed: list[pathlib.Path] = []
    try:
        with interrupts.held():  # a staging directory is made and known, or not made
            for path in order:
                stage = _staging_dir(path.parent, paths.model)
                if stage not in stages.values():
                    try:
                        stage.mkdir()
                    except FileExistsError:
                        raise OutputError(f'{stage} exists: another trainer is writing '
                                          f'{paths.model} right now') from None
                stages[path] = stage
        staged = {path: stages[path] / path.name for path in order}
        yield staged
        with interrupts.held():
            _commit(paths, order, stages, staged, backups, placed, overwrite=overwrite)
    except BaseException:
        with interrupts.held():
            for path in placed:  # undo in this process: the previous set comes back whole
                backup = backups.get(path)
                if backup is not None:
                    os.replace(backup, path)
                else:
                    path.unlink(missing_ok=True)
        raise
    finally:
        with interrupts.held():
            for stage in set(stages.values()):
                shutil.rmtree(stage, ignore_errors=True)


def _commit(paths: OutputPaths, order: list[pathlib.Path],
            stages: dict[pathlib.Path, pathlib.Path], staged: dict[pathlib.Path, pathlib.Path],
            backups: dict[pathlib.Path, pathlib.Path | None], placed: list[pathlib.Path], *,
            overwrite: bool) -> None:
    """Run steps 1-4 of the protocol, recording what to undo in ``backups`` and ``placed``.

    The staged outputs are complete: the commit runs to its end, and an interrupt from now on
    is ignored (:func:`interrupts.finish`), as a run killed after the journal is completed by
    the next one. A failure still puts the previous set back (the caller undoes ``placed``).
    """
    interrupts.finish()
    _step(1)
    mode = file_mode()
    for temporary in staged.values():
        os.chmod(temporary, mode)  # the permissions open() would have given
        fsync_tree(temporary)
    _step(2)
    for path in order:
        backups[path] = None
        if os.path.lexists(path):
            if not overwrite:
                raise OutputError(f'{path} appeared while training; not replaced '
                                  '(overwrite is false)')
            previous = stages[path] / f'previous.{path.name}'
            # The previous file (a symlink itself, not its target), kept until the set is
            # complete.
            os.link(path, previous, follow_symlinks=False)
            backups[path] = previous
    journal = stages[paths.model] / JOURNAL
    journal.write_text(json.dumps([[str(staged[path]), str(path)] for path in order]),
                       encoding='utf-8')
    fsync_tree(journal)
    fsync_directory(journal.parent)
    for number, path in enumerate(order, start=3):
        _step(number)
        if overwrite:
            os.replace(staged[path], path)
        else:
            try:
                os.link(staged[path], path)  # fails instead of clobbering a new file
            except FileExistsError:
                raise OutputError(f'{path} appeared while training; not replaced '
                                  '(overwrite is false)') from None
            os.unlink(staged[path])
        placed.append(path)
    for directory in {path.parent for path in order}:
        fsync_directory(directory)
    _step(3 + len(order))


__all__ = ['KILL_AT_STEP_VARIABLE', 'OutputError', 'check_writable', 'output_set', 'recover']
