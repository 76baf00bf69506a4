"""The shared training pipeline on real bags: outputs, report, atomicity, frames, parameters."""

from __future__ import annotations

import dataclasses
import os
import pathlib

import numpy as np
import pytest
import yaml
from certificates import make_certificate
from demo_bags import GOAL, STARTS, about_z, synthetic_demonstrations, write_demo_bag
from numpy.testing import assert_allclose

import stable_vf_ros
from stable_vf_ros.trainer import pipeline
from stable_vf_ros.trainer.demonstrations import DemonstrationError
from stable_vf_ros.trainer.pipeline import (
    CertificateError,
    ConfigError,
    TrainerConfig,
    train_from_recordings,
)

FAST = {'hidden_neurons': 40, 'certify': False, 'plot': False}


@pytest.fixture(scope='module')
def demo_bag(tmp_path_factory: pytest.TempPathFactory) -> pathlib.Path:
    return write_demo_bag(tmp_path_factory.mktemp('bags') / 'demos')


def train(bag: pathlib.Path, output: pathlib.Path, **overrides: object):
    settings = {**FAST, **overrides}
    return train_from_recordings(TrainerConfig(bags=(str(bag),), output=str(output),
                                               **settings))


def test_trains_writes_model_and_report_and_the_model_reproduces_the_demos(
        demo_bag: pathlib.Path, tmp_path: pathlib.Path) -> None:
    lines: list[str] = []
    outcome = train_from_recordings(TrainerConfig(
        bags=(str(demo_bag),), output=str(tmp_path / 'model.json'), hidden_neurons=40,
        certify=False), log=lines.append)
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        'model.json', 'model_report.png', 'model_report.yaml']
    assert (tmp_path / 'model_report.png').read_bytes().startswith(b'\x89PNG')
    model = stable_vf_ros.load_model(tmp_path / 'model.json')
    assert model.frame_id == 'base_link' and model.units == 'm'
    assert tuple(model.axes) == ('x', 'y', 'z')
    assert_allclose(model.goal, GOAL, atol=1e-4)
    assert_allclose(model.goal_orientation, about_z(0.30), atol=1e-3)
    # Reproduce: from each demo start the loaded model ends at the goal, close to the demo.
    for demo in outcome.data.demonstrations:
        path = stable_vf_ros.rollout(model, demo.positions[0], demo.dt, 3 * demo.n_samples)
        assert np.linalg.norm(path[-1] - GOAL) < 0.005
        nearest = np.linalg.norm(demo.positions[:, None] - path[None], axis=2).min(axis=1)
        assert nearest.max() < 0.02
    report = yaml.safe_load((tmp_path / 'model_report.yaml').read_text())
    data = report['data']
    assert data['n_demonstrations'] == 3 and data['frame_id'] == 'base_link'
    assert data['n_samples'] == sum(d.n_samples for d in outcome.data.demonstrations)
    assert data['goal_spread'] < 1e-6 and data['recordings'][0]['time_source'] == 'header'
    assert np.array(report['learning']['P']).shape == (3, 3)
    for key in ('M_identity', 'M_fitted', 'n_U1', 'n_U2', 'iterations', 'E_tr', 'S_over_Ns'):
        assert report['learning'][key] is not None, key
    assert report['certificate']['certified'] is False
    assert len(report['reproduction']) == 3
    assert all(r['final_distance'] < 0.005 for r in report['reproduction'])
    assert report['parameters']['hidden_neurons'] == 40
    assert report['timings']['total_s'] > 0
    assert any('learned in' in line for line in lines)


def test_existing_output_is_kept_unless_overwrite(demo_bag: pathlib.Path,
                                                  tmp_path: pathlib.Path) -> None:
    output = tmp_path / 'model.json'
    output.write_text('precious')
    with pytest.raises(ConfigError, match=r'model\.json.*overwrite:=true'):
        train(demo_bag, output)
    assert output.read_text() == 'precious'
    assert sorted(p.name for p in tmp_path.iterdir()) == ['model.json']
    train(demo_bag, output, overwrite=True)
    assert stable_vf_ros.load_model(output).n_dims == 3


