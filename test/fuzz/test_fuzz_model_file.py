"""Fuzzing load_model: mutations of a valid model file raise ModelFileError, or load a model
whose field is finite and which is certified only if its field is the one that was proved.

Long run (fresh random inputs; see ``fuzz_common``)::

    STABLE_VF_FUZZ_EXAMPLES=100000 python -m pytest test/fuzz -q -k model_file \\
        --hypothesis-show-statistics
"""

from __future__ import annotations

import atexit
import json
import pathlib
import shutil
import tempfile
from typing import Any

import numpy as np
from certificates import make_certificate
from fuzz_common import fuzz_settings
from hypothesis import given
from hypothesis import strategies as st

from stable_vf_ros import ModelFileError, StableVectorField, load_model
from stable_vf_ros.core.elm import ExtremeLearningMachine
from stable_vf_ros.core.model import _checksum
from stable_vf_ros.core.workspace import Workspace

WORK = pathlib.Path(tempfile.mkdtemp(prefix='fuzz_model_'))
atexit.register(shutil.rmtree, WORK, ignore_errors=True)  # hypothesis reuses it across examples


def _valid_model() -> StableVectorField:
    rng = np.random.default_rng(1)
    space = Workspace(np.array([-1.0, -0.5]), np.array([1.5, 2.0]))
    elm = ExtremeLearningMachine.initialize(space, 6, rng, input_gain=3.0, output_scale=0.4)
    elm.output_weights = rng.normal(size=(2, 6))
    model = StableVectorField(elm, np.diag([0.5, 1.0]), np.array([0.2, 0.3]), space,
                              frame_id='base_link', goal_orientation=[0.0, 0.0, 0.0, 1.0],
                              report={'seed': 1, 'nested': [1, 2.5, None], 'inf': float('inf')},
                              certificate=None)
    model.certificate = make_certificate(field_digest=model.field_digest())
    return model


ORIGINAL = _valid_model()
ORIGINAL_PATH = ORIGINAL.save(WORK / 'original.json')
ORIGINAL_BYTES = ORIGINAL_PATH.read_bytes()
ORIGINAL_FIELD = ORIGINAL._field_content()
assert load_model(ORIGINAL_PATH).certified

TOKENS = [b'[', b']', b'{', b'}', b'"', b',', b':', b'-', b'0', b'1e999', b'NaN', b'\\u0000',
          b'9' * 400, b'[' * 2000, b'\xff', b'null', b'true']
EXTREME_NUMBERS = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(min_value=-10**60, max_value=10**60),
    st.sampled_from([5e-324, -5e-324, 1e-310, 2.2250738585072014e-308, 1e-12, 1e12, 1e13,
                     1e308, -1e308, 0.0, -0.0, 0, 1, -1, 2**63, True, False]))
JSON_VALUES = st.recursive(
    st.one_of(st.none(), st.booleans(), EXTREME_NUMBERS, st.text(max_size=8)),
    lambda inner: st.one_of(st.lists(inner, max_size=4),
                            st.dictionaries(st.text(max_size=6), inner, max_size=4)),
    max_leaves=12)


def _nodes(value: Any, path: tuple = ()) -> list[tuple]:
    """Return the path of every node under ``value`` (containers and leaves)."""
    found = [path]
    if isinstance(value, dict):
        for key, item in value.items():
            found.extend(_nodes(item, (*path, key)))
    elif isinstance(value, list):
        for index, item in enumerate(value):
            found.extend(_nodes(item, (*path, index)))
    return found


def _get(document: Any, path: tuple) -> Any:
    for step in path:
        document = document[step]
    return document


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


#: Raw JSON text spliced in place of a value: what json.dumps cannot write, and worse.
RAW_VALUES = ['9' * 5000, '-' + '1' * 400, '1' * 39 + '.5', '1e999', '-1e999', 'NaN',
              'Infinity', '-Infinity', '5e-324', '1e-310', '4.9e-324', '-0', '0e0',
              '[' * 100_000 + ']' * 100_000, '{"a":' * 3000 + '1' + '}' * 3000,
              '[' * 60 + ']' * 60, '[' * 65 + ']' * 65, '"' + '[' * 5000 + '"', '1E+308',
              '18446744073709551616', '"\\ud800"']
MARKER = '__fuzz_raw_value__'


