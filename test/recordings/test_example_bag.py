"""The bundled example recording: a real rosbag2 MCAP bag of 3 LASA demonstrations in metres."""

from __future__ import annotations

import pathlib

import numpy as np
import pytest
import yaml
from conftest import run_installed
from numpy.testing import assert_allclose

from stable_vf_ros.recordings.example_bag import DEFAULT_GOAL, TOOL_DOWN, ExampleSpec, main
from stable_vf_ros.recordings.reader import list_pose_topics, read_pose_track
from stable_vf_ros.trainer.pipeline import TrainerConfig, load_training_data, train_from_recordings


def test_example_bag_is_a_rosbag2_mcap_recording_of_three_demos(tmp_path: pathlib.Path) -> None:
    bag = tmp_path / 'example'
    assert main([str(bag)]) == 0
    metadata = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert metadata['storage_identifier'] == 'mcap'
    assert list_pose_topics(bag) == [('/ee_pose', 'geometry_msgs/msg/PoseStamped')]
    track = read_pose_track(bag)
    assert track.frame_id == 'base_link' and track.time_source == 'header'
    steps = np.diff(track.stamps)
    assert abs(np.median(steps) - 0.01) < 1e-6  # 100 Hz
    assert steps.max() > 2.0  # recorder paused between demonstrations
    extent = track.positions.max(axis=0) - track.positions.min(axis=0)
    assert 0.3 < extent.max() < 0.4  # metres: LASA's ~45 mm scaled to a robot's reach
    assert_allclose(track.orientations, np.tile(TOOL_DOWN, (len(track.stamps), 1)))

    data = load_training_data(TrainerConfig(bags=(str(bag),)))
    assert len(data.demonstrations) == ExampleSpec().n_demos
    assert data.goal.spread < 0.002
    assert_allclose(data.goal.goal, DEFAULT_GOAL, atol=0.002)
    assert all(3.0 < demo.duration < 6.0 for demo in data.demonstrations)


def test_example_bag_is_never_overwritten_by_accident(tmp_path: pathlib.Path,
                                                      capsys: pytest.CaptureFixture[str]) -> None:
    bag = tmp_path / 'example'
    assert main([str(bag), '--demos', '1']) == 0
    before = (bag / 'metadata.yaml').read_text()
    assert main([str(bag)]) == 2
    assert 'exists' in capsys.readouterr().err
    assert (bag / 'metadata.yaml').read_text() == before
    assert main([str(bag), '--overwrite', '--demos', '2']) == 0
    assert (bag / 'metadata.yaml').read_text() != before
    assert sorted(p.name for p in tmp_path.iterdir()) == ['example']


def test_bad_example_options_fail_cleanly(tmp_path: pathlib.Path) -> None:
    assert main([str(tmp_path / 'a'), '--shape', 'NoSuchShape']) == 2
    assert main([str(tmp_path / 'b'), '--demos', '99']) == 2
    assert list(tmp_path.iterdir()) == []


def test_installed_make_example_bag_and_a_model_learned_from_it(tmp_path: pathlib.Path) -> None:
    bag = tmp_path / 'example'
    result = run_installed('make_example_bag', str(bag), '--demos', '2', timeout=60)
    assert result.returncode == 0, result.stderr
    assert 'LASA Sshape' in result.stdout
    outcome = train_from_recordings(TrainerConfig(
        bags=(str(bag),), output=str(tmp_path / 'model.json'), hidden_neurons=40,
        certify=False, plot=False))
    assert outcome.model.frame_id == 'base_link' and outcome.model.n_dims == 3
    assert_allclose(outcome.model.goal_orientation, TOOL_DOWN, atol=1e-9)
    assert all(item['final_distance'] < 0.005 for item in outcome.report['reproduction'])
