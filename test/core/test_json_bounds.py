"""The chunked JSON bounds scan: the same figures as a per-character scan, at any chunk size."""

from __future__ import annotations

import json

import numpy as np
import pytest

from stable_vf_ros.core import json_bounds
from stable_vf_ros.core.json_bounds import JsonBoundsError, check_json_bounds


def scan_per_character(text: bytes, max_number_chars: int) -> tuple[int, int, str | None]:
    """Depth, items and the first too-long number's message, one character at a time."""
    in_string = escaped = False
    depth = deepest = items = run = 0
    integer, too_long = True, None

    def end_number() -> None:
        nonlocal run, integer, too_long
        if run > max_number_chars and too_long is None:
            too_long = f'an integer of {run} digits' if integer else f'a number of {run} characters'
        run, integer = 0, True

    for character in text.decode('latin-1'):
        if in_string:
            if escaped:
                escaped = False
            elif character == '\\':
                escaped = True
            elif character == '"':
                in_string = False
            continue
        if character in '-+0123456789.eE':
            run += 1
            integer &= character in '-0123456789'
            continue
        end_number()
        if character == '"':
            in_string = True
        elif character in '[{':
            depth += 1
            deepest = max(deepest, depth)
            items += 1
        elif character in ']}':
            depth -= 1
        elif character in ',:':
            items += 1
    end_number()
    return deepest, items, too_long


def scan_in_chunks(text: bytes, max_number_chars: int) -> tuple[int, int, str | None]:
    try:
        bounds = check_json_bounds(text, max_depth=10**9, max_number_chars=max_number_chars,
                                   max_items=10**9)
    except JsonBoundsError as error:
        return -1, -1, str(error).split(' (limit')[0]
    return bounds.depth, bounds.items, None


def test_random_texts_give_the_per_character_figures_at_every_chunk_size(
        monkeypatch: pytest.MonkeyPatch) -> None:
    # Strings with escaped quotes and backslashes, brackets and numbers, cut anywhere.
    rng = np.random.default_rng(17)
    alphabet = np.frombuffer(b'[]{},:"\\ 1e.-a+', dtype=np.uint8)
    for trial in range(3000):
        text = rng.choice(alphabet, size=int(rng.integers(0, 40))).tobytes()
        text += b'1' * int(rng.integers(0, 12)) * int(trial % 3 == 0)
        max_number_chars = int(rng.integers(1, 7))
        monkeypatch.setattr(json_bounds, 'CHUNK_BYTES', int(rng.integers(1, 10)))
        expected = scan_per_character(text, max_number_chars)
        found = scan_in_chunks(text, max_number_chars)
        if expected[2] is None:
            assert found == expected, (text, json_bounds.CHUNK_BYTES)
        else:
            assert found[2] == expected[2], (text, json_bounds.CHUNK_BYTES)


@pytest.mark.parametrize('chunk', [1, 2, 3, 7, 1 << 20])
def test_a_model_like_document_is_measured_exactly_across_chunks(
        monkeypatch: pytest.MonkeyPatch, chunk: int) -> None:
    document = {'a "quoted" [key]': [[1.5, -2e-7], {'b\\': 'x\\"}{'}], 'n': None,
                't': [True, False, 12345678901234567890]}
    text = json.dumps(document).encode()
    monkeypatch.setattr(json_bounds, 'CHUNK_BYTES', chunk)
    bounds = check_json_bounds(text, max_depth=64, max_number_chars=40, max_items=100)
    # 12 values and 4 keys, less one (every array and object is non-empty).
    assert (bounds.depth, bounds.items) == scan_per_character(text, 40)[:2] == (3, 15)


def test_each_bound_is_named_with_its_figure_and_limit() -> None:
    with pytest.raises(JsonBoundsError, match=r'^JSON nested 5 deep \(limit 4\)$'):
        check_json_bounds(b'[[[[[]]]]]', max_depth=4, max_number_chars=40, max_items=100)
    with pytest.raises(JsonBoundsError, match=r'^4 JSON items .*limit 3\)$'):
        check_json_bounds(b'[1,2,3,4]', max_depth=4, max_number_chars=40, max_items=3)
    with pytest.raises(JsonBoundsError, match=r'^an integer of 6 digits \(limit 5 characters\)$'):
        check_json_bounds(b'[-12345]', max_depth=4, max_number_chars=5, max_items=100)
    with pytest.raises(JsonBoundsError, match=r'^a number of 7 characters \(limit 5'):
        check_json_bounds(b'[1.5e+10]', max_depth=4, max_number_chars=5, max_items=100)
    # Inside strings nothing counts.
    assert check_json_bounds(b'["[[[[[,,,,,123456789"]', max_depth=1, max_number_chars=5,
                             max_items=1).items == 1