def _raw_splice(data: st.DataObject) -> bytes:
    """Replace one value of the file by raw JSON text (the checksum is then stale)."""
    document = json.loads(ORIGINAL_BYTES)
    paths = [p for p in _nodes(document) if p]
    path = data.draw(st.sampled_from(paths), label='path')
    _get(document, path[:-1])[path[-1]] = MARKER
    raw = data.draw(st.sampled_from(RAW_VALUES), label='raw')
    return json.dumps(document).replace(f'"{MARKER}"', raw).encode()


def _json_mutation(data: st.DataObject) -> bytes:
    document = json.loads(ORIGINAL_BYTES)
    for _ in range(data.draw(st.integers(1, 3), label='edits')):
        paths = [p for p in _nodes(document) if p]
        numbers = [p for p in paths if _is_number(_get(document, p))]
        scalars = [p for p in numbers if isinstance(_get(document, p[:-1]), dict)]
        kind = data.draw(st.sampled_from(['any', 'number', 'scalar']), label='kind')
        pool = {'any': paths, 'number': numbers or paths, 'scalar': scalars or paths}[kind]
        path = data.draw(st.sampled_from(pool), label='path')
        parent, key = _get(document, path[:-1]), path[-1]
        value = parent[key]
        numeric = _is_number(value)
        ops = ['delete', 'replace', 'wrap', *(['number', 'number', 'scale'] if numeric else [])]
        op = data.draw(st.sampled_from(ops), label='op')
        if op == 'delete':
            del parent[key]
        elif op == 'replace':
            parent[key] = data.draw(JSON_VALUES, label='value')
        elif op == 'wrap':
            parent[key] = [value]
        elif op == 'number':
            parent[key] = data.draw(EXTREME_NUMBERS, label='number')
        else:
            exponent = data.draw(st.integers(-330, 330), label='exponent')
            half = exponent // 2
            parent[key] = float(value) * 10.0 ** half * 10.0 ** (exponent - half)
    if data.draw(st.integers(0, 9), label='fix checksum') > 0:  # mostly: reach the fields
        try:
            document['sha256'] = _checksum(document.get('format'), document.get('version'),
                                           document.get('content'))
        except (ValueError, TypeError, AttributeError):
            pass  # the content cannot be canonical JSON: leave the old checksum
    return json.dumps(document).encode()


def _byte_mutation(data: st.DataObject) -> bytes:
    blob = bytearray(ORIGINAL_BYTES)
    for _ in range(data.draw(st.integers(1, 4), label='edits')):
        op = data.draw(st.sampled_from(['flip', 'truncate', 'insert', 'delete']), label='op')
        at = data.draw(st.integers(0, max(0, len(blob) - 1)), label='at')
        if op == 'flip' and blob:
            blob[at] ^= data.draw(st.integers(1, 255), label='xor')
        elif op == 'truncate':
            del blob[at:]
        elif op == 'insert':
            blob[at:at] = data.draw(st.one_of(st.sampled_from(TOKENS),
                                              st.binary(min_size=1, max_size=16)), label='bytes')
        else:
            del blob[at:at + data.draw(st.integers(1, 64), label='length')]
    return bytes(blob)


def _check(blob: bytes) -> None:
    path = WORK / 'case.json'
    path.write_bytes(blob)
    try:
        model = load_model(path)
    except ModelFileError as error:
        assert str(path) in str(error)
        return
    low, high = model.workspace_low, model.workspace_high
    points = np.vstack([model.goal, low, high, low + (high - low) * np.random.default_rng(
        0).uniform(size=(16, model.n_dims))])
    assert np.all(np.isfinite(model.velocity(points)))
    assert np.all(np.isfinite(model.jacobian(points)))
    for point in points:
        assert np.all(np.isfinite(model.velocity_at(point)))
    if model._field_content() != ORIGINAL_FIELD:
        assert not model.certified, 'an edited field kept its certificate'
    # Saving what was loaded must work (the content is plain, finite JSON).
    model.save(WORK / 'resaved.json', overwrite=True)


@fuzz_settings(ci_examples=60)
@given(data=st.data())
def test_fuzz_model_file_json_mutations(data: st.DataObject) -> None:
    _check(_json_mutation(data))


@fuzz_settings(ci_examples=60)
@given(data=st.data())
def test_fuzz_model_file_byte_mutations(data: st.DataObject) -> None:
    _check(_byte_mutation(data))


@fuzz_settings(ci_examples=60)
@given(data=st.data())
def test_fuzz_model_file_raw_value_splices(data: st.DataObject) -> None:
    _check(_raw_splice(data))