def test_an_existing_report_also_blocks_without_overwrite(demo_bag: pathlib.Path,
                                                          tmp_path: pathlib.Path) -> None:
    (tmp_path / 'model_report.yaml').write_text('old report')
    with pytest.raises(ConfigError, match=r'model_report\.yaml'):
        train(demo_bag, tmp_path / 'model.json')
    assert sorted(p.name for p in tmp_path.iterdir()) == ['model_report.yaml']


@pytest.mark.parametrize('overwrite', [False, True])
def test_a_dangling_symlink_as_output_is_refused_before_any_recording_is_read(
        tmp_path: pathlib.Path, overwrite: bool) -> None:
    """Refused at once with its reason (not after training as 'appeared while training')."""
    for name in ('model.json', 'model_report.yaml'):
        output = tmp_path / name
        output.symlink_to(tmp_path / 'unmounted' / name)
        with pytest.raises(ConfigError, match=f'output {output} is a dangling symlink '
                                              rf'\(to {tmp_path}/unmounted/{name}\)'):
            train(tmp_path / 'no_such_bag', tmp_path / 'model.json', overwrite=overwrite)
        output.unlink()
    assert list(tmp_path.iterdir()) == []


def test_a_live_symlink_as_output_needs_overwrite_and_its_target_is_kept(
        demo_bag: pathlib.Path, tmp_path: pathlib.Path) -> None:
    theirs = tmp_path / 'theirs.json'
    theirs.write_text('precious')
    output = tmp_path / 'model.json'
    output.symlink_to(theirs)
    with pytest.raises(ConfigError, match=r'model\.json already exist'):
        train(tmp_path / 'no_such_bag', output)
    lines: list[str] = []
    train_from_recordings(TrainerConfig(bags=(str(demo_bag),), output=str(output),
                                        overwrite=True, **FAST), log=lines.append)
    assert any(f'{output} is a symlink to {theirs}' in line for line in lines)
    assert not output.is_symlink() and stable_vf_ros.load_model(output).n_dims == 3
    assert theirs.read_text() == 'precious'


def test_a_failure_while_writing_leaves_nothing_behind(demo_bag: pathlib.Path,
                                                       tmp_path: pathlib.Path,
                                                       monkeypatch: pytest.MonkeyPatch) -> None:
    from stable_vf_ros.trainer import report

    def broken_plot(*_args: object, **_kwargs: object) -> None:
        raise RuntimeError('disk full while drawing')

    monkeypatch.setattr(report, 'plot_report', broken_plot)
    with pytest.raises(RuntimeError, match='disk full'):
        train(demo_bag, tmp_path / 'model.json', plot=True)
    assert list(tmp_path.iterdir()) == []


def test_a_failed_overwrite_puts_back_what_the_user_had(demo_bag: pathlib.Path,
                                                        tmp_path: pathlib.Path,
                                                        monkeypatch: pytest.MonkeyPatch) -> None:
    output = tmp_path / 'model.json'
    output.write_text('old model')
    (tmp_path / 'model_report.yaml').write_text('old report')
    from stable_vf_ros.trainer import outputs

    real_replace = os.replace
    calls: list[object] = []

    def replace_then_fail(source: object, target: object) -> None:
        calls.append(target)
        if len(calls) == 2:  # the report is already replaced when the model fails
            raise OSError('disk full while moving the model')
        real_replace(source, target)  # type: ignore[arg-type]

    monkeypatch.setattr(outputs.os, 'replace', replace_then_fail)
    with pytest.raises(OSError, match='disk full'):
        train(demo_bag, output, overwrite=True, plot=False)
    monkeypatch.undo()
    assert len(calls) == 2
    assert output.read_text() == 'old model'
    assert (tmp_path / 'model_report.yaml').read_text() == 'old report'
    assert sorted(p.name for p in tmp_path.iterdir()) == ['model.json', 'model_report.yaml']


def test_a_failed_certificate_writes_nothing(demo_bag: pathlib.Path, tmp_path: pathlib.Path,
                                             monkeypatch: pytest.MonkeyPatch) -> None:
    real_fit_model = pipeline.fit_model

    def fit_with_failed_certificate(config: TrainerConfig, *args: object):
        model = real_fit_model(dataclasses.replace(config, certify=False), *args)
        model.certificate = make_certificate(certified=False,
                                             statement='not certified: 3 cells fail')
        return model

    monkeypatch.setattr(pipeline, 'fit_model', fit_with_failed_certificate)
    with pytest.raises(CertificateError, match=r'3 cells fail.*Nothing was written'):
        train(demo_bag, tmp_path / 'model.json', certify=True)
    assert list(tmp_path.iterdir()) == []


