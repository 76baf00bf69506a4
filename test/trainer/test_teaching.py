"""Teaching sessions in one bag: runs that end elsewhere are dropped, paused recordings split.

Real bags written in tmp_path; the pipeline reads them as the trainer does. The installed
trainer on simulated teaching sessions is in test/ros/test_trainer_node.py.
"""

from __future__ import annotations

import pathlib
import re

import numpy as np
import pytest
from bag_factory import DEFAULT_START_S, write_pose_bag
from demo_bags import GOAL, RATE, STARTS, min_jerk_reaches, runs_through
from numpy.testing import assert_allclose

from stable_vf_ros.trainer import pipeline
from stable_vf_ros.trainer.demonstrations import DemonstrationError
from stable_vf_ros.trainer.pipeline import TrainerConfig

#: A second goal, far from GOAL, for sessions that teach two places.
OTHER = np.array([0.3, -0.25, 0.3])
#: Each run of runs_through: 0.5 s rest, 2 s motion, 0.5 s rest, then one sample period.
RUN_PERIOD = 3.0 + 1.0 / RATE


def write(path: pathlib.Path, stamps: np.ndarray, positions: np.ndarray) -> pathlib.Path:
    return write_pose_bag(path, positions, stamps=stamps, topic='/ee_pose', frame_id='base_link')


def load(bag: pathlib.Path, **settings: object) -> pipeline.TrainingData:
    return pipeline.load_training_data(TrainerConfig(bags=(str(bag),), **settings))


def test_a_continuous_session_keeps_the_demonstrations_and_drops_the_moves_back(
        tmp_path: pathlib.Path) -> None:
    # start 0 -> goal, back to start 1, -> goal, back to start 2, -> goal
    stamps, positions = runs_through([STARTS[0], GOAL, STARTS[1], GOAL, STARTS[2], GOAL])
    lines: list[str] = []
    data = pipeline.load_training_data(TrainerConfig(bags=(str(write(
        tmp_path / 'session', stamps, positions)),)), log=lines.append)
    assert_allclose(data.goal.goal, GOAL, atol=1e-6)
    assert len(data.demonstrations) == 3
    for demo, start in zip(data.demonstrations, STARTS, strict=True):
        assert_allclose(demo.positions[0], start, atol=0.01)
    assert [dropped.number for dropped in data.goal.dropped] == [1, 3]
    for dropped, back_to in zip(data.goal.dropped, STARTS[1:], strict=True):
        assert_allclose(dropped.run.end_point, back_to, atol=1e-6)
        assert dropped.distance == pytest.approx(np.linalg.norm(back_to - GOAL), abs=1e-6)
        # Its stamps lie within the move back (rest, motion, rest) of the recording.
        first = DEFAULT_START_S + dropped.number * RUN_PERIOD
        assert first < dropped.run.start_stamp < dropped.run.end_stamp < first + RUN_PERIOD
        assert 'not a demonstration' in dropped.reason
    assert data.recordings[0].n_runs == 5 and data.recordings[0].n_demonstrations == 3
    assert any('3 of 5 run(s) are demonstrations' in line for line in lines)
    assert sum('dropped run #' in note for note in data.notes) == 2
    assert any('dropped run #3' in line and 'not a demonstration' in line for line in lines)


def test_a_tie_goes_to_the_later_end_point_and_a_given_goal_decides(
        tmp_path: pathlib.Path) -> None:
    # Runs end at GOAL, OTHER, GOAL, OTHER: two runs share each place.
    bag = write(tmp_path / 'tie', *runs_through([STARTS[0], GOAL, OTHER, GOAL, OTHER]))
    later = load(bag)
    assert_allclose(later.goal.goal, OTHER, atol=1e-6)
    assert [dropped.number for dropped in later.goal.dropped] == [0, 2]
    assert_allclose(later.demonstrations[0].positions[0], GOAL, atol=0.01)
    given = load(bag, goal=tuple(GOAL))
    assert_allclose(given.goal.goal, GOAL, atol=0.0)
    assert given.goal.chosen_by == 'the goal parameter'
    assert [dropped.number for dropped in given.goal.dropped] == [1, 3]
    assert_allclose(given.demonstrations[0].positions[0], STARTS[0], atol=0.01)


