"""Tests of the model class and its JSON model file (round trip, atomic write, bad files)."""

from __future__ import annotations

import json
import os
import pathlib
import subprocess
import sys

import numpy as np
import numpy.testing as npt
import pytest
from certificates import make_certificate

import stable_vf_ros
from stable_vf_ros import ModelFileError, StableVectorField, load_model
from stable_vf_ros.core.elm import ExtremeLearningMachine
from stable_vf_ros.core.model import FORMAT_TAG, _checksum
from stable_vf_ros.core.workspace import Workspace


def make_model(n_dims: int = 3, n_hidden: int = 100, seed: int = 0) -> StableVectorField:
    """A model with random (untrained) weights: the file layer does not care about training."""
    rng = np.random.default_rng(seed)
    space = Workspace(-rng.uniform(1, 2, n_dims), rng.uniform(1, 2, n_dims))
    elm = ExtremeLearningMachine.initialize(space, n_hidden, rng, input_gain=3.0,
                                            output_scale=0.37)
    elm.output_weights = rng.normal(size=(n_dims, n_hidden))
    report = {'seed': seed, 'timings': {'total': 0.1}, 'nested': [1, 2.5, None],
              'infinite': float('inf'), 'array': np.arange(3.0)}
    model = StableVectorField(elm, np.diag(np.linspace(0.1, 1.0, n_dims)), np.zeros(n_dims),
                              space, frame_id='base_link', units='m',
                              goal_orientation=[0.0, 0.0, 0.0, 2.0], report=report,
                              certificate=None)
    model.certificate = make_certificate(n_dims=n_dims, field_digest=model.field_digest())
    return model


@pytest.mark.parametrize('edit', [
    lambda document: document['content']['elm']['output_weights'][0].__setitem__(0, 5.0),
    lambda document: document['content']['workspace']['high'].__setitem__(0, 50.0),
    lambda document: document['content']['lyapunov']['P'][0].__setitem__(0, 0.5),
])
def test_an_edited_field_loses_its_certificate(tmp_path: pathlib.Path, edit: object) -> None:
    path = make_model().save(tmp_path / 'model.json')
    assert load_model(path).certified
    rewrite(path, edit, fix_checksum=True)  # a consistent file, but not the field proved
    assert not load_model(path).certified


def test_the_brief_certificate_line_follows_the_model(tmp_path: pathlib.Path) -> None:
    model = make_model()
    assert model.certificate_brief() == ('proven (interval grid, quadratic L, ball radius 1 mm, '
                                         '0.01 s)')
    path = model.save(tmp_path / 'model.json')
    rewrite(path, lambda document: document['content']['lyapunov']['P'][0].__setitem__(0, 0.5),
            fix_checksum=True)
    assert load_model(path).certificate_brief().startswith('NOT valid (proven for another field')
    model.space = 'pose'  # the radius of a pose-space ball mixes metres and radians
    assert model.state_units == 'm and rad'
    assert 'ball radius 0.001 m and rad, ' in model.certificate_brief()
    model.certificate = None
    assert model.certificate_brief() == 'none (certify is false)'


def test_round_trip_is_bit_exact(tmp_path: pathlib.Path) -> None:
    model = make_model()
    path = model.save(tmp_path / 'model.json')
    loaded = load_model(path)
    npt.assert_array_equal(loaded.elm.input_weights, model.elm.input_weights)
    npt.assert_array_equal(loaded.elm.output_weights, model.elm.output_weights)
    npt.assert_array_equal(loaded.elm.biases, model.elm.biases)
    npt.assert_array_equal(loaded.elm.input_offset, model.elm.input_offset)
    assert loaded.elm.input_scale == model.elm.input_scale
    assert loaded.elm.output_scale == model.elm.output_scale
    npt.assert_array_equal(loaded.lyapunov_matrix, model.lyapunov_matrix)
    npt.assert_array_equal(loaded.workspace_low, model.workspace_low)
    npt.assert_array_equal(loaded.goal_orientation, [0.0, 0.0, 0.0, 1.0])
    points = np.random.default_rng(1).uniform(-1, 1, size=(50, 3))
    npt.assert_array_equal(loaded.velocity(points), model.velocity(points))
    assert (loaded.frame_id, loaded.units, loaded.axes) == ('base_link', 'm', ('x', 'y', 'z'))
    assert loaded.report['infinite'] is None  # JSON has no inf: to_plain writes null
    assert loaded.report['array'] == [0.0, 1.0, 2.0]
    assert loaded.certified is True
    # Saving the loaded model again gives the identical file.
    again = loaded.save(tmp_path / 'again.json')
    assert again.read_bytes() == path.read_bytes()


