"""The launch tables' decisions, without processes: the training skip, values, remaps, order."""

from __future__ import annotations

import os
import pathlib

import pytest
from launch_runner import argument_values

from stable_vf_ros.ros.launch_tables import (
    GENERATOR_REMAPS,
    SIM_LOOP,
    TRAIN_AND_RUN,
    LaunchTableError,
    newest_mtime,
    plan,
    should_train,
)
from stable_vf_ros.ros.topics import JOINT_VELOCITY_TOPIC

SECOND = 1_000_000_000  # ns


def _touch(path: pathlib.Path, seconds: float) -> pathlib.Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text('x')
    os.utime(path, ns=(int(seconds * SECOND), int(seconds * SECOND)))
    return path


@pytest.fixture
def files(tmp_path: pathlib.Path) -> dict[str, pathlib.Path]:
    """A bag directory whose newest file is at t = 200 s, a one-file bag at 100 s."""
    bag_dir = tmp_path / 'bag'
    _touch(bag_dir / 'metadata.yaml', 50)
    _touch(bag_dir / 'sub' / 'bag_0.mcap', 200)
    os.utime(bag_dir, ns=(0, 0))  # the directory's own time does not count
    return {'dir': bag_dir, 'file': _touch(tmp_path / 'single.mcap', 100),
            'model': tmp_path / 'model.json'}


def test_a_bag_directory_counts_by_its_newest_file(files: dict[str, pathlib.Path]) -> None:
    assert newest_mtime(files['dir']) == 200 * SECOND
    assert newest_mtime(files['file']) == 100 * SECOND
    with pytest.raises(LaunchTableError, match=r'missing\.mcap does not exist'):
        newest_mtime(files['dir'].parent / 'missing.mcap')
    (files['dir'].parent / 'empty').mkdir()
    with pytest.raises(LaunchTableError, match='empty is an empty directory'):
        newest_mtime(files['dir'].parent / 'empty')


@pytest.mark.parametrize('overwrite', [False, True])
def test_auto_trains_without_a_model_and_skips_an_up_to_date_one(
        files: dict[str, pathlib.Path], overwrite: bool) -> None:
    bags = [files['dir'], files['file']]
    assert should_train('auto', files['model'], bags, overwrite=overwrite)
    _touch(files['model'], 201)  # newer than every bag's newest file
    assert not should_train('auto', files['model'], bags, overwrite=overwrite)
    assert not should_train('auto', files['model'], [], overwrite=overwrite)


def test_auto_retrains_a_stale_model_only_with_overwrite(files: dict[str, pathlib.Path]) -> None:
    _touch(files['model'], 150)  # newer than the file bag, older than the directory's newest
    bags = [files['file'], files['dir']]
    assert should_train('auto', files['model'], bags, overwrite=True)
    with pytest.raises(LaunchTableError, match=r'model.json is older than a recording of bags: '
                                               r'add overwrite:=true'):
        should_train('auto', files['model'], bags, overwrite=False)
    _touch(files['model'], 200)  # as old as the newest file: not newer
    assert should_train('auto', files['model'], bags, overwrite=True)


def test_always_and_never(files: dict[str, pathlib.Path]) -> None:
    bags = [files['dir']]
    assert should_train('always', files['model'], bags, overwrite=False)  # nothing to replace
    assert not should_train('never', files['model'], bags, overwrite=False)
    _touch(files['model'], 300)
    assert should_train('always', files['model'], bags, overwrite=True)
    with pytest.raises(LaunchTableError, match=r'train:=always and .*model\.json exists: add '
                                               r'overwrite:=true'):
        should_train('always', files['model'], bags, overwrite=False)
    assert not should_train('never', files['model'], bags, overwrite=True)


def test_bad_modes_and_nothing_to_train_from_are_clear_errors(
        files: dict[str, pathlib.Path]) -> None:
    for old in ('true', 'false'):  # the old train argument: refused, not reinterpreted
        with pytest.raises(LaunchTableError, match=rf"train:='{old}': expected one of auto, "
                                                   'always, never'):
            should_train(old, files['model'], [files['dir']], overwrite=False)
    with pytest.raises(LaunchTableError, match=r'no model at .*model\.json and bags is empty'):
        should_train('auto', files['model'], [], overwrite=False)
    with pytest.raises(LaunchTableError, match=r"model:='.*bag' is a directory"):
        should_train('always', files['dir'], [files['file']], overwrite=True)
    with pytest.raises(LaunchTableError, match='argument model is empty'):
        plan(TRAIN_AND_RUN, _train_and_run(model=''))
    _touch(files['model'], 300)
    with pytest.raises(LaunchTableError, match=r'gone\.mcap does not exist'):
        should_train('auto', files['model'], [files['dir'].parent / 'gone.mcap'],
                     overwrite=False)


def _train_and_run(**given: str) -> dict[str, str]:
    return argument_values(TRAIN_AND_RUN, given)