def test_a_given_goal_is_the_models_goal_and_must_be_reached(tmp_path: pathlib.Path) -> None:
    bag = write(tmp_path / 'session', *runs_through([STARTS[0], GOAL, STARTS[1], GOAL]))
    near = GOAL + np.array([0.004, 0.0, 0.0])
    data = load(bag, goal=tuple(near))
    assert_allclose(data.goal.goal, near, atol=0.0)
    assert len(data.demonstrations) == 2 and data.goal.spread == pytest.approx(0.004, abs=1e-6)
    outcome = pipeline.train_from_recordings(TrainerConfig(
        bags=(str(bag),), goal=tuple(near), output=str(tmp_path / 'm.json'),
        hidden_neurons=40, certify=False, plot=False))
    assert_allclose(outcome.model.goal, near, atol=1e-12)
    with pytest.raises(DemonstrationError,
                       match=r'0 of the 3 runs between rests end within goal_tolerance 0\.01 m of '
                             r'the goal \[0\.6, 0, 0\.2\] \(the goal parameter\)'):
        load(bag, goal=(0.6, 0.0, 0.2))
    with pytest.raises(DemonstrationError, match=r'goal \[0\.5, 0\] has 2 value\(s\); the '
                                                 r'model has 3 axes'):
        load(bag, goal=(0.5, 0.0))
    with pytest.raises(DemonstrationError, match='every value must be finite'):
        load(bag, goal=(0.5, float('nan'), 0.2))
    # align_goals keeps every run (the move back too) and translates it onto the given goal.
    aligned = load(bag, goal=tuple(near), align_goals=True)
    assert len(aligned.demonstrations) == 3 and aligned.goal.dropped == ()
    for demo in aligned.demonstrations:
        assert_allclose(demo.end_point, near, atol=1e-12)


def test_fewer_than_two_demonstrations_left_is_an_error_naming_every_run(
        tmp_path: pathlib.Path) -> None:
    # One demonstration, then a move back: the runs end at GOAL and at STARTS[1].
    bag = write(tmp_path / 'short', *runs_through([STARTS[0], GOAL, STARTS[1]]))
    with pytest.raises(DemonstrationError) as error:
        load(bag)
    message = str(error.value)
    assert 'the runs end at different places: fewer than 2 demonstrations left' in message
    assert '1 of the 2 runs between rests end within goal_tolerance 0.01 m' in message
    for number, end in enumerate((GOAL, STARTS[1])):
        first = DEFAULT_START_S + number * RUN_PERIOD
        found = re.search(rf'#{number} {re.escape(str(bag))} \(/ee_pose\) ([\d.]+)-([\d.]+) s '
                          rf'\(t = [\d.]+-[\d.]+ s\) ends at \[([^\]]+)\]', message)
        assert found, message
        assert first < float(found[1]) < float(found[2]) < first + RUN_PERIOD
        assert_allclose([float(value) for value in found[3].split(',')], end, atol=1e-3)
    assert 'goal:=' in message and 'align_goals' in message
    # Three runs to three places: no end point is shared, nothing to learn from either.
    apart = write(tmp_path / 'apart', *runs_through([STARTS[0], GOAL, OTHER, STARTS[2]]))
    with pytest.raises(DemonstrationError, match=r'fewer than 2 demonstrations left: 1 of the '
                                                 r'3 runs.*#0 .*#1 .*#2 '):
        load(apart)


