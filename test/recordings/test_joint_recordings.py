"""Reading sensor_msgs/JointState tracks from real recordings written in tmp_path."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from bag_factory import (
    STORAGES,
    BagRecord,
    JointMsg,
    joint_records,
    pose_records,
    stamps_at_rate,
    write_bag,
)
from demo_bags import JOINT_NAMES, joint_demonstrations, write_demo_bag, write_joint_bag
from numpy.testing import assert_allclose, assert_array_equal

from stable_vf_ros.recordings.reader import JOINT_STATE, RecordingError, read_joint_track

SUFFIX = {'mcap': '.mcap', 'db3': '.db3', 'ros1': '.bag'}
NAMES = ('a', 'b', 'c')


def _path(tmp_path: Path, storage: str) -> Path:
    return tmp_path / f'joints{SUFFIX.get(storage, "")}'


@pytest.mark.parametrize('storage', STORAGES)
def test_every_storage_reads_the_joints_as_written(tmp_path: Path, storage: str) -> None:
    stamps, positions = joint_demonstrations(1)
    bag = write_joint_bag(_path(tmp_path, storage), storage=storage, extra_joints=1,
                          stamps=stamps, positions=positions)
    track = read_joint_track(bag)
    assert track.names == (*JOINT_NAMES, 'finger_0')
    assert track.msgtype == JOINT_STATE and track.topic == '/joint_states'
    assert track.positions.shape == (len(stamps), 8) and track.orientations.shape[1] == 0
    assert_allclose(track.positions[:, :7], positions)
    assert_allclose(track.stamps, stamps, atol=1e-6)
    # Chosen joints come in the order asked for.
    chosen = read_joint_track(bag, joints=('fr3_joint3', 'fr3_joint1'))
    assert chosen.names == ('fr3_joint3', 'fr3_joint1')
    assert_array_equal(chosen.positions, track.positions[:, [2, 0]])


def _records(n: int = 20) -> tuple[np.ndarray, list[BagRecord]]:
    stamps = stamps_at_rate(n, 100.0)
    positions = np.column_stack([np.linspace(0, 1, n), np.linspace(1, 0, n), np.zeros(n)])
    return stamps, joint_records(positions, stamps, NAMES)


def _replace(records: list[BagRecord], index: int, **changes: object) -> list[BagRecord]:
    old = records[index].message
    assert isinstance(old, JointMsg)
    fields = {'stamp_ns': old.stamp_ns, 'names': old.names, 'positions': old.positions,
              **changes}
    records = list(records)
    records[index] = BagRecord(records[index].topic, JOINT_STATE, records[index].receive_ns,
                               JointMsg(**fields))  # type: ignore[arg-type]
    return records


@pytest.mark.parametrize(('change', 'words'), [
    ({'names': ('a', 'c', 'b')}, ["message #7", "['a', 'c', 'b']", 'same joints']),
    ({'positions': (0.1, 0.2)}, ['message #7', 'position has 2 values for 3 names']),
    ({'positions': (0.1, float('nan'), 0.3)}, ['message #7', "position['b'] = nan"]),
])
def test_bad_messages_are_named(tmp_path: Path, change: dict[str, object],
                                words: list[str]) -> None:
    _, records = _records()
    bag = write_bag(tmp_path / 'bad', _replace(records, 7, **change))
    with pytest.raises(RecordingError) as error:
        read_joint_track(bag)
    text = str(error.value)
    assert "topic '/joint_states'" in text and str(bag) in text
    for word in words:
        assert word in text, text


def test_missing_joints_names_twice_and_wrong_types_are_refused(tmp_path: Path) -> None:
    _, records = _records()
    bag = write_bag(tmp_path / 'ok', records)
    with pytest.raises(RecordingError, match=r"joints \['z'\] \(parameter joints\) are not in"):
        read_joint_track(bag, joints=('a', 'z'))
    with pytest.raises(RecordingError, match='names a joint twice'):
        read_joint_track(bag, joints=('a', 'a'))
    poses = write_demo_bag(tmp_path / 'poses')
    with pytest.raises(RecordingError, match='no sensor_msgs/msg/JointState topic'):
        read_joint_track(poses)
    with pytest.raises(RecordingError, match='joint space reads sensor_msgs/msg/JointState'):
        read_joint_track(poses, topic='/ee_pose')


@pytest.mark.parametrize('topic', [None, '/joint_states'])
@pytest.mark.parametrize('storage', STORAGES)
def test_a_second_type_on_the_joint_topic_is_named_with_its_count(
        tmp_path: Path, storage: str, topic: str | None) -> None:
    stamps, records = _records()
    poses = pose_records(np.zeros((4, 3)), stamps[:4], topic='/joint_states')
    bag = write_bag(_path(tmp_path, storage), [*records, *poses], storage=storage)
    with pytest.raises(RecordingError, match=r"topic '/joint_states' carries 2 message types: "
                                             r'geometry_msgs/msg/PoseStamped \(4 messages\), '
                                             r'sensor_msgs/msg/JointState \(20 messages\)'):
        read_joint_track(bag, topic=topic)


def test_zero_and_repeated_stamps_follow_the_pose_rules(tmp_path: Path) -> None:
    stamps, records = _records()
    zero = write_bag(tmp_path / 'zero', joint_records(
        np.zeros((20, 3)) + np.arange(20)[:, None] * 0.01, stamps, NAMES, zero_stamps=True))
    track = read_joint_track(zero)
    assert track.time_source == 'receive'
    assert any('header stamps are zero' in note for note in track.notes)
    repeated = write_bag(tmp_path / 'repeated', _replace(
        records, 5, stamp_ns=records[4].message.stamp_ns))  # type: ignore[union-attr]
    track = read_joint_track(repeated)
    assert len(track) == 19
    assert any('repeat an earlier timestamp' in note for note in track.notes), track.notes
    degenerate = write_bag(tmp_path / 'degenerate', joint_records(
        np.zeros((20, 3)), np.full(20, 1.7e9), NAMES, receive_times=np.full(20, 1.7e9)))
    with pytest.raises(RecordingError, match='sample_rate'):
        read_joint_track(degenerate)