def test_float_repr_round_trips_exactly_through_json() -> None:
    rng = np.random.default_rng(2)
    values = np.concatenate([rng.normal(size=1000) * 10.0 ** rng.integers(-300, 300, 1000),
                             [5e-324, np.nextafter(1.0, 2.0), -0.0]])
    decoded = np.array(json.loads(json.dumps(values.tolist())))
    npt.assert_array_equal(decoded.view(np.uint64), values.view(np.uint64))


def test_refuses_to_overwrite_and_leaves_no_temp_files(tmp_path: pathlib.Path) -> None:
    model = make_model()
    path = tmp_path / 'model.json'
    model.save(path)
    first = path.read_bytes()
    with pytest.raises(FileExistsError, match='overwrite'):
        make_model(seed=1).save(path)
    assert path.read_bytes() == first
    make_model(seed=1).save(path, overwrite=True)
    assert path.read_bytes() != first
    assert sorted(p.name for p in tmp_path.iterdir()) == ['model.json']


def test_model_file_is_versioned_and_self_describing(tmp_path: pathlib.Path) -> None:
    document = json.loads(make_model().save(tmp_path / 'm.json').read_text())
    assert document['format'] == FORMAT_TAG
    assert document['version'] == 3
    content = document['content']
    for key in ('frame_id', 'units', 'axes', 'goal', 'goal_orientation', 'workspace',
                'normalisation', 'elm', 'lyapunov', 'report', 'certificate'):
        assert key in content
    assert document['sha256'] == _checksum(FORMAT_TAG, 3, content)


def rewrite(path: pathlib.Path, edit: object, *, fix_checksum: bool) -> None:
    document = json.loads(path.read_text())
    edit(document)
    if fix_checksum:
        document['sha256'] = _checksum(document['format'], document['version'],
                                       document['content'])
    path.write_text(json.dumps(document))


def set_version(d: dict) -> None:
    d['version'] = 4


def set_format(d: dict) -> None:
    d['format'] = 'someone_else/model'


def change_weight(d: dict) -> None:
    d['content']['elm']['biases'][0] += 1e-9


def drop_bias(d: dict) -> None:
    d['content']['elm']['biases'].pop()


def drop_goal(d: dict) -> None:
    del d['content']['goal']


@pytest.mark.parametrize(('edit', 'fix_checksum', 'message'), [
    (set_version, True, 'version 4'),
    (set_format, True, 'not a stable_vf_ros model file'),
    (change_weight, False, 'checksum mismatch'),
    (drop_bias, True, 'inconsistent model file: field elm.biases has shape'),
    (drop_goal, True, 'missing field'),
])
def test_bad_files_name_the_file_and_the_problem(tmp_path: pathlib.Path, edit: object,
                                                 fix_checksum: bool, message: str) -> None:
    path = make_model().save(tmp_path / 'bad.json')
    rewrite(path, edit, fix_checksum=fix_checksum)
    with pytest.raises(ModelFileError, match=message) as raised:
        load_model(path)
    assert str(path) in str(raised.value)