def paused(gap: float, *, offset_at: int | None = None,
           offset: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Two demonstrations to GOAL, the recorder paused for ``gap`` s between them."""
    stamps, positions, _ = min_jerk_reaches(STARTS[:2], np.tile(GOAL, (2, 1)),
                                            np.zeros((2, 3)), gap=gap)
    if offset_at is not None and offset is not None:
        positions[offset_at:] += offset
    return stamps, positions


def test_a_jump_between_two_rests_splits_the_demonstrations(tmp_path: pathlib.Path) -> None:
    bag = write(tmp_path / 'paused', *paused(0.05))
    lines: list[str] = []
    data = pipeline.load_training_data(TrainerConfig(bags=(str(bag),)), log=lines.append)
    assert len(data.demonstrations) == 2 and data.goal.dropped == ()
    for demo, start in zip(data.demonstrations, STARTS[:2], strict=True):
        assert_allclose(demo.positions[0], start, atol=0.01)
    notes = [note for note in data.notes if 'a paused recording, split there' in note]
    assert len(notes) == 1 and '/ee_pose' in notes[0]
    assert 'across a 0.05 s gap in the stamps at t = 3.040 s' in notes[0]
    assert any('a paused recording, split there' in line for line in lines)


def test_a_jump_inside_a_motion_is_an_error_naming_topic_and_time(
        tmp_path: pathlib.Path) -> None:
    stamps, positions = paused(0.05)
    # Half-way through the first motion (t = 1.5 s) one sample is missing and the poses jump
    # 0.3 m (15 m/s: a jump by the recordings' rule, not a fast motion) and stay there.
    stamps[150:] += 0.01
    positions[150:] += np.array([0.0, 0.3, 0.0])
    bag = write(tmp_path / 'glitch', stamps, positions)
    with pytest.raises(DemonstrationError,
                       match=rf'{re.escape(str(bag))} \(/ee_pose\): the position jumps 0\.29\d* m '
                             r'in 0\.02 s at t = 1\.510 s \(stamp 1700000001\.510000 s\); the end '
                             r'effector moves before it .*a jump inside a motion'):
        load(bag)


def test_a_jump_at_rest_without_a_gap_in_the_stamps_is_an_error(tmp_path: pathlib.Path) -> None:
    stamps, positions = paused(1.0 / RATE)  # no pause: the stamps run on
    bag = write(tmp_path / 'relocated', stamps, positions)
    with pytest.raises(DemonstrationError,
                       match=r'\(/ee_pose\): the position jumps 0\.3\d* m in 0\.01 s at t = '
                             r'3\.000 s .*between two rests but without a gap in the stamps'):
        load(bag)


def test_a_paused_tf_recording_splits_too(tmp_path: pathlib.Path) -> None:
    """From /tf (a static base link and the moving tool): the tool's jump splits the same way."""
    from bag_factory import TfLink, write_tf_bag

    stamps, positions = paused(0.05)
    bag = write_tf_bag(tmp_path / 'tf', [
        TfLink('world', 'base_link', stamps[:1], np.zeros((1, 3)), static=True),
        TfLink('base_link', 'tool', stamps, positions)])
    data = load(bag, tf_parent='world', tf_child='tool')
    assert len(data.demonstrations) == 2 and data.goal.dropped == ()
    assert sum('a paused recording, split there' in note for note in data.notes) == 1
    glitch_stamps, glitch_positions = stamps.copy(), positions.copy()
    glitch_stamps[150:] += 0.01
    glitch_positions[150:, 1] += 0.3
    inside = write_tf_bag(tmp_path / 'tf_glitch', [
        TfLink('base_link', 'tool', glitch_stamps, glitch_positions)])
    with pytest.raises(DemonstrationError, match=r'/tf:base_link->tool\): the position jumps '
                                                 r'.* at t = 1\.510 s .*a jump inside a motion'):
        load(inside, tf_parent='base_link', tf_child='tool')


def test_a_paused_joint_space_recording_splits_too(tmp_path: pathlib.Path) -> None:
    from demo_bags import JOINT_GOAL, joint_demonstrations, write_joint_bag

    stamps, positions = joint_demonstrations(gap=0.05)
    bag = write_joint_bag(tmp_path / 'joints', stamps=stamps, positions=positions)
    data = load(bag, space='joint')
    assert len(data.demonstrations) == 3 and data.goal.dropped == ()
    assert sum('a paused recording, split there' in note for note in data.notes) == 2
    assert_allclose(data.goal.goal, JOINT_GOAL, atol=1e-6)
