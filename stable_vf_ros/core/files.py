"""The one atomic writer and the one JSON converter of the package.

Every file the package writes (model files, reports, MCAP recordings, example bags) goes
through :class:`StagedPath`: it is written under a hidden temporary name beside its target,
flushed to disk, and only then moved into place with one rename. A reader never sees a
half-written output, a failure leaves nothing behind, and without ``overwrite`` an existing
file is never replaced (not even one that appeared while the output was being written).

:func:`to_plain` turns numpy values into plain JSON/YAML types. Convention: non-finite
floats become ``None`` (JSON ``null``), the only non-number JSON can carry.
"""

from __future__ import annotations

import contextlib
import math
import os
import pathlib
import shutil
import tempfile
from collections.abc import Iterator
from typing import Any

import numpy as np

STAGING_PREFIX = '.stable_vf.'
"""Prefix of every temporary name: leftovers of killed runs are recognisable by it."""


def to_plain(value: Any) -> Any:
    """Convert numpy scalars/arrays and tuples to plain JSON-able values.

    Parameters
    ----------
    value : Any
        Nested dicts, lists, tuples, numpy arrays and scalars, str, None.

    Returns
    -------
    Any
        The same structure of dict, list, bool, int, float, str and None; non-finite floats
        become None, keys become str, unknown objects their ``str``.
    """
    if isinstance(value, dict):
        return {str(key): to_plain(item) for key, item in value.items()}
    if isinstance(value, list | tuple):
        return [to_plain(item) for item in value]
    if isinstance(value, np.ndarray):
        if value.dtype.kind in 'biu' or (value.dtype.kind == 'f' and np.all(np.isfinite(value))):
            return value.tolist()  # already plain (bool, int, finite float): no walk per entry
        return to_plain(value.tolist())
    if isinstance(value, bool | np.bool_):
        return bool(value)
    if isinstance(value, int | np.integer):
        return int(value)
    if isinstance(value, float | np.floating):
        number = float(value)
        return number if math.isfinite(number) else None
    if value is None or isinstance(value, str):
        return value
    return str(value)


def file_mode() -> int:
    """Return the mode a new file gets from ``open`` under the current umask."""
    umask = os.umask(0)
    os.umask(umask)
    return 0o666 & ~umask


def fsync_tree(path: pathlib.Path) -> None:
    """Flush a file, or every file of a directory tree, to disk."""
    targets = [path] if path.is_file() else [p for p in path.rglob('*') if p.is_file()]
    for target in targets:
        with open(target, 'rb') as stream:
            os.fsync(stream.fileno())


def fsync_directory(path: pathlib.Path) -> None:
    """Make a rename in ``path`` durable (best effort: not every file system allows it)."""
    with contextlib.suppress(OSError):
        descriptor = os.open(path, os.O_RDONLY)
        try:
            os.fsync(descriptor)
        finally:
            os.close(descriptor)


def refuse_dangling_symlink(path: str | os.PathLike[str]) -> None:
    """Refuse an output path that is a symlink to nothing, whatever ``overwrite`` says.

    Writing there would replace the link (or fail only at commit time); a link to nowhere is
    most likely a mistake (a disk not mounted, a directory moved), and the link is the user's.

    Raises
    ------
    FileExistsError
        Naming the path and where it points.
    """
    if os.path.islink(path) and not os.path.exists(path):
        raise FileExistsError(f'{path} is a dangling symlink (to {os.readlink(path)}); not '
                              'replaced: remove it or choose another output')