def test_missing_truncated_and_non_json_files(tmp_path: pathlib.Path) -> None:
    with pytest.raises(ModelFileError, match='does not exist'):
        load_model(tmp_path / 'nothing.json')
    path = make_model().save(tmp_path / 'model.json')
    text = path.read_text()
    path.write_text(text[: len(text) // 2])
    with pytest.raises(ModelFileError, match='truncated'):
        load_model(path)
    path.write_text('[1, 2, 3]')
    with pytest.raises(ModelFileError, match='not a stable_vf_ros model file'):
        load_model(path)


def test_single_point_paths_agree() -> None:
    model = make_model()
    point = np.array([0.3, -0.2, 0.1])
    npt.assert_allclose(model.velocity_at(point), model.velocity(point), rtol=1e-12,
                        atol=1e-14)
    npt.assert_allclose(model.velocity(point), model.elm.velocity(point[None, :])[0],
                        rtol=1e-10, atol=1e-13)
    npt.assert_allclose(model.jacobian(point), model.elm.jacobian(point[None, :])[0])
    # its speed (< 10 us) is measured by test/benchmark_lasa.py, not asserted here


def test_shape_errors_are_clear() -> None:
    model = make_model()
    with pytest.raises(ValueError, match=r'shape \(3,\) or \(n, 3\)'):
        model.velocity(np.zeros((4, 2)))
    with pytest.raises(ValueError, match='axes'):
        StableVectorField(model.elm, model.lyapunov_matrix, model.goal, model.workspace,
                          axes=('x', 'x', 'y'))
    with pytest.raises(ValueError, match='quaternion'):
        StableVectorField(model.elm, model.lyapunov_matrix, model.goal, model.workspace,
                          goal_orientation=[0, 0, 0, 0])


def test_loading_side_imports_neither_rclpy_nor_the_solvers() -> None:
    code = ('import sys, stable_vf_ros; '
            'print(sorted(m for m in ("rclpy", "scipy", "osqp") if m in sys.modules))')
    root = pathlib.Path(__file__).resolve().parent.parent.parent
    env = {**os.environ, 'PYTHONPATH': os.pathsep.join([str(root), os.environ.get(
        'PYTHONPATH', '')])}
    result = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                            env=env, timeout=60, check=True)
    assert result.stdout.strip() == '[]'
    assert stable_vf_ros.fit.__module__ == 'stable_vf_ros.core.training'


def test_signed_model_files_refuse_forgery(tmp_path: pathlib.Path) -> None:
    from stable_vf_ros.core.signing import SigningKeyError, load_key

    key_file = tmp_path / 'site.key'
    key_file.write_text('correct horse battery staple\n')
    key = load_key(key_file)
    other = b'another key of enough length'
    path = make_model().save(tmp_path / 'model.json', signing_key=key)
    assert load_model(path, signature_key=key).certified
    assert load_model(path).certified  # without a required key the signature is not checked
    with pytest.raises(ModelFileError, match='signed with another key'):
        load_model(path, signature_key=other)
    unsigned = make_model().save(tmp_path / 'unsigned.json')
    with pytest.raises(ModelFileError, match='not signed'):
        load_model(unsigned, signature_key=key)
    # A forger edits the field and recomputes the sha256, but cannot recompute the HMAC.
    rewrite(path, lambda document: document['content']['elm']['output_weights'][0]
            .__setitem__(0, 5.0), fix_checksum=True)
    with pytest.raises(ModelFileError, match='does not match its content'):
        load_model(path, signature_key=key)
    short = tmp_path / 'short.key'
    short.write_text('abc')
    with pytest.raises(SigningKeyError, match='at least 16 bytes'):
        load_key(short)
    with pytest.raises(SigningKeyError, match=r'no_such\.key'):
        load_key(tmp_path / 'no_such.key')


# --- Hostile files: only ModelFileError, naming the file and the field ------------------------

@pytest.mark.parametrize(('text', 'message'), [
    ('[' * 100_000, 'nested 100000 deep'),
    ('{"a": ' * 50_000 + '1' + '}' * 50_000, 'nested 50000 deep'),
    ('{"format": "stable_vf_ros/model", "version": ' + '9' * 5000 + '}',
     'an integer of 5000 digits'),
    ('[' + '1' * 4000 + '.5]', 'a number of 4002 characters'),
    ('{"format": NaN}', 'NaN is not JSON'),
    ('[1, "a\\"[[[[[["]', 'not a stable_vf_ros model file'),
])
def test_hostile_json_raises_model_file_error(tmp_path: pathlib.Path, text: str,
                                              message: str) -> None:
    path = tmp_path / 'hostile.json'
    path.write_text(text)
    with pytest.raises(ModelFileError, match=message) as raised:
        load_model(path)
    assert str(path) in str(raised.value)


def set_input_scale_subnormal(d: dict) -> None:
    d['content']['normalisation']['input_scale'] = 5e-324


def set_output_scale_huge(d: dict) -> None:
    d['content']['normalisation']['output_scale'] = 1e300


def set_weight_subnormal(d: dict) -> None:
    d['content']['elm']['input_weights'][0][0] = 1e-310


def set_goal_huge(d: dict) -> None:
    d['content']['goal'][0] = 1e200


def set_scale_string(d: dict) -> None:
    d['content']['normalisation']['input_scale'] = '1.0'


@pytest.mark.parametrize(('edit', 'message'), [
    (set_input_scale_subnormal, r'normalisation\.input_scale must be a positive number in'),
    (set_output_scale_huge, r'normalisation\.output_scale must be a positive number in'),
    (set_weight_subnormal, r'elm\.input_weights has subnormal entries'),
    (set_goal_huge, r'goal has entries beyond'),
    (set_scale_string, r'normalisation\.input_scale must be a number'),
])
def test_numeric_fields_are_range_checked(tmp_path: pathlib.Path, edit: object,
                                          message: str) -> None:
    path = make_model().save(tmp_path / 'model.json')
    rewrite(path, edit, fix_checksum=True)
    with pytest.raises(ModelFileError, match=message) as raised:
        load_model(path)
    assert str(path) in str(raised.value)


def test_a_field_that_is_not_finite_is_refused_at_load(
        tmp_path: pathlib.Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from stable_vf_ros.core import content

    # Within today's limits the field cannot overflow; lift them to reach the last check.
    monkeypatch.setattr(content, 'MAX_MAGNITUDE', float('inf'))
    monkeypatch.setattr(content, 'MAX_SCALE', float('inf'))

    def huge_field(d: dict) -> None:
        d['content']['elm']['output_weights'][0][0] = 1e300
        d['content']['normalisation']['output_scale'] = 1e300

    path = make_model().save(tmp_path / 'model.json')
    rewrite(path, huge_field, fix_checksum=True)
    with pytest.raises(ModelFileError, match=r'the field \(velocity\) is not finite'):
        load_model(path)
