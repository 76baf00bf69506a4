"""The one atomic writer and the one JSON converter."""

from __future__ import annotations

import math
import pathlib

import numpy as np
import pytest

from stable_vf_ros.core.files import StagedPath, staged_path, to_plain, write_text_atomically


def test_a_staged_file_appears_only_complete(tmp_path: pathlib.Path) -> None:
    target = tmp_path / 'out.txt'
    staged = StagedPath(target)
    staged.temp.write_text('half')
    assert not target.exists()
    assert staged.commit() == target and target.read_text() == 'half'
    assert sorted(p.name for p in tmp_path.iterdir()) == ['out.txt']


def test_a_failure_leaves_nothing_and_the_old_file_intact(tmp_path: pathlib.Path) -> None:
    target = tmp_path / 'out.txt'
    target.write_text('old')
    with pytest.raises(RuntimeError), staged_path(target, overwrite=True) as temp:
        temp.write_text('new')
        raise RuntimeError('boom')
    assert target.read_text() == 'old'
    assert sorted(p.name for p in tmp_path.iterdir()) == ['out.txt']


def test_without_overwrite_nothing_is_ever_replaced(tmp_path: pathlib.Path) -> None:
    target = tmp_path / 'out.txt'
    target.write_text('theirs')
    with pytest.raises(FileExistsError):
        write_text_atomically(target, 'mine')
    target.unlink()
    staged = StagedPath(target)
    target.write_text('appeared meanwhile')
    staged.temp.write_text('mine')
    with pytest.raises(FileExistsError, match='appeared meanwhile'):
        staged.commit()
    assert target.read_text() == 'appeared meanwhile'
    assert sorted(p.name for p in tmp_path.iterdir()) == ['out.txt']


def test_a_staged_directory_replaces_the_old_tree(tmp_path: pathlib.Path) -> None:
    target = tmp_path / 'bag'
    target.mkdir()
    (target / 'old.mcap').write_text('old')
    with staged_path(target, overwrite=True, directory=True) as temp:
        temp.mkdir()
        (temp / 'new.mcap').write_text('new')
    assert [p.name for p in target.iterdir()] == ['new.mcap']
    assert sorted(p.name for p in tmp_path.iterdir()) == ['bag']


def test_to_plain_writes_non_finite_floats_as_null() -> None:
    value = {'a': np.array([1.0, np.nan]), 'b': (np.int64(3), np.bool_(True)),
             'c': math.inf, 4: np.float32(0.5)}
    assert to_plain(value) == {'a': [1.0, None], 'b': [3, True], 'c': None, '4': 0.5}