class StagedPath:
    """A temporary path beside ``target`` that becomes ``target`` on :meth:`commit`.

    Parameters
    ----------
    target : path
        The output file (or directory, with ``directory``).
    overwrite : bool
        Replace an existing ``target`` on commit; otherwise an existing target is an error,
        now and at commit time.
    directory : bool
        Stage a directory (e.g. a rosbag2 bag) instead of a file.

    Raises
    ------
    FileExistsError
        ``target`` exists and ``overwrite`` is false, or it is a dangling symlink. A symlink
        that is replaced (``overwrite``) is replaced itself; its target is left as it is.
    FileNotFoundError
        The directory of ``target`` does not exist.

    Attributes
    ----------
    target : pathlib.Path
        Where the output goes.
    temp : pathlib.Path
        Where to write it meanwhile (an empty file, or a directory path that does not exist
        yet, inside a private staging directory).
    """

    def __init__(self, target: str | os.PathLike[str], *, overwrite: bool = False,
                 directory: bool = False) -> None:
        self.target = pathlib.Path(target)
        self.overwrite = overwrite
        self.directory = directory
        parent = self.target.parent
        if not parent.is_dir():
            raise FileNotFoundError(f'{parent}: output directory does not exist')
        refuse_dangling_symlink(self.target)
        if os.path.lexists(self.target) and not overwrite:
            raise FileExistsError(f'{self.target} exists (overwrite is false)')
        self._staging = pathlib.Path(tempfile.mkdtemp(
            prefix=f'{STAGING_PREFIX}{self.target.name}.', dir=parent))
        self.temp = self._staging / self.target.name
        if not directory:
            self.temp.touch(mode=0o600)
        self._done = False

    def commit(self) -> pathlib.Path:
        """Flush the staged output to disk and move it into place; return the target."""
        if self._done:
            raise RuntimeError(f'{self.target}: staged output already committed or aborted')
        try:
            if not self.directory:
                os.chmod(self.temp, file_mode())  # the permissions open() would have given
            fsync_tree(self.temp)
            if self.directory:
                self._commit_directory()
            elif self.overwrite:
                os.replace(self.temp, self.target)
            else:
                try:
                    os.link(self.temp, self.target)  # fails instead of clobbering a new file
                except FileExistsError:
                    raise FileExistsError(
                        f'{self.target} appeared meanwhile; not replaced (overwrite is false)'
                    ) from None
            fsync_directory(self.target.parent)
        finally:
            self.abort()
        return self.target

    def _commit_directory(self) -> None:
        if os.path.lexists(self.target):
            if not self.overwrite:
                raise FileExistsError(
                    f'{self.target} appeared meanwhile; not replaced (overwrite is false)')
            # Two renames: the old tree moves into the staging directory (removed below).
            os.rename(self.target, self._staging / 'replaced')
        os.rename(self.temp, self.target)

    def abort(self) -> None:
        """Remove everything staged (idempotent); the target is left as it is."""
        self._done = True
        shutil.rmtree(self._staging, ignore_errors=True)


@contextlib.contextmanager
def staged_path(target: str | os.PathLike[str], *, overwrite: bool = False,
                directory: bool = False) -> Iterator[pathlib.Path]:
    """Yield :attr:`StagedPath.temp`; commit when the block ends, abort when it raises.

    Parameters
    ----------
    target : path
        See :class:`StagedPath`.
    overwrite, directory : bool
        See :class:`StagedPath`.

    Yields
    ------
    pathlib.Path
        The path to write.
    """
    staged = StagedPath(target, overwrite=overwrite, directory=directory)
    try:
        yield staged.temp
    except BaseException:
        staged.abort()
        raise
    staged.commit()


def write_text_atomically(target: str | os.PathLike[str], text: str, *,
                          overwrite: bool = False) -> pathlib.Path:
    """Write ``text`` (UTF-8) to ``target`` through :func:`staged_path`; return the target."""
    with staged_path(target, overwrite=overwrite) as temp:
        temp.write_text(text, encoding='utf-8')
    return pathlib.Path(target)


__all__ = ['STAGING_PREFIX', 'StagedPath', 'file_mode', 'fsync_directory', 'fsync_tree',
           'refuse_dangling_symlink', 'staged_path', 'to_plain', 'write_text_atomically']