def test_report_dir_and_outputs_are_written_with_normal_permissions(
        demo_bag: pathlib.Path, tmp_path: pathlib.Path) -> None:
    reports = tmp_path / 'reports'
    reports.mkdir()
    outcome = train(demo_bag, tmp_path / 'm.json', report_dir=str(reports))
    assert outcome.paths.report == reports / 'm_report.yaml'
    assert outcome.paths.report.exists() and outcome.paths.plot is None
    assert (tmp_path / 'm.json').stat().st_mode & 0o044  # readable by others (not mkstemp's 0600)


def test_demonstrations_from_several_bags_and_time_windows(tmp_path: pathlib.Path) -> None:
    first = write_demo_bag(tmp_path / 'first', n_demos=1)
    second = write_demo_bag(tmp_path / 'second', n_demos=2, start_s=1.8e9)
    outcome = train_from_recordings(TrainerConfig(
        bags=(str(first), str(second)), output=str(tmp_path / 'm.json'), **FAST))
    assert len(outcome.data.demonstrations) == 3
    assert [r.n_demonstrations for r in outcome.data.recordings] == [1, 2]
    # Only the second demonstration of `second` (it starts 5 s after the first pose).
    windowed = pipeline.load_training_data(TrainerConfig(
        bags=(str(second),), time_windows=(4.5, 8.0)))
    assert len(windowed.demonstrations) == 1
    assert_allclose(windowed.demonstrations[0].positions[0], STARTS[1], atol=0.01)


def test_a_digitised_demo_without_stamps_learns_with_sample_rate(tmp_path: pathlib.Path) -> None:
    from bag_factory import write_pose_bag

    from stable_vf_ros.recordings.reader import RecordingError

    _, positions, orientations = synthetic_demonstrations(n_demos=1)
    # A script wrote the poses with zero header stamps, all within a few ms of receive time.
    receive = 1.7e9 + 2e-6 * np.arange(len(positions))
    bag = write_pose_bag(tmp_path / 'digitised.mcap', positions, orientations=orientations,
                         topic='/ee_pose', frame_id='base_link', storage='mcap',
                         zero_stamps=True, receive_times=receive)
    with pytest.raises(RecordingError, match='set the parameter sample_rate'):
        pipeline.load_training_data(TrainerConfig(bags=(str(bag),)))
    outcome = train(bag, tmp_path / 'model.json', sample_rate=100.0)
    assert len(outcome.data.demonstrations) == 1
    assert outcome.data.recordings[0].time_source == 'sample_rate'
    assert_allclose(outcome.model.goal, GOAL, atol=1e-4)
    for demo in outcome.data.demonstrations:
        path = stable_vf_ros.rollout(outcome.model, demo.positions[0], demo.dt,
                                     3 * demo.n_samples)
        assert np.linalg.norm(path[-1] - GOAL) < 0.005
    with pytest.raises(ConfigError, match='sample_rate must be >= 0'):
        pipeline.load_training_data(TrainerConfig(bags=(str(bag),), sample_rate=-5.0))


def test_planar_model_from_two_axes(demo_bag: pathlib.Path, tmp_path: pathlib.Path) -> None:
    outcome = train(demo_bag, tmp_path / 'm.json', axes=('x', 'y'))
    assert outcome.model.n_dims == 2 and tuple(outcome.model.axes) == ('x', 'y')
    assert_allclose(outcome.model.goal, GOAL[:2], atol=1e-4)
    # 2-D: auto's stages are in the report; a neural winner was read out with tube samples
    learning = yaml.safe_load((tmp_path / 'm_report.yaml').read_text())['learning']
    chosen = learning['lyapunov_auto']['chosen']
    assert chosen in [stage['name'] for stage in learning['lyapunov_auto']['stages']]
    assert (learning['tube_samples'] > 0) == (chosen != 'quadratic')
    # tube_samples:=0 is the paper's regression, in auto's stages too
    plain = train(demo_bag, tmp_path / 'plain.json', axes=('x', 'y'), tube_samples=0)
    assert plain.model.report['n_tube_samples'] == 0
    assert plain.model.report['options']['tube_samples'] == 0


