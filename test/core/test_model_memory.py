"""Loading a model file takes memory proportional to its content (issue 17, item 4).

Each file is loaded in a fresh interpreter that reports its peak resident set (VmHWM, the
interpreter and imports included: its ``ru_maxrss`` would start at this test process's
high-water mark, see :mod:`model_memory`); the bound is 10x the file size + 200 MB. The
files are at the real limits of :mod:`stable_vf_ros.core.model` (none is lowered for the
test): a file one byte over ``MAX_FILE_BYTES``, number-dense files of ``MAX_FILE_BYTES``
bytes (one with as many values as bytes allow, refused by the item count; one at
``MAX_JSON_ITEMS`` items, parsed and checksummed before it is refused) and the largest model
the trainer can write today (:func:`model_memory.largest_model`). Times are in the benchmark
(``test/benchmarks/benchmark_model_loading.py``), not asserted here.
"""

from __future__ import annotations

import pathlib

import pytest
from model_memory import (
    largest_model,
    load_in_subprocess,
    memory_bound,
    write_densest_array,
    write_densest_document,
)

from stable_vf_ros import ModelFileError, load_model
from stable_vf_ros.core.json_bounds import check_json_bounds
from stable_vf_ros.core.model import (
    MAX_FILE_BYTES,
    MAX_JSON_DEPTH,
    MAX_JSON_ITEMS,
    MAX_NUMBER_CHARS,
)

MiB = 2**20


def test_a_file_over_the_limit_is_refused_by_its_size_unread(tmp_path: pathlib.Path) -> None:
    path = tmp_path / 'huge.json'
    with path.open('wb') as stream:
        stream.truncate(MAX_FILE_BYTES + 1)  # sparse: reading it would cost its size in RSS
    result = load_in_subprocess(path)
    assert result['outcome'] == (f'refused: {path}: {MAX_FILE_BYTES + 1} bytes is too large '
                                 f'for a model file (limit {MAX_FILE_BYTES})')
    assert result['peak'] - result['peak_before'] < 16 * MiB, result


def test_a_device_is_read_no_further_than_the_limit() -> None:
    # /dev/zero has size 0 by stat and never ends: the read stops one byte past the limit.
    with pytest.raises(ModelFileError, match=f'more than {MAX_FILE_BYTES} bytes is too large'):
        load_model('/dev/zero')


def test_the_densest_file_under_the_limit_is_refused_by_its_items_within_the_bound(
        tmp_path: pathlib.Path) -> None:
    path = tmp_path / 'zeros.json'
    count = write_densest_array(path)
    result = load_in_subprocess(path)
    assert result['outcome'] == (
        f'refused: {path}: not a model file: {count} JSON items (values and keys: commas, '
        f'colons and opening brackets; limit {MAX_JSON_ITEMS})')
    assert result['peak'] <= memory_bound(MAX_FILE_BYTES), result


def test_a_number_dense_file_at_both_limits_is_parsed_and_refused_within_the_bound(
        tmp_path: pathlib.Path) -> None:
    path = tmp_path / 'numbers.json'
    write_densest_document(path)
    size = path.stat().st_size
    assert size > MAX_FILE_BYTES - 5 * MiB
    result = load_in_subprocess(path)
    # It got past every bound, was parsed and checksummed: refused only by its checksum.
    assert result['outcome'].startswith(f'refused: {path}: checksum mismatch'), result
    assert result['peak'] <= memory_bound(size), result
    # With too little address space for that, the MemoryError becomes a ModelFileError.
    starved = load_in_subprocess(path, address_space_headroom=(result['peak'] - result[
        'peak_before']) // 2)
    assert starved['outcome'] == (f'refused: {path}: out of memory while loading the model '
                                  'file'), starved


def test_the_largest_model_loads_within_the_bound_and_half_the_limits(
        tmp_path: pathlib.Path) -> None:
    path = largest_model().save(tmp_path / 'largest.json')
    size = path.stat().st_size
    # The limits are twice what this model needs (the margin stated at MAX_FILE_BYTES).
    items = check_json_bounds(path.read_bytes(), max_depth=MAX_JSON_DEPTH,
                              max_number_chars=MAX_NUMBER_CHARS, max_items=MAX_JSON_ITEMS).items
    assert 2 * size <= MAX_FILE_BYTES and 2 * items <= MAX_JSON_ITEMS, (size, items)
    result = load_in_subprocess(path)
    assert result['outcome'] == 'loaded', result
    assert result['peak'] <= memory_bound(size), result