def test_train_and_run_plans_the_trainer_then_the_generator(
        files: dict[str, pathlib.Path]) -> None:
    model = str(files['model'])
    trainer, generator = plan(TRAIN_AND_RUN, _train_and_run(
        model=model, bags=f'[{files["dir"]}, {files["file"]}]'))
    assert (trainer.executable, trainer.node, trainer.after) == (
        'trainer', 'stable_vf_trainer', None)
    assert trainer.params_file.endswith('share/stable_vf_ros/config/trainer.yaml')
    assert trainer.parameters == {'bags': [str(files['dir']), str(files['file'])],
                                  'output': model, 'overwrite': False}
    assert (generator.executable, generator.after) == ('generator', 'stable_vf_trainer')
    assert generator.params_file.endswith('share/stable_vf_ros/config/generator.yaml')
    # output '' leaves it to the parameters file; remaps to the same name are not passed
    assert generator.parameters == {'model_path': model}
    assert generator.remaps == ()


def test_an_up_to_date_model_starts_the_generator_at_once(
        files: dict[str, pathlib.Path]) -> None:
    _touch(files['model'], 300)
    given = {'model': str(files['model']), 'bags': f'[{files["dir"]}]'}
    (generator,) = plan(TRAIN_AND_RUN, _train_and_run(**given))
    assert generator.executable == 'generator' and generator.after is None
    (trainer, generator) = plan(TRAIN_AND_RUN, _train_and_run(**given, train='always',
                                                              overwrite='true'))
    assert trainer.parameters['overwrite'] is True and generator.after == trainer.node


def test_every_generator_topic_and_the_output_are_arguments(
        files: dict[str, pathlib.Path]) -> None:
    renamed = {remap.argument: f'/cell/{remap.topic.strip("/").replace("/", "_")}'
               for remap in GENERATOR_REMAPS}
    (generator,) = plan(TRAIN_AND_RUN, _train_and_run(
        model=str(files['model']), train='never', output='joint_velocity', **renamed))
    assert generator.parameters == {'model_path': str(files['model']),
                                    'output': 'joint_velocity'}
    assert dict(generator.remaps) == {remap.topic: renamed[remap.argument]
                                      for remap in GENERATOR_REMAPS}
    assert dict(generator.remaps)[JOINT_VELOCITY_TOPIC] == (
        '/cell/forward_velocity_controller_commands')


@pytest.mark.parametrize(('given', 'message'), [
    ({'output': 'velocity'}, "output:='velocity': expected one of '', 'twist'"),
    ({'overwrite': 'yes'}, "overwrite:='yes': expected one of 'true', 'false'"),
    ({'bags': '[a, [b]]', 'train': 'always'}, 'parameter bags: expected a list of strings'),
    ({'bags': '[a', 'train': 'always'}, r"bags:='\[a'"),
    ({'pose_topic': ''}, 'pose_topic: empty topic name for current_pose'),
    ({'cmd_twist': '/x'}, 'unknown argument.* cmd_twist'),
])
def test_bad_arguments_are_refused_by_name(files: dict[str, pathlib.Path],
                                           given: dict[str, str], message: str) -> None:
    values = {**_train_and_run(model=str(files['model']), train='never')}
    values.update(given)
    with pytest.raises(LaunchTableError, match=message):
        plan(TRAIN_AND_RUN, values)


def test_a_required_argument_is_required() -> None:
    values = _train_and_run(model='m.json')
    del values['model']
    with pytest.raises(LaunchTableError, match='argument model is required'):
        plan(TRAIN_AND_RUN, values)


def test_sim_loop_wires_the_arm_to_the_generator() -> None:
    arm, generator = plan(SIM_LOOP, argument_values(SIM_LOOP, {
        'model': '/tmp/sim_model.json', 'initial_positions': '[0.3, -0.7, 0, -2.3, 0, 1.6, 0.8]'}))
    assert (arm.executable, arm.node, arm.after) == ('sim_arm', 'stable_vf_sim_arm', None)
    assert arm.params_file.endswith('share/stable_vf_ros/config/sim_arm.yaml')
    assert arm.parameters == {'initial_positions': [0.3, -0.7, 0.0, -2.3, 0.0, 1.6, 0.8]}
    assert (generator.executable, generator.after) == ('generator', None)
    assert generator.parameters == {'model_path': '/tmp/sim_model.json'}
    assert generator.remaps == (('current_pose', 'ee_pose'),)
    with pytest.raises(LaunchTableError, match=r"output:='pose': expected one of '', 'twist', "
                                               r"'joint_velocity'"):
        plan(SIM_LOOP, argument_values(SIM_LOOP, {'model': 'm.json', 'output': 'pose'}))
    with pytest.raises(LaunchTableError, match='parameter initial_positions'):
        plan(SIM_LOOP, argument_values(SIM_LOOP, {'model': 'm.json',
                                                  'initial_positions': '[a, b]'}))