def test_demos_ending_apart_fail_unless_aligned(tmp_path: pathlib.Path) -> None:
    ends = GOAL + np.array([[0.0, 0.0, 0.0], [0.05, 0.0, 0.0], [0.0, 0.05, 0.0]])
    bag = write_demo_bag(tmp_path / 'apart', ends=ends)
    output = tmp_path / 'out' / 'm.json'
    output.parent.mkdir()
    with pytest.raises(DemonstrationError, match=r'end at different places.*align_goals'):
        train(bag, output)
    assert list(output.parent.iterdir()) == []
    aligned = train(bag, output, align_goals=True)
    assert aligned.data.goal.aligned
    assert_allclose(aligned.model.goal, ends.mean(axis=0), atol=1e-4)


def test_recordings_in_different_frames_are_an_error(tmp_path: pathlib.Path) -> None:
    first = write_demo_bag(tmp_path / 'a', n_demos=1, frame_id='base_link')
    second = write_demo_bag(tmp_path / 'b', n_demos=1, frame_id='world')
    with pytest.raises(ConfigError, match=r"different frames.*'base_link'.*'world'"):
        pipeline.load_training_data(TrainerConfig(bags=(str(first), str(second))))
    with pytest.raises(ConfigError, match=r"frame 'world', but frame_id is 'base_link'"):
        pipeline.load_training_data(TrainerConfig(bags=(str(second),), frame_id='base_link'))


@pytest.mark.parametrize(('overrides', 'match'), [
    ({'output': ''}, 'output is empty'),
    ({'bags': ()}, 'bags is empty'),
    ({'output': '/nonexistent_dir_t2/m.json'}, 'does not exist'),
    ({'tf_parent': 'base_link'}, 'both tf_parent and tf_child'),
    ({'axes': ('x',)}, '2 or 3'),
    ({'time_windows': (1.0,)}, 'pairs'),
])
def test_bad_parameters_are_named(demo_bag: pathlib.Path, tmp_path: pathlib.Path,
                                  overrides: dict[str, object], match: str) -> None:
    settings = {'bags': (str(demo_bag),), 'output': str(tmp_path / 'm.json'), **overrides}
    with pytest.raises(ValueError, match=match):
        train_from_recordings(TrainerConfig(**settings))
    assert list(tmp_path.iterdir()) == []


def test_from_parameters_coerces_ros_values_and_names_bad_ones() -> None:
    config = TrainerConfig.from_parameters({
        'bags': 'one.mcap', 'split_gap': 1, 'time_windows': [1, 2.5], 'axes': ['x', 'y'],
        'topic': None})
    assert config.bags == ('one.mcap',) and config.split_gap == 1.0
    assert config.time_windows == (1.0, 2.5) and config.axes == ('x', 'y')
    for values, match in (({'hidden_neurons': 1.5}, 'hidden_neurons: expected an integer'),
                          ({'certify': 'yes'}, 'certify: expected true or false'),
                          ({'bags': [1, 2]}, 'bags: expected a list of strings'),
                          ({'bag': ['x']}, 'unknown trainer parameter')):
        with pytest.raises(ConfigError, match=match):
            TrainerConfig.from_parameters(values)



def test_tf_recordings_give_a_model_in_the_parent_frame(tmp_path: pathlib.Path) -> None:
    from bag_factory import TfLink, write_tf_bag

    stamps, positions, orientations = synthetic_demonstrations()
    bag = write_tf_bag(tmp_path / 'tf', [
        TfLink('world', 'base_link', stamps[:1], np.zeros((1, 3)), static=True),
        TfLink('base_link', 'tool0', stamps, positions, orientations)])
    outcome = train_from_recordings(TrainerConfig(
        bags=(str(bag),), tf_parent='base_link', tf_child='tool0',
        output=str(tmp_path / 'm.json'), **FAST))
    assert outcome.model.frame_id == 'base_link'
    assert len(outcome.data.demonstrations) == 3
    assert_allclose(outcome.model.goal, GOAL, atol=1e-4)
