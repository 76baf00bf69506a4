"""Reading pose tracks from real recordings written in tmp_path (rosbags / mcap writers)."""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np
import pytest
from bag_factory import (
    ODOMETRY,
    POSE_STAMPED,
    POSE_TYPES,
    POSE_WITH_COVARIANCE_STAMPED,
    STORAGES,
    TRANSFORM_STAMPED,
    BagRecord,
    FieldsMsg,
    PoseMsg,
    TfLink,
    pose_records,
    stamps_at_rate,
    storage_file,
    string_records,
    truncate_file,
    write_bag,
    write_pose_bag,
    write_tf_bag,
)
from mcap.writer import IndexType
from numpy.testing import assert_allclose, assert_array_equal

from stable_vf_ros.recordings import reader as recordings
from stable_vf_ros.recordings.reader import (
    PoseTrack,
    RecordingError,
    list_pose_topics,
    read_pose_track,
)

SUFFIX = {'rosbag2_mcap': '', 'rosbag2_sqlite3': '', 'mcap': '.mcap', 'db3': '.db3',
          'ros1': '.bag'}


def _poses(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    positions = rng.uniform(-1.0, 1.0, size=(n, 3))
    orientations = rng.normal(size=(n, 4))
    return positions, orientations / np.linalg.norm(orientations, axis=1, keepdims=True)


def _bag(tmp_path: Path, storage: str, name: str = 'bag') -> Path:
    return tmp_path / f'{name}{SUFFIX[storage]}'


@pytest.fixture
def no_generic_reader(monkeypatch: pytest.MonkeyPatch) -> None:
    """Fail if the rosbags deserialising reader is used: proves the fast path ran."""
    def refuse(*_args: object) -> None:
        raise AssertionError('the generic rosbags path was used')
    monkeypatch.setattr(recordings, '_read_generic', refuse)


@pytest.mark.parametrize('msgtype', POSE_TYPES)
@pytest.mark.parametrize('storage', STORAGES)
def test_every_storage_and_message_type(tmp_path: Path, storage: str, msgtype: str) -> None:
    positions, orientations = _poses(12)
    stamps = stamps_at_rate(12, 50.0)
    path = write_pose_bag(_bag(tmp_path, storage), positions, stamps=stamps,
                          orientations=orientations, msgtype=msgtype, frame_id='base_link',
                          child_frame_id='tool0', storage=storage,
                          extra=string_records('/chatter', ['a', 'b', 'c']))
    track = read_pose_track(path)
    assert isinstance(track, PoseTrack)
    assert (track.source, track.topic, track.frame_id) == (str(path), '/pose', 'base_link')
    assert (track.msgtype, track.time_source) == (msgtype, 'header')
    assert track.child_frame_id == ('' if msgtype in (POSE_STAMPED, POSE_WITH_COVARIANCE_STAMPED)
                                    else 'tool0')
    assert_array_equal(track.positions, positions)
    assert_array_equal(track.orientations, orientations)
    # Stamps survive the int ns -> float s conversion to well below a microsecond.
    assert_allclose(track.stamps, stamps, rtol=0, atol=1e-6)
    assert np.all(np.diff(track.stamps) > 0)
    assert track.notes == ()


@pytest.mark.parametrize(('storage', 'compression', 'options'), [
    ('rosbag2_mcap', 'none', {}),
    ('rosbag2_mcap', 'zstd', {}),
    ('mcap', 'none', {'chunk_size': 4096}),
    ('mcap', 'zstd', {'chunk_size': 4096}),
    ('mcap', 'lz4', {'chunk_size': 4096}),
    ('mcap', 'zstd', {'chunk_size': 4096, 'mcap_options': {
        'index_types': IndexType.NONE, 'repeat_channels': False, 'repeat_schemas': False}}),
    ('mcap', 'none', {'mcap_options': {'use_chunking': False}}),
    ('mcap', 'none', {'mcap_options': {'use_chunking': False, 'index_types': IndexType.NONE,
                                       'repeat_channels': False, 'repeat_schemas': False,
                                       'use_summary_offsets': False,
                                       'use_statistics': False}}),
])
def test_fast_path_matches_rosbags(tmp_path: Path, storage: str, compression: str,
                                   options: dict, monkeypatch: pytest.MonkeyPatch) -> None:
    n = 1500
    positions, orientations = _poses(n, seed=3)
    stamps = stamps_at_rate(n, 1000.0)
    # Interleave other topics, some with the same record size, and a second PoseStamped topic.
    other_poses = pose_records(positions[::7] + 5.0, stamps[::7], topic='/other',
                               frame_id='odom')
    extra = [*other_poses, *string_records('/log', [f'x{i}' for i in range(40)],
                                           start_s=stamps[0], rate_hz=30.0)]
    path = write_pose_bag(_bag(tmp_path, storage), positions, stamps=stamps,
                          orientations=orientations, frame_id='base_link', storage=storage,
                          compression=compression, extra=extra, **options)
    slow = read_pose_track(path, topic='/pose', fast=False)
    generic = recordings._read_generic
    monkeypatch.setattr(recordings, '_read_generic', None)  # the fast path must not need it
    fast = read_pose_track(path, topic='/pose')
    assert_array_equal(fast.stamps, slow.stamps)
    assert_array_equal(fast.positions, slow.positions)
    assert_array_equal(fast.orientations, slow.orientations)
    assert (fast.frame_id, fast.time_source, fast.notes) == (slow.frame_id, slow.time_source,
                                                             slow.notes)
    assert_array_equal(fast.positions, positions)
    other = read_pose_track(path, topic='/other')
    assert other.frame_id == 'odom'
    assert_array_equal(other.positions, positions[::7] + 5.0)
    monkeypatch.setattr(recordings, '_read_generic', generic)


def test_fast_path_is_used_for_mcap_and_not_for_message_compression(
        tmp_path: Path, no_generic_reader: None) -> None:
    positions, _ = _poses(30)
    read_pose_track(write_pose_bag(tmp_path / 'plain', positions))
    read_pose_track(write_pose_bag(tmp_path / 'bare.mcap', positions, storage='mcap'))
    per_message = write_pose_bag(tmp_path / 'zmsg', positions, compression='zstd_message')
    with pytest.raises(RecordingError, match='generic rosbags path was used'):
        read_pose_track(per_message)


@pytest.mark.parametrize('fast', [True, False])
def test_zero_header_stamps_fall_back_to_receive_time(tmp_path: Path, fast: bool) -> None:
    positions, _ = _poses(20)
    receive = stamps_at_rate(20, 10.0, start_s=1_650_000_000.0)
    path = write_pose_bag(tmp_path / 'bag', positions, receive_times=receive, zero_stamps=True)
    track = read_pose_track(path, fast=fast)
    assert track.time_source == 'receive'
    assert_allclose(track.stamps, receive, rtol=0, atol=1e-6)
    assert any('20 of 20 header stamps are zero' in note for note in track.notes)


@pytest.mark.parametrize('fast', [True, False])
def test_zero_stamps_and_no_receive_times_is_an_error(tmp_path: Path, fast: bool) -> None:
    positions, _ = _poses(5)
    path = write_pose_bag(tmp_path / 'bag', positions, zero_stamps=True,
                          receive_times=np.zeros(5))
    with pytest.raises(RecordingError, match=r"bag: topic '/pose': 5 of 5 header stamps are "
                                             r'zero.*no receive time'):
        read_pose_track(path, fast=fast)


@pytest.mark.parametrize('fast', [True, False])
def test_unsorted_and_duplicated_messages(tmp_path: Path, fast: bool) -> None:
    positions, _ = _poses(6)
    stamps = stamps_at_rate(6, 10.0)
    order = [0, 2, 1, 3, 3, 4, 5]  # 1 and 2 swapped; 3 recorded twice
    # Received in write order, so the header stamps are out of order.
    receive = stamps[0] + 0.01 * np.arange(len(order) + 1)
    records = pose_records(positions[order], stamps[order], receive_times=receive[:-1])
    # Same stamp as message 5 but a different pose: kept the first one recorded.
    changed = pose_records(positions[5:6] + 1.0, stamps[5:6], receive_times=receive[-1:])
    path = write_bag(tmp_path / 'bag', [*records, *changed])
    track = read_pose_track(path, fast=fast)
    assert_array_equal(track.positions, positions)
    assert_allclose(track.stamps, stamps, rtol=0, atol=1e-6)
    assert 'messages were not in time order: sorted by time' in track.notes
    assert 'dropped 1 exact duplicate messages' in track.notes
    assert ('1 messages repeat an earlier timestamp with a different pose: kept the first'
            in track.notes)


def test_list_pose_topics(tmp_path: Path) -> None:
    positions, _ = _poses(4)
    extra = [*pose_records(positions, stamps_at_rate(4, 10.0), topic='/odom', msgtype=ODOMETRY),
             *string_records('/chatter', ['hi']),
             *write_tf_records(positions)]
    path = write_pose_bag(tmp_path / 'bag', positions, extra=extra)
    assert list_pose_topics(path) == [('/odom', ODOMETRY), ('/pose', POSE_STAMPED),
                                      ('/tf', 'tf2_msgs/msg/TFMessage')]
    kinds = recordings.topic_kinds(path)
    assert kinds == recordings.TopicKinds(
        poses=(('/odom', ODOMETRY), ('/pose', POSE_STAMPED)), joint_states=(), tf=('/tf',),
        others=(('/chatter', 'std_msgs/msg/String'),))
    assert kinds.describe() == (f'/chatter [std_msgs/msg/String], /odom [{ODOMETRY}], '
                                f'/pose [{POSE_STAMPED}], /tf [tf2_msgs/msg/TFMessage]')


def write_tf_records(positions: np.ndarray) -> list[BagRecord]:
    from bag_factory import tf_records
    return tf_records([TfLink('world', 'tool', stamps_at_rate(len(positions), 10.0), positions)])


def test_several_pose_topics_need_a_choice(tmp_path: Path) -> None:
    positions, _ = _poses(4)
    extra = pose_records(positions, stamps_at_rate(4, 10.0), topic='/target',
                         msgtype=TRANSFORM_STAMPED)
    path = write_pose_bag(tmp_path / 'bag', positions, extra=extra)
    with pytest.raises(RecordingError, match=r'several pose topics.*/pose \[geometry_msgs/msg/'
                                             r'PoseStamped\].*/target'):
        read_pose_track(path)
    assert read_pose_track(path, topic='/target').msgtype == TRANSFORM_STAMPED


def _on_topic(records: list[BagRecord], topic: str) -> list[BagRecord]:
    return [BagRecord(topic, r.msgtype, r.receive_ns, r.message) for r in records]


MIXED_TOPIC = (r"topic '/x' carries 2 message types: geometry_msgs/msg/PoseStamped "
               r'\(12 messages\), tf2_msgs/msg/TFMessage \(5 messages\)')


@pytest.mark.parametrize('topic', [None, '/x'])
@pytest.mark.parametrize('storage', STORAGES)
def test_two_message_types_on_one_topic_are_named_with_their_counts(
        tmp_path: Path, storage: str, topic: str | None) -> None:
    """Not reported as corruption: each type is named with its number of messages."""
    positions, _ = _poses(12)
    tf = _on_topic(write_tf_records(positions[:5]), '/x')
    path = write_pose_bag(_bag(tmp_path, storage), positions, topic='/x', extra=tf,
                          storage=storage)
    with pytest.raises(RecordingError, match=MIXED_TOPIC):
        read_pose_track(path, topic=topic)
    with pytest.raises(RecordingError, match=MIXED_TOPIC):
        recordings.read_pose_messages(path, '/x')


def test_mixed_types_counted_by_walking_mcap_channels_only_the_data_section_defines(
        tmp_path: Path) -> None:
    positions, _ = _poses(12)
    path = write_pose_bag(tmp_path / 'bag.mcap', positions, topic='/x', storage='mcap',
                          extra=_on_topic(write_tf_records(positions[:5]), '/x'),
                          mcap_options={'index_types': IndexType.NONE, 'repeat_channels': False,
                                        'repeat_schemas': False})
    with pytest.raises(RecordingError, match=MIXED_TOPIC):
        read_pose_track(path)


def test_a_tf_topic_with_a_second_type_is_named_not_corrupt(tmp_path: Path) -> None:
    positions, _ = _poses(12)
    extra = pose_records(positions[:3], stamps_at_rate(3, 10.0), topic='/tf')
    path = write_tf_bag(tmp_path / 'bag', [TfLink('world', 'tool', stamps_at_rate(12, 10.0),
                                                  positions)], extra=extra)
    with pytest.raises(RecordingError, match=r"topic '/tf' carries 2 message types: geometry_"
                                             r'msgs/msg/PoseStamped \(3 messages\), tf2_msgs/'
                                             r'msg/TFMessage \(12 messages\)'):
        read_pose_track(path, tf_parent='world', tf_child='tool')


def test_topic_absent_lists_pose_topics(tmp_path: Path) -> None:
    positions, _ = _poses(4)
    path = write_pose_bag(tmp_path / 'bag', positions, topic='/ee_pose',
                          extra=string_records('/chatter', ['hi']))
    with pytest.raises(RecordingError, match=r"bag: topic '/missing' is not in the recording; "
                                             r'pose-like topics: /ee_pose \[geometry_msgs'):
        read_pose_track(path, topic='/missing')


def test_wrong_message_type(tmp_path: Path) -> None:
    positions, _ = _poses(4)
    path = write_pose_bag(tmp_path / 'bag', positions, extra=string_records('/chatter', ['x']))
    with pytest.raises(RecordingError, match=r"topic '/chatter' has type std_msgs/msg/String; "
                                             r'expected one of geometry_msgs/msg/PoseStamped'):
        read_pose_track(path, topic='/chatter')


def test_no_pose_topic(tmp_path: Path) -> None:
    path = write_bag(tmp_path / 'bag', string_records('/chatter', ['x', 'y']))
    with pytest.raises(RecordingError, match=r'no pose topic found \(it has no pose-like topics'):
        read_pose_track(path)


@pytest.mark.parametrize('storage', ['rosbag2_mcap', 'rosbag2_sqlite3', 'mcap', 'ros1'])
def test_empty_recording(tmp_path: Path, storage: str) -> None:
    path = write_bag(_bag(tmp_path, storage), [], storage=storage)
    with pytest.raises(RecordingError, match='contains no messages'):
        read_pose_track(path)


def test_topic_without_messages(tmp_path: Path) -> None:
    # A connection on /pose but no message: only the chatter topic has data.
    path = write_bag(tmp_path / 'bag', [*string_records('/chatter', ['x'])])
    positions, _ = _poses(1)
    single = write_pose_bag(tmp_path / 'single', positions)
    with pytest.raises(RecordingError, match=r"single: topic '/pose': only 1 distinct pose\(s\) "
                                             r'\(1 messages\); need at least 2'):
        read_pose_track(single)
    with pytest.raises(RecordingError, match='no pose topic'):
        read_pose_track(path)


@pytest.mark.parametrize('fast', [True, False])
@pytest.mark.parametrize(('row', 'column', 'field'), [
    (3, 1, 'pose.position.y'), (7, 5, 'pose.orientation.z')])
def test_non_finite_values_name_message_and_field(tmp_path: Path, fast: bool, row: int,
                                                  column: int, field: str) -> None:
    positions, orientations = _poses(10)
    values = np.column_stack([positions, orientations])
    values[row, column] = np.nan
    values[row + 1, column] = np.inf
    path = write_pose_bag(tmp_path / 'bag', values[:, :3], orientations=values[:, 3:])
    stamp = stamps_at_rate(10, 100.0)[row]
    with pytest.raises(RecordingError, match=rf"bag: topic '/pose': message #{row} "
                                             rf'\(t = {stamp:.6f} s\) has {field} = nan; '
                                             r'2 of 10 messages have non-finite values'):
        read_pose_track(path, fast=fast)


def test_nan_in_odometry_names_its_field(tmp_path: Path) -> None:
    positions, _ = _poses(5)
    positions[2, 0] = np.nan
    path = write_pose_bag(tmp_path / 'bag.bag', positions, msgtype=ODOMETRY, storage='ros1')
    with pytest.raises(RecordingError, match=r'message #2 .* has pose\.pose\.position\.x = nan'):
        read_pose_track(path)


@pytest.mark.parametrize('fast', [True, False])
def test_frame_changing_within_topic(tmp_path: Path, fast: bool) -> None:
    positions, _ = _poses(8)
    stamps = stamps_at_rate(8, 10.0)
    records = [*pose_records(positions[:5], stamps[:5], frame_id='world'),
               *pose_records(positions[5:], stamps[5:], frame_id='map')]
    path = write_bag(tmp_path / 'bag', records)
    with pytest.raises(RecordingError, match=r"header\.frame_id changes within the topic: "
                                             r"'world' before, 'map' at"):
        read_pose_track(path, fast=fast)


def test_frame_of_other_length_changing(tmp_path: Path) -> None:
    # Same length; other length but the same record size (padding); other size: all caught.
    positions, _ = _poses(6)
    stamps = stamps_at_rate(6, 10.0)
    for index, other in enumerate(['ab', 'w', 'a_much_longer_frame']):
        records = [*pose_records(positions[:3], stamps[:3], frame_id='wx'),
                   *pose_records(positions[3:], stamps[3:], frame_id=other)]
        path = write_bag(tmp_path / f'bag{index}.mcap', records, storage='mcap')
        with pytest.raises(RecordingError, match=f"'wx' before, '{other}' at"):
            read_pose_track(path)


def test_missing_path(tmp_path: Path) -> None:
    with pytest.raises(RecordingError, match=r'nowhere\.mcap: recording not found'):
        read_pose_track(tmp_path / 'nowhere.mcap')


@pytest.mark.parametrize(('name', 'content', 'message'), [
    ('notes.txt', b'hello', 'not a recording: expected a rosbag2 directory'),
    ('fake.mcap', b'this is not an mcap file at all' * 4, 'cannot read recording'),
    ('fake.bag', b'#ROSBAG V1.0\n', 'cannot read recording'),
    ('fake.db3', b'SQLite? no', 'cannot read recording'),
])
def test_not_a_bag(tmp_path: Path, name: str, content: bytes, message: str) -> None:
    path = tmp_path / name
    path.write_bytes(content)
    with pytest.raises(RecordingError, match=rf'{name}: {message}'):
        read_pose_track(path)


def test_directory_without_metadata(tmp_path: Path) -> None:
    with pytest.raises(RecordingError, match=r'without metadata\.yaml'):
        read_pose_track(tmp_path)


@pytest.mark.parametrize(('storage', 'fraction'), [
    ('rosbag2_mcap', 0.6), ('rosbag2_mcap', 0.999), ('mcap', 0.5), ('mcap', 0.98)])
def test_truncated_mcap(tmp_path: Path, storage: str, fraction: float) -> None:
    positions, _ = _poses(3000)
    path = write_pose_bag(_bag(tmp_path, storage), positions, storage=storage,
                          compression='zstd', chunk_size=16_384) if storage == 'mcap' else \
        write_pose_bag(_bag(tmp_path, storage), positions, storage=storage)
    truncate_file(path, fraction)
    with pytest.raises(RecordingError, match=rf'{path.name}: .*(truncated|corrupt)'):
        read_pose_track(path)
    with pytest.raises(RecordingError, match=rf'{path.name}: '):
        list_pose_topics(path)


def test_corrupt_chunk_in_mcap(tmp_path: Path) -> None:
    positions, _ = _poses(2000)
    path = write_pose_bag(tmp_path / 'bag.mcap', positions, storage='mcap', compression='zstd',
                          chunk_size=16_384)
    data = bytearray(path.read_bytes())
    middle = len(data) // 2
    data[middle:middle + 64] = bytes(64)  # zero out part of a compressed chunk
    path.write_bytes(bytes(data))
    with pytest.raises(RecordingError, match=r'bag\.mcap'):
        read_pose_track(path)


def test_tf_arguments_come_in_pairs(tmp_path: Path) -> None:
    positions, _ = _poses(3)
    path = write_pose_bag(tmp_path / 'bag', positions)
    with pytest.raises(RecordingError, match='give both tf_parent and tf_child'):
        read_pose_track(path, tf_parent='world')


def test_tf_topic_without_frames_is_explained(tmp_path: Path) -> None:
    positions, _ = _poses(4)
    path = write_tf_bag(tmp_path / 'bag', [TfLink('world', 'tool', stamps_at_rate(4, 10.0),
                                                  positions)])
    with pytest.raises(RecordingError, match=r'no pose topic found.*pass tf_parent and tf_child'):
        read_pose_track(path)
    with pytest.raises(RecordingError, match=r"topic '/tf' is tf2_msgs/msg/TFMessage: pass "):
        read_pose_track(path, topic='/tf')


@pytest.mark.parametrize('storage', STORAGES)
def test_tf_direct_link(tmp_path: Path, storage: str) -> None:
    positions, orientations = _poses(15)
    stamps = stamps_at_rate(15, 30.0)
    path = write_tf_bag(_bag(tmp_path, storage), [
        TfLink('world', 'tool', stamps, positions, orientations)], storage=storage)
    track = read_pose_track(path, tf_parent='world', tf_child='tool')
    assert (track.topic, track.frame_id, track.child_frame_id) == ('/tf:world->tool', 'world',
                                                                   'tool')
    assert track.time_source == 'header'
    assert_allclose(track.positions, positions, atol=1e-12)
    # Quaternions are normalised, and q ~ -q: compare up to sign.
    signs = np.sign(np.sum(track.orientations * orientations, axis=1))[:, None]
    assert_allclose(track.orientations * signs, orientations, atol=1e-12)
    assert_allclose(track.stamps, stamps, rtol=0, atol=1e-6)


def _rotation_z(angle: np.ndarray) -> np.ndarray:
    angle = np.atleast_1d(angle)
    return np.column_stack([np.zeros_like(angle), np.zeros_like(angle), np.sin(angle / 2),
                            np.cos(angle / 2)])


@pytest.mark.parametrize('storage', ['rosbag2_mcap', 'ros1'])
def test_tf_chain_of_three_frames_with_static_link(tmp_path: Path, storage: str) -> None:
    n = 40
    # A small start time keeps the float seconds exact, so the expected motion is exact too.
    stamps = stamps_at_rate(n, 100.0, start_s=100.0)
    # world -> base (static: 1 m up, turned 90 degrees), base -> link (moving, 50 Hz),
    # link -> tool (moving, 100 Hz).
    base_angle = np.pi / 2
    link_x = np.linspace(0.0, 0.4, n)
    tool_angle = np.linspace(0.0, 1.0, n)
    links = [
        TfLink('world', 'base', stamps[:1], [[0.0, 0.0, 1.0]], _rotation_z(base_angle),
               static=True),
        TfLink('base', 'link', stamps[::2], np.column_stack([link_x, 0 * link_x, 0 * link_x])[::2],
               _rotation_z(np.zeros(n))[::2]),
        TfLink('link', 'tool', stamps, np.tile([0.0, 0.1, 0.0], (n, 1)), _rotation_z(tool_angle)),
    ]
    path = write_tf_bag(_bag(tmp_path, storage), links, storage=storage)
    track = read_pose_track(path, tf_parent='world', tf_child='tool')
    # The base->link samples end at stamps[-2]: the last 100 Hz stamp lies outside its span.
    assert len(track) == n - 1
    assert_allclose(track.stamps, stamps[:-1], rtol=0, atol=1e-6)
    # tool in base: (link_x, 0.1, 0); base turned 90 degrees about z and 1 m up in world.
    expected = np.column_stack([-0.1 * np.ones(n), link_x, np.ones(n)])[:-1]
    assert_allclose(track.positions, expected, atol=1e-9)
    expected_q = _rotation_z(base_angle + tool_angle)[:-1]
    signs = np.sign(np.sum(track.orientations * expected_q, axis=1))[:, None]
    assert_allclose(track.orientations * signs, expected_q, atol=1e-9)
    assert any('stamps from link->tool' in note for note in track.notes)
    assert any('interpolated' in note and 'base->link' in note for note in track.notes)
    assert any('dropped 1 stamps' in note for note in track.notes)
    # Inverse direction: the world origin seen from the tool frame.
    inverse = read_pose_track(path, tf_parent='tool', tf_child='world')
    assert inverse.frame_id == 'tool'
    assert_allclose(np.linalg.norm(inverse.positions, axis=1),
                    np.linalg.norm(expected, axis=1), atol=1e-9)


def test_tf_frames_not_connected(tmp_path: Path) -> None:
    positions, _ = _poses(5)
    stamps = stamps_at_rate(5, 10.0)
    path = write_tf_bag(tmp_path / 'bag', [TfLink('world', 'tool', stamps, positions),
                                           TfLink('map', 'robot', stamps, positions)])
    with pytest.raises(RecordingError, match=r"/tf:world->robot: frames 'world' and 'robot' are "
                                             r'not connected.*links in the recording: '
                                             r'map->robot, world->tool'):
        read_pose_track(path, tf_parent='world', tf_child='robot')


def test_tf_static_only_chain_has_no_motion(tmp_path: Path) -> None:
    path = write_tf_bag(tmp_path / 'bag', [
        TfLink('world', 'cam', stamps_at_rate(1, 1.0), [[1.0, 0.0, 0.0]], static=True)])
    with pytest.raises(RecordingError, match='every link of the chain world->cam is static'):
        read_pose_track(path, tf_parent='world', tf_child='cam')


def test_tf_zero_stamps_use_receive_times(tmp_path: Path) -> None:
    positions, _ = _poses(6)
    stamps = stamps_at_rate(6, 10.0)
    path = write_tf_bag(tmp_path / 'bag', [TfLink('world', 'tool', stamps, positions)],
                        zero_stamps=True)
    track = read_pose_track(path, tf_parent='/world', tf_child='tool')
    assert track.time_source == 'receive'
    assert_allclose(track.stamps, stamps + 5e-4, rtol=0, atol=1e-6)


def test_tf_nan_names_the_link(tmp_path: Path) -> None:
    positions, _ = _poses(6)
    positions[4, 2] = np.nan
    path = write_tf_bag(tmp_path / 'bag', [TfLink('world', 'tool', stamps_at_rate(6, 10.0),
                                                  positions)])
    with pytest.raises(RecordingError, match=r'link world->tool of /tf:world->tool: message #4 '
                                             r'.*transforms\[\]\.transform\.translation\.z'):
        read_pose_track(path, tf_parent='world', tf_child='tool')


def test_arbitrary_extra_topics_are_ignored(tmp_path: Path) -> None:
    positions, _ = _poses(10)
    extra = [BagRecord('/temperature', 'std_msgs/msg/Float64', 1_700_000_000_000_000_000 + i,
                       FieldsMsg({'data': float(i)})) for i in range(5)]
    path = write_pose_bag(tmp_path / 'bag.mcap', positions, storage='mcap', extra=extra)
    assert_array_equal(read_pose_track(path).positions, positions)


def test_rosbag2_storage_file_helper(tmp_path: Path) -> None:
    positions, _ = _poses(3)
    path = write_pose_bag(tmp_path / 'bag', positions)
    assert storage_file(path).suffix == '.mcap'
    assert PoseMsg(0, (0.0, 0.0, 0.0)).frame_id == 'world'


def test_big_endian_cdr_falls_back_to_rosbags(tmp_path: Path,
                                              monkeypatch: pytest.MonkeyPatch) -> None:
    from bag_factory import RawMsg, build_message, ros2_typestore, seconds_to_ns

    store = ros2_typestore()
    positions, orientations = _poses(6)
    stamps = stamps_at_rate(6, 10.0)
    records = []
    for index in range(6):
        pose = PoseMsg(seconds_to_ns(stamps[index]), tuple(positions[index]),
                       tuple(orientations[index]), 'world')
        payload = store.serialize_cdr(build_message(store, POSE_STAMPED, pose), POSE_STAMPED,
                                      little_endian=False)
        records.append(BagRecord('/pose', POSE_STAMPED, pose.stamp_ns, RawMsg(bytes(payload))))
    path = write_bag(tmp_path / 'bag.mcap', records, storage='mcap')
    used: list[str] = []
    generic = recordings._read_generic
    monkeypatch.setattr(recordings, '_read_generic',
                        lambda *args: used.append('generic') or generic(*args))
    track = read_pose_track(path)
    assert used == ['generic']
    assert_array_equal(track.positions, positions)
    assert_array_equal(track.orientations, orientations)


def test_reading_streams_memory_follows_poses_kept_not_file_size(tmp_path: Path) -> None:
    import tracemalloc

    from benchmarks.benchmark_reading import SLOW_TOPIC, TOPIC
    from benchmarks.benchmark_reading import write_bag as write_benchmark_bag

    path = tmp_path / 'bag'
    write_benchmark_bag(path, 40_000, 1000.0, 'none')
    file_bytes = storage_file(path).stat().st_size
    read_pose_track(path, topic=SLOW_TOPIC)  # warm caches outside the measurement
    tracemalloc.start()
    try:
        slow = read_pose_track(path, topic=SLOW_TOPIC)
        slow_peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.reset_peak()
        full = read_pose_track(path, topic=TOPIC)
        full_peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert (len(slow), len(full)) == (400, 40_000)
    # A 400-pose topic of a ~5 MB bag: about one chunk in memory at a time.
    assert slow_peak < 0.5 * file_bytes, (slow_peak, file_bytes)
    kept = len(full) * (1 + 3 + 4) * 8
    assert full_peak < 4 * kept + 3 * 2**20, (full_peak, kept)


# --- Damaged MCAP indexes: every message is returned, or the reading fails loudly ----------

def _top_level_records(data: bytes) -> list[tuple[int, int, int]]:
    """Return ``(opcode, start, body length)`` of every record after the MCAP magic."""
    records, pos = [], 8
    while pos + 9 <= len(data) - 8:
        op, length = struct.unpack_from('<BQ', data, pos)
        records.append((op, pos, length))
        pos += 9 + length
    return records


def _eighty_poses_in_chunks(tmp_path: Path, msgtype: str = POSE_STAMPED) -> tuple[Path, np.ndarray]:
    positions, orientations = _poses(80, seed=5)
    path = write_pose_bag(tmp_path / 'bag.mcap', positions, orientations=orientations,
                          msgtype=msgtype, storage='mcap', compression='zstd', chunk_size=1024)
    return path, positions


def test_damaged_message_index_loses_no_pose(tmp_path: Path) -> None:
    path, positions = _eighty_poses_in_chunks(tmp_path)
    data = bytearray(path.read_bytes())
    indexes = [start for op, start, _ in _top_level_records(bytes(data)) if op == 0x07]
    assert len(indexes) > 3
    struct.pack_into('<H', data, indexes[1] + 9, 999)  # the index now names another channel
    path.write_bytes(bytes(data))
    for fast in (True, False):
        track = read_pose_track(path, fast=fast)
        assert len(track) == 80, fast
        assert_array_equal(track.positions, positions)


@pytest.mark.parametrize('msgtype', [POSE_STAMPED, ODOMETRY])
def test_damaged_chunk_index_time_range_loses_no_message(tmp_path: Path, msgtype: str) -> None:
    path, positions = _eighty_poses_in_chunks(tmp_path, msgtype)
    data = bytearray(path.read_bytes())
    chunk_indexes = [start for op, start, _ in _top_level_records(bytes(data)) if op == 0x08]
    assert len(chunk_indexes) > 3
    start_time = struct.unpack_from('<Q', data, chunk_indexes[2] + 9)[0]
    struct.pack_into('<Q', data, chunk_indexes[2] + 9 + 8, start_time)  # message_end_time
    path.write_bytes(bytes(data))
    for fast in (True, False):
        track = read_pose_track(path, fast=fast)
        assert len(track) == 80, fast
        assert_array_equal(track.positions, positions)
    slow = read_pose_track(path, fast=False)
    assert any('walking the data section' in note for note in slow.notes)


def test_damaged_chunk_opcode_is_an_error_not_a_silent_loss(tmp_path: Path) -> None:
    path, _ = _eighty_poses_in_chunks(tmp_path)
    data = bytearray(path.read_bytes())
    chunks = [start for op, start, _ in _top_level_records(bytes(data)) if op == 0x06]
    data[chunks[1]] = 0x7F  # an unknown record: readers skip it, the statistics disagree
    path.write_bytes(bytes(data))
    for fast in (True, False):
        with pytest.raises(RecordingError, match=r'bag\.mcap: .*statistics count'):
            read_pose_track(path, fast=fast)


@pytest.mark.parametrize('compression', ['none', 'zstd'])
def test_mcap_with_channels_only_in_the_data_section(tmp_path: Path, compression: str) -> None:
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    positions, _ = _poses(80, seed=6)
    path = write_pose_bag(tmp_path / 'bag.mcap', positions, storage='mcap',
                          compression=compression, chunk_size=2048,
                          mcap_options={'index_types': IndexType.NONE,
                                        'repeat_channels': False})
    with path.open('rb') as stream:  # the mcap library reads the channels from the chunks
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        assert sum(1 for _ in reader.iter_decoded_messages()) == 80
    assert list_pose_topics(path) == [('/pose', POSE_STAMPED)]
    for fast in (True, False):
        track = read_pose_track(path, fast=fast)
        assert_array_equal(track.positions, positions)


# --- Plausibility: clock jumps, position jumps, stamps that are no sample times ------------

def _line(n: int = 200, speed: float = 0.3, rate: float = 100.0) -> np.ndarray:
    """A smooth motion along x at ``speed`` m/s sampled at ``rate`` Hz, shape (n, 3)."""
    return np.column_stack([speed / rate * np.arange(n), np.zeros(n), np.full(n, 0.2)])


@pytest.mark.parametrize('fast', [True, False])
def test_clock_jump_backwards_uses_receive_times(tmp_path: Path, fast: bool) -> None:
    positions = _line()
    stamps = stamps_at_rate(200, 100.0)
    receive = stamps + 5e-4
    stamps[100:] -= 3.0  # the header clock jumps back 3 s; the robot keeps moving
    path = write_pose_bag(tmp_path / 'bag.mcap', positions, stamps=stamps,
                          receive_times=receive, storage='mcap')
    track = read_pose_track(path, fast=fast)
    assert track.time_source == 'receive'
    assert any('clock jump' in note and 'message #100' in note for note in track.notes)
    assert_array_equal(track.positions, positions)  # in motion order, nothing interleaved
    assert np.max(np.diff(track.stamps)) < 0.011


def test_clock_jump_without_receive_times_is_refused(tmp_path: Path) -> None:
    stamps = stamps_at_rate(200, 100.0)
    stamps[100:] -= 3.0
    path = write_pose_bag(tmp_path / 'bag.mcap', _line(), stamps=stamps,
                          receive_times=np.zeros(200), storage='mcap')
    with pytest.raises(RecordingError, match=r'bag\.mcap.*jump back 2\.99 s at message #100 '
                                             r'\(stamp 1699999998\.000000 s'):
        read_pose_track(path)


def test_single_pose_glitch_is_dropped_and_noted(tmp_path: Path) -> None:
    positions = _line()
    positions[120, 1] += 0.4  # one pose 0.4 m off, then back
    path = write_pose_bag(tmp_path / 'bag.mcap', positions, storage='mcap')
    track = read_pose_track(path)
    assert len(track) == 199
    assert_array_equal(track.positions, np.delete(positions, 120, axis=0))
    assert any('dropped 1 pose(s) that jump away and straight back' in note
               and '#120 (t = 1700000001.200000 s)' in note for note in track.notes)


@pytest.mark.parametrize('fast', [True, False])
def test_position_jump_is_refused_naming_pose_and_stamp(tmp_path: Path, fast: bool) -> None:
    positions = _line()
    positions[100:, 1] += 0.37  # a 0.37 m jump within one 10 ms sample, and it stays
    path = write_pose_bag(tmp_path / 'bag.mcap', positions, storage='mcap')
    with pytest.raises(RecordingError, match=r'bag\.mcap.*jumps 0\.37\d* m in 0\.01 s at pose '
                                             r'#100 \(t = 1700000001\.000000 s'):
        read_pose_track(path, fast=fast)


def test_kept_jumps_are_returned_for_the_caller_to_judge(tmp_path: Path) -> None:
    """keep_jumps (the trainer's reading): the jump is in the track, not an error; a glitch is
    still dropped."""
    positions = _line()
    positions[100:, 1] += 0.37
    positions[150, 2] += 0.4  # and a single-pose glitch later on
    path = write_pose_bag(tmp_path / 'bag.mcap', positions, storage='mcap')
    track = read_pose_track(path, keep_jumps=True)
    assert len(track) == 199
    (jump,) = track.jumps
    assert jump.stamp == pytest.approx(1_700_000_001.0, abs=1e-6)
    assert jump.duration == pytest.approx(0.01, abs=1e-6)
    assert jump.length == pytest.approx(np.linalg.norm(positions[100] - positions[99]), rel=1e-9)
    assert any('dropped 1 pose(s) that jump away' in note for note in track.notes)
    assert read_pose_track(write_pose_bag(tmp_path / 'fine.mcap', _line(), storage='mcap'),
                           keep_jumps=True).jumps == ()


def test_ordinary_recordings_have_no_jumps(tmp_path: Path) -> None:
    # Random poses at every sample (as in the other tests here): steps are all alike.
    positions, _ = _poses(300, seed=9)
    track = read_pose_track(write_pose_bag(tmp_path / 'bag.mcap', positions, storage='mcap'))
    assert len(track) == 300 and track.notes == ()


@pytest.mark.parametrize('storage', ['mcap', 'rosbag2_sqlite3', 'ros1'])
def test_stamps_written_by_a_script_need_sample_rate(tmp_path: Path, storage: str) -> None:
    positions = _line(80)
    # Zero header stamps; a script wrote all 80 poses within 4 ms of receive time.
    receive = stamps_at_rate(80, 20_000.0)
    path = write_pose_bag(_bag(tmp_path, storage), positions, zero_stamps=True,
                          receive_times=receive, storage=storage)
    with pytest.raises(RecordingError, match=r'span only 3\.9\d* ms.*set the parameter '
                                             'sample_rate'):
        read_pose_track(path)
    track = read_pose_track(path, sample_rate=50.0)
    assert track.time_source == 'sample_rate'
    assert_allclose(track.stamps, np.arange(80) / 50.0, atol=1e-12)
    assert_array_equal(track.positions, positions)
    assert any('sample_rate 50 Hz' in note for note in track.notes)
    with pytest.raises(RecordingError, match='sample_rate must be a finite rate'):
        read_pose_track(path, sample_rate=-1.0)


@pytest.mark.parametrize('fast', [True, False])
def test_channel_renamed_in_the_data_section_is_an_error(tmp_path: Path, fast: bool) -> None:
    # Found by fuzzing: the summary said /pose, the data section (what the mcap library reads)
    # said /posd, and the fast path returned all the poses of a topic the file does not hold.
    positions, _ = _poses(40)
    path = write_pose_bag(tmp_path / 'bag.mcap', positions, storage='mcap',
                          mcap_options={'use_chunking': False})
    data = bytearray(path.read_bytes())
    channel = next(start for op, start, _ in _top_level_records(bytes(data)) if op == 0x04)
    at = data.index(b'/pose', channel)
    data[at:at + 5] = b'/posd'
    path.write_bytes(bytes(data))
    with pytest.raises(RecordingError, match=r'bag\.mcap: .*channel 1 is defined twice '
                                             r"differently \('/pos[de]' and '/pos[de]'\)"):
        read_pose_track(path, topic='/pose', fast=fast)


@pytest.mark.parametrize('fast', [True, False])
def test_schema_record_with_garbled_fields_is_an_error(tmp_path: Path, fast: bool) -> None:
    # Found by fuzzing: zeroed bytes in the data section's schema record (its fields no longer
    # fit its length); the mcap library then silently skipped the rest of the chunk, while the
    # readers took the schema from the summary and read on.
    positions, _ = _poses(40)
    path = write_pose_bag(tmp_path / 'bag.mcap', positions, storage='mcap',
                          mcap_options={'use_chunking': False})
    data = bytearray(path.read_bytes())
    schema = next(start for op, start, _ in _top_level_records(bytes(data)) if op == 0x03)
    data[schema + 9 + 2:schema + 9 + 6] = bytes(4)  # the name's length prefix
    path.write_bytes(bytes(data))
    with pytest.raises(RecordingError, match=r'bag\.mcap: .*(runs past the end of its record'
                                             r'|does not match its length)'):
        read_pose_track(path, topic='/pose', fast=fast)


def test_ros1_connection_damaged_inside_a_chunk_is_an_error(tmp_path: Path) -> None:
    # Found by fuzzing: rosbags reads ROS 1 bags through the connection records after the
    # chunks; one flipped byte in a chunk's copy gave poses the records do not hold.
    positions, _ = _poses(40)
    path = write_pose_bag(tmp_path / 'bag.bag', positions, storage='ros1',
                          extra=string_records('/chatter', ['a', 'b']))
    data = bytearray(path.read_bytes())
    at = data.index(b'topic=/pose')  # the first copy: inside the chunk
    data[at:at + 11] = b'topic=/posd'
    path.write_bytes(bytes(data))
    with pytest.raises(RecordingError, match=r'bag\.bag: .*connection \d is defined twice '
                                             'differently'):
        read_pose_track(path, topic='/pose')
