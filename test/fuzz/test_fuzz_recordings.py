"""Fuzzing the recording readers: a damaged recording raises RecordingError naming the file, or
reads exactly the poses an independent reader finds in it (never silently fewer).

Small valid recordings (40 PoseStamped on /pose plus a String topic) are mutated: byte flips,
truncation, insertion, deletion, zeroed ranges, and, for MCAP and ROS 1 bags, flips and 64-bit
field overwrites inside the records' headers and index fields. Both reading paths (``fast``
True / False) are checked against the independent readers of :mod:`independent_scan`, and
against each other. Long run (fresh random inputs; see ``fuzz_common``)::

    STABLE_VF_FUZZ_EXAMPLES=100000 python -m pytest test/fuzz -q -k mcap \\
        --hypothesis-show-statistics
"""

from __future__ import annotations

import atexit
import pathlib
import re
import shutil
import tempfile
from collections.abc import Callable

import numpy as np
import pytest
from bag_factory import (
    POSE_STAMPED,
    pose_records,
    ros1_typestore,
    ros2_typestore,
    stamps_at_rate,
    storage_file,
    string_records,
    write_bag,
)
from fuzz_common import fuzz_settings
from hypothesis import given
from hypothesis import strategies as st
from independent_scan import (
    mcap_messages,
    mcap_record_spans,
    ros1_messages,
    ros1_record_spans,
    sqlite_messages,
)
from mcap.writer import IndexType

from stable_vf_ros.recordings.reader import RecordingError, read_pose_track

N_POSES = 40
WORK = pathlib.Path(tempfile.mkdtemp(prefix='fuzz_recordings_'))
atexit.register(shutil.rmtree, WORK, ignore_errors=True)  # hypothesis reuses it across examples
DROPPED = (re.compile(r'dropped (\d+) exact duplicate'),
           re.compile(r'(\d+) messages repeat an earlier timestamp'),
           re.compile(r'dropped (\d+) pose\(s\) that jump away'))


def _records() -> list:
    stamps = stamps_at_rate(N_POSES, 50.0)
    positions = np.column_stack([0.004 * np.arange(N_POSES), 0.1 + 0.002 * np.arange(N_POSES),
                                 np.full(N_POSES, 0.3)])
    poses = pose_records(positions, stamps)
    return [*poses, *string_records('/chatter', [f'm{i}' for i in range(15)],
                                    start_s=stamps[0], rate_hz=20.0)]


def _write(name: str, storage: str, **options: object) -> pathlib.Path:
    return write_bag(WORK / name, _records(), storage=storage, **options)


ORIGINALS: dict[str, pathlib.Path] = {
    'mcap_zstd': _write('zstd.mcap', 'mcap', compression='zstd', chunk_size=600),
    'mcap_plain_chunks': _write('plain.mcap', 'mcap', chunk_size=600),
    'mcap_unchunked': _write('unchunked.mcap', 'mcap', mcap_options={'use_chunking': False}),
    'mcap_no_index': _write('noindex.mcap', 'mcap', chunk_size=600, mcap_options={
        'index_types': IndexType.NONE, 'repeat_channels': False}),
    'rosbag2_mcap': _write('rosbag2_mcap', 'rosbag2_mcap'),
    'db3': _write('bag.db3', 'db3'),
    'ros1': _write('bag.bag', 'ros1'),
}
MCAP_KINDS = ['mcap_zstd', 'mcap_plain_chunks', 'mcap_unchunked', 'mcap_no_index', 'rosbag2_mcap']


def _independent(kind: str, path: pathlib.Path) -> list[tuple[int, bytes]]:
    if kind == 'db3':
        return sqlite_messages(path, '/pose')
    if kind == 'ros1':
        return ros1_messages(path, '/pose')
    return mcap_messages(path, '/pose')


def _decode(kind: str, payload: bytes) -> tuple[float, ...]:
    if kind == 'ros1':
        msg = ros1_typestore().deserialize_ros1(payload, POSE_STAMPED)
    else:
        msg = ros2_typestore().deserialize_cdr(payload, POSE_STAMPED)
    position = msg.pose.position
    return (position.x, position.y, position.z)


def _spans(kind: str, blob: bytes) -> list[tuple[int, int]]:
    if kind == 'ros1':
        return ros1_record_spans(blob)
    if kind == 'db3':
        return []
    return mcap_record_spans(blob)


