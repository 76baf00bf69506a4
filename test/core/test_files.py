"""The one atomic writer and the one JSON converter."""

from __future__ import annotations

import math
import os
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


def test_a_dangling_symlink_is_refused_even_with_overwrite(tmp_path: pathlib.Path) -> None:
    for name, directory in (('out.txt', False), ('bag', True)):
        link = tmp_path / name
        link.symlink_to(tmp_path / f'missing_{name}')
        for overwrite in (False, True):
            with pytest.raises(FileExistsError, match=f'{name} is a dangling symlink .*missing'):
                StagedPath(link, overwrite=overwrite, directory=directory)
        assert os.readlink(link) == str(tmp_path / f'missing_{name}')
    assert sorted(p.name for p in tmp_path.iterdir()) == ['bag', 'out.txt']


def test_a_live_symlink_is_kept_without_overwrite_and_replaced_itself_with_it(
        tmp_path: pathlib.Path) -> None:
    """The link is the output: overwrite replaces the link, never what it points to."""
    theirs = tmp_path / 'theirs.txt'
    theirs.write_text('theirs')
    (tmp_path / 'theirs_bag').mkdir()
    (tmp_path / 'theirs_bag' / 'old.mcap').write_text('old')
    link, bag_link = tmp_path / 'out.txt', tmp_path / 'bag'
    link.symlink_to(theirs)
    bag_link.symlink_to(tmp_path / 'theirs_bag')
    with pytest.raises(FileExistsError, match=r'out\.txt exists'):
        write_text_atomically(link, 'mine')
    with pytest.raises(FileExistsError, match='bag exists'):
        StagedPath(bag_link, directory=True)
    assert link.is_symlink() and bag_link.is_symlink()
    write_text_atomically(link, 'mine', overwrite=True)
    with staged_path(bag_link, overwrite=True, directory=True) as temp:
        temp.mkdir()
        (temp / 'new.mcap').write_text('new')
    assert not link.is_symlink() and link.read_text() == 'mine'
    assert not bag_link.is_symlink() and [p.name for p in bag_link.iterdir()] == ['new.mcap']
    assert theirs.read_text() == 'theirs'
    assert [p.name for p in (tmp_path / 'theirs_bag').iterdir()] == ['old.mcap']
    assert sorted(p.name for p in tmp_path.iterdir()) == ['bag', 'out.txt', 'theirs.txt',
                                                          'theirs_bag']


def test_to_plain_writes_non_finite_floats_as_null() -> None:
    value = {'a': np.array([1.0, np.nan]), 'b': (np.int64(3), np.bool_(True)),
             'c': math.inf, 4: np.float32(0.5)}
    assert to_plain(value) == {'a': [1.0, None], 'b': [3, True], 'c': None, '4': 0.5}