def _mutate(data: st.DataObject, kind: str, blob: bytes) -> bytes:
    out = bytearray(blob)
    spans = _spans(kind, blob)
    for _ in range(data.draw(st.integers(1, 3), label='edits')):
        ops = ['flip', 'truncate', 'insert', 'delete', 'zero'] + (['record', 'record', 'field']
                                                                   if spans else [])
        op = data.draw(st.sampled_from(ops), label='op')
        at = data.draw(st.integers(0, max(0, len(out) - 1)), label='at')
        if op == 'flip':
            if out:
                out[at] ^= data.draw(st.integers(1, 255), label='xor')
        elif op == 'truncate':
            del out[at:]
        elif op == 'insert':
            out[at:at] = data.draw(st.binary(min_size=1, max_size=24), label='bytes')
        elif op == 'delete':
            del out[at:at + data.draw(st.integers(1, 64), label='length')]
        elif op == 'zero':
            length = data.draw(st.integers(1, 64), label='length')
            out[at:at + length] = bytes(len(out[at:at + length]))
        else:
            start, length = data.draw(st.sampled_from(spans), label='record')
            offset = data.draw(st.integers(0, min(length, 80) - 1), label='offset')
            where = start + offset
            if where >= len(out):
                continue
            if op == 'record':
                out[where] ^= data.draw(st.integers(1, 255), label='xor')
            else:
                value = data.draw(st.one_of(st.integers(0, 2**64 - 1), st.integers(0, 4096)),
                                  label='u64')
                out[where:where + 8] = value.to_bytes(8, 'little')[:len(out[where:where + 8])]
    return bytes(out)


def _case(kind: str, blob: bytes) -> tuple[pathlib.Path, pathlib.Path]:
    """Write the mutated storage file; return (path to read, storage file)."""
    original = ORIGINALS[kind]
    case = WORK / f'case_{kind}'
    if case.is_dir():
        shutil.rmtree(case)
    elif case.exists():
        case.unlink()
    if original.is_dir():
        case.mkdir()
        shutil.copy(original / 'metadata.yaml', case / 'metadata.yaml')
        target = case / storage_file(original).name
    else:
        case = case.with_suffix(original.suffix)
        target = case
    target.write_bytes(blob)
    return case, target


def _noted_drops(notes: tuple[str, ...]) -> int:
    return sum(int(match.group(1)) for note in notes for pattern in DROPPED
               if (match := pattern.search(note)))


def _check(kind: str, blob: bytes) -> None:
    path, storage = _case(kind, blob)
    tracks = {}
    for fast in (True, False):
        try:
            tracks[fast] = read_pose_track(path, topic='/pose', fast=fast)
        except RecordingError as error:
            assert path.name in str(error) or storage.name in str(error), str(error)
    if len(tracks) == 2:
        np.testing.assert_array_equal(tracks[True].stamps, tracks[False].stamps)
        np.testing.assert_array_equal(tracks[True].positions, tracks[False].positions)
        np.testing.assert_array_equal(tracks[True].orientations, tracks[False].orientations)
    if not tracks:
        return
    try:
        found = _independent(kind, storage)
        decoded = [_decode(kind, payload) for _, payload in found]
    except Exception:  # the independent reader cannot judge this file
        found, decoded = None, None
    for fast, track in tracks.items():
        count = len(track) + _noted_drops(track.notes)
        if found is None:
            assert count == N_POSES, (fast, count, track.notes)
            continue
        assert count == len(found), (fast, count, len(found), track.notes)
        known = set(decoded)
        assert all(tuple(row) in known for row in track.positions.tolist()), fast


def _fuzz(kind_strategy: st.SearchStrategy[str]) -> Callable[[st.DataObject], None]:
    def run(data: st.DataObject) -> None:
        kind = data.draw(kind_strategy, label='kind')
        original = ORIGINALS[kind]
        blob = storage_file(original).read_bytes()
        _check(kind, _mutate(data, kind, blob))
    return run


@pytest.mark.parametrize('kind', sorted(ORIGINALS))
def test_originals_read_completely(kind: str) -> None:
    _check(kind, storage_file(ORIGINALS[kind]).read_bytes())
    assert len(read_pose_track(ORIGINALS[kind], topic='/pose')) == N_POSES


@fuzz_settings(ci_examples=60)
@given(data=st.data())
def test_fuzz_mcap_recordings(data: st.DataObject) -> None:
    _fuzz(st.sampled_from(MCAP_KINDS))(data)


@fuzz_settings(ci_examples=30)
@given(data=st.data())
def test_fuzz_sqlite_recordings(data: st.DataObject) -> None:
    _fuzz(st.just('db3'))(data)


@fuzz_settings(ci_examples=30)
@given(data=st.data())
def test_fuzz_ros1_recordings(data: st.DataObject) -> None:
    _fuzz(st.just('ros1'))(data)
