"""Replay a recorded pose topic to the generator, live or offline (console script ``replay``).

Live mode (default)
    Publishes the poses of one topic of a bag (rosbag2 directory, bare ``.mcap``/``.db3``, ROS 1
    ``.bag``) as geometry_msgs/PoseStamped on ``current_pose`` with their original timing
    (receive times; ``--rate 2`` plays twice as fast), restamped with the current time unless
    ``--keep-stamps``. With ``--record OUT.mcap`` it records what the generator publishes
    (``cmd_twist``, ``cmd_pose``, ``omega_exit``, ``/diagnostics``,
    ``/stable_vf_generator/planned_path`` by default) into an MCAP file Foxglove opens.
Offline mode (``--offline --model MODEL``)
    Feeds the bag's poses through :class:`~stable_vf_ros.runtime.supervisor.GeneratorLogic` on a
    simulated clock (no DDS) and writes the poses and the commands it would have published, at
    ``rate_hz``, to ``--record OUT.mcap``, for regression comparisons.

Both modes write the MCAP file atomically (temporary file, then rename) and refuse to replace
an existing file unless ``--overwrite``. Errors name the bag, topic or field; exit code 1.
"""

from __future__ import annotations

import argparse
import math
import os
import pathlib
import sys
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any, BinaryIO

import numpy as np
import yaml
from numpy.typing import NDArray

from stable_vf_ros.runtime.supervisor import (
    Command,
    GeneratorConfig,
    GeneratorConfigError,
    GeneratorLogic,
)

NODE_NAME = 'stable_vf_replay'
GENERATOR_NODE_NAME = 'stable_vf_generator'
POSE_STAMPED = 'geometry_msgs/msg/PoseStamped'
TWIST_STAMPED = 'geometry_msgs/msg/TwistStamped'
BOOL = 'std_msgs/msg/Bool'
#: Pose-like message types the replay can read, and where the pose sits in each.
READABLE_TYPES = (POSE_STAMPED, 'geometry_msgs/msg/PoseWithCovarianceStamped',
                  'nav_msgs/msg/Odometry', 'geometry_msgs/msg/TransformStamped')
#: Message type of each topic the live recorder knows by its last name component.
RECORD_TYPES = {
    'cmd_twist': TWIST_STAMPED,
    'cmd_pose': POSE_STAMPED,
    'omega_exit': BOOL,
    'diagnostics': 'diagnostic_msgs/msg/DiagnosticArray',
    'planned_path': 'nav_msgs/msg/Path',
    'current_pose': POSE_STAMPED,
}
DEFAULT_RECORD_TOPICS = ('cmd_twist', 'cmd_pose', 'omega_exit', '/diagnostics',
                         f'/{GENERATOR_NODE_NAME}/planned_path')


class ReplayError(RuntimeError):
    """The replay cannot run; the message names the bag, topic, field or file."""


@dataclass(frozen=True)
class RecordedPoses:
    """One pose topic of a bag, in receive order.

    Attributes
    ----------
    topic : str
        Topic name in the bag.
    receive_ns : array, shape (n,)
        Receive (log) times, int64 nanoseconds.
    stamp_ns : array, shape (n,)
        Header stamps, int64 nanoseconds.
    frame_ids : tuple of str
        ``header.frame_id`` of each message.
    positions : array, shape (n, 3)
        Positions (NaN kept: replaying bad data is a use case).
    orientations : array, shape (n, 4)
        Quaternions x, y, z, w.
    """

    topic: str
    receive_ns: NDArray[np.int64]
    stamp_ns: NDArray[np.int64]
    frame_ids: tuple[str, ...]
    positions: NDArray[np.float64]
    orientations: NDArray[np.float64]

    def __len__(self) -> int:
        return int(self.receive_ns.size)


# ------------------------------------------------------------------------------ reading
def _ros2_typestore() -> Any:
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


def _pose_fields(msg: Any, msgtype: str) -> tuple[Any, Any]:
    """Return (position-like, orientation-like) objects of a pose-like message."""
    if msgtype == POSE_STAMPED:
        return msg.pose.position, msg.pose.orientation
    if msgtype == 'geometry_msgs/msg/TransformStamped':
        return msg.transform.translation, msg.transform.rotation
    return msg.pose.pose.position, msg.pose.pose.orientation


def read_recorded_poses(bag: str | os.PathLike[str], topic: str) -> RecordedPoses:
    """Read every message of a pose-like topic from a bag, keeping NaN and frame ids.

    Parameters
    ----------
    bag : path
        rosbag2 directory, bare ``.mcap`` / ``.db3`` file or ROS 1 ``.bag`` file.
    topic : str
        Topic to read; its type must be one of :data:`READABLE_TYPES`.

    Returns
    -------
    RecordedPoses
        The poses in receive order.

    Raises
    ------
    ReplayError
        Missing or unreadable bag, absent topic (the pose-like topics present are listed),
        unsupported type, or no message.
    """
    from rosbags.highlevel import AnyReader

    path = pathlib.Path(bag)
    if not path.exists():
        raise ReplayError(f'bag {str(path)!r} does not exist')
    try:
        with AnyReader([path], default_typestore=_ros2_typestore()) as reader:
            connections = [c for c in reader.connections if c.topic == topic]
            if not connections:
                candidates = sorted({c.topic for c in reader.connections
                                     if c.msgtype in READABLE_TYPES})
                raise ReplayError(
                    f'bag {str(path)!r} has no topic {topic!r}; pose-like topics in it: '
                    f'{candidates or "none"}')
            msgtype = connections[0].msgtype
            if msgtype not in READABLE_TYPES:
                raise ReplayError(
                    f'topic {topic!r} in bag {str(path)!r} is {msgtype}, not one of '
                    f'{READABLE_TYPES}')
            receive, stamps, frames, positions, orientations = [], [], [], [], []
            for connection, log_time, raw in reader.messages(connections=connections):
                msg = reader.deserialize(raw, connection.msgtype)
                position, orientation = _pose_fields(msg, connection.msgtype)
                receive.append(int(log_time))
                stamps.append(int(msg.header.stamp.sec) * 1_000_000_000
                              + int(msg.header.stamp.nanosec))
                frames.append(str(msg.header.frame_id))
                positions.append((position.x, position.y, position.z))
                orientations.append((orientation.x, orientation.y, orientation.z,
                                     orientation.w))
    except ReplayError:
        raise
    except Exception as error:  # rosbags raises many types for damaged files
        raise ReplayError(f'cannot read bag {str(path)!r}: {error}') from error
    if not receive:
        raise ReplayError(f'topic {topic!r} in bag {str(path)!r} has no messages')
    order = np.argsort(np.asarray(receive, dtype=np.int64), kind='stable')
    return RecordedPoses(
        topic=topic,
        receive_ns=np.asarray(receive, dtype=np.int64)[order],
        stamp_ns=np.asarray(stamps, dtype=np.int64)[order],
        frame_ids=tuple(frames[i] for i in order),
        positions=np.asarray(positions, dtype=float).reshape(-1, 3)[order],
        orientations=np.asarray(orientations, dtype=float).reshape(-1, 4)[order])


# ------------------------------------------------------------------------------ MCAP output
class McapRecorder:
    """Write CDR messages to an MCAP file (ros2msg schemas) atomically.

    Parameters
    ----------
    path : path
        Output file; created on :meth:`close` by renaming a temporary file next to it.
    overwrite : bool
        Replace an existing file.

    Raises
    ------
    ReplayError
        When the file exists and ``overwrite`` is false, or its directory does not exist.
    """

    def __init__(self, path: str | os.PathLike[str], *, overwrite: bool = False) -> None:
        from mcap.writer import CompressionType
        from mcap.writer import Writer as McapWriter

        self.path = pathlib.Path(path)
        if self.path.exists() and not overwrite:
            raise ReplayError(f'output {str(self.path)!r} exists (pass --overwrite to replace it)')
        if not self.path.parent.is_dir():
            raise ReplayError(f'output directory {str(self.path.parent)!r} does not exist')
        self._temp = self.path.with_name(f'.{self.path.name}.{os.getpid()}.partial')
        self._stream: BinaryIO = self._temp.open('wb')
        self._writer = McapWriter(self._stream, compression=CompressionType.ZSTD)
        self._writer.start(profile='ros2', library='stable_vf_ros-replay')
        self._store = _ros2_typestore()
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._sequence = 0
        self._closed = False
        self._lock = threading.Lock()
        self.counts: dict[str, int] = {}

    def add_topic(self, topic: str, msgtype: str) -> None:
        """Register a channel (idempotent)."""
        with self._lock:
            if topic in self._channels:
                return
            if msgtype not in self._schemas:
                msgdef, _ = self._store.generate_msgdef(msgtype, ros_version=2)
                self._schemas[msgtype] = self._writer.register_schema(
                    msgtype, 'ros2msg', msgdef.encode())
            self._channels[topic] = self._writer.register_channel(
                topic, 'cdr', self._schemas[msgtype])
            self.counts[topic] = 0

    def write_cdr(self, topic: str, log_time_ns: int, data: bytes) -> None:
        """Write one serialized message on a registered topic (dropped once closed)."""
        with self._lock:
            if self._closed:
                return  # a subscription callback racing the end of the recording
            self._writer.add_message(self._channels[topic], int(log_time_ns), bytes(data),
                                     int(log_time_ns), self._sequence)
            self._sequence += 1
            self.counts[topic] += 1

    def write_message(self, topic: str, msgtype: str, log_time_ns: int, message: Any) -> None:
        """Serialize a rosbags message object and write it."""
        self.add_topic(topic, msgtype)
        self.write_cdr(topic, log_time_ns, self._store.serialize_cdr(message, msgtype))

    @property
    def types(self) -> Any:
        """The rosbags message classes by type name (``types['std_msgs/msg/Bool']``)."""
        return self._store.types

    def close(self) -> pathlib.Path:
        """Finish the file and move it into place; return its path."""
        with self._lock:
            self._closed = True
            self._writer.finish()
            self._stream.close()
            os.replace(self._temp, self.path)
        return self.path

    def abort(self) -> None:
        """Drop the partial file."""
        self._closed = True
        try:
            self._stream.close()
        finally:
            self._temp.unlink(missing_ok=True)


def _msg_class(recorder: McapRecorder, msgtype: str) -> Any:
    return recorder.types[msgtype]


def _time_msg(recorder: McapRecorder, ns: int) -> Any:
    return _msg_class(recorder, 'builtin_interfaces/msg/Time')(
        sec=int(ns // 1_000_000_000), nanosec=int(ns % 1_000_000_000))


def _header(recorder: McapRecorder, ns: int, frame_id: str) -> Any:
    return _msg_class(recorder, 'std_msgs/msg/Header')(stamp=_time_msg(recorder, ns),
                                                        frame_id=frame_id)


def _vector3(recorder: McapRecorder, values: Sequence[float]) -> Any:
    return _msg_class(recorder, 'geometry_msgs/msg/Vector3')(
        x=float(values[0]), y=float(values[1]), z=float(values[2]))


def _pose_stamped(recorder: McapRecorder, ns: int, frame_id: str, position: Sequence[float],
                  orientation: Sequence[float]) -> Any:
    point = _msg_class(recorder, 'geometry_msgs/msg/Point')(
        x=float(position[0]), y=float(position[1]), z=float(position[2]))
    quaternion = _msg_class(recorder, 'geometry_msgs/msg/Quaternion')(
        x=float(orientation[0]), y=float(orientation[1]), z=float(orientation[2]),
        w=float(orientation[3]))
    pose = _msg_class(recorder, 'geometry_msgs/msg/Pose')(position=point, orientation=quaternion)
    return _msg_class(recorder, POSE_STAMPED)(header=_header(recorder, ns, frame_id), pose=pose)


def _command_message(recorder: McapRecorder, ns: int, frame_id: str,
                     command: Command) -> tuple[str, str, Any]:
    if command.kind == 'twist':
        twist = _msg_class(recorder, 'geometry_msgs/msg/Twist')(
            linear=_vector3(recorder, command.linear), angular=_vector3(recorder, command.angular))
        return '/cmd_twist', TWIST_STAMPED, _msg_class(recorder, TWIST_STAMPED)(
            header=_header(recorder, ns, frame_id), twist=twist)
    return '/cmd_pose', POSE_STAMPED, _pose_stamped(recorder, ns, frame_id, command.position,
                                                    command.orientation)


# ------------------------------------------------------------------------------ offline mode
def load_generator_parameters(params_file: str | None,
                              overrides: Sequence[str]) -> dict[str, Any]:
    """Read generator parameters from a ROS params file and ``name=value`` overrides.

    Parameters
    ----------
    params_file : str or None
        YAML with ``stable_vf_generator: ros__parameters:`` (like ``config/generator.yaml``).
    overrides : sequence of str
        ``name=value`` pairs, values parsed as YAML (``rate_hz=200``, ``output=pose``).

    Returns
    -------
    dict
        Parameter values by name (only those given).
    """
    values: dict[str, Any] = {}
    if params_file:
        try:
            document = yaml.safe_load(pathlib.Path(params_file).read_text()) or {}
        except (OSError, yaml.YAMLError) as error:
            raise ReplayError(f'cannot read params file {params_file!r}: {error}') from error
        section = None
        for key in (GENERATOR_NODE_NAME, f'/{GENERATOR_NODE_NAME}', '/**'):
            if isinstance(document, dict) and isinstance(document.get(key), dict):
                section = document[key].get('ros__parameters')
                break
        if not isinstance(section, dict):
            raise ReplayError(f'params file {params_file!r} has no '
                              f'{GENERATOR_NODE_NAME}: ros__parameters: section')
        values.update(section)
    for item in overrides:
        name, separator, text = item.partition('=')
        if not separator or not name:
            raise ReplayError(f'parameter override {item!r} is not name=value')
        values[name] = yaml.safe_load(text)
    return values


def config_from_parameters(values: dict[str, Any]) -> GeneratorConfig:
    """Build a :class:`GeneratorConfig` from generator parameter values (others ignored)."""
    fields = set(GeneratorConfig.__dataclass_fields__)
    settings = {name: value for name, value in values.items() if name in fields}
    defaults = GeneratorConfig()
    for name, value in list(settings.items()):
        # YAML says 100 for 100.0; the dataclass is typed, keep the default's type.
        default = getattr(defaults, name)
        if isinstance(default, float) and isinstance(value, int) and not isinstance(value, bool):
            settings[name] = float(value)
    try:
        return GeneratorConfig(**settings)
    except GeneratorConfigError as error:
        raise ReplayError(str(error)) from error


def simulate(logic_factory: Callable[[Callable[[], float]], GeneratorLogic],
             poses: RecordedPoses, rate_hz: float, *, tail_s: float
             ) -> Iterator[tuple[str, int, Any]]:
    """Run the logic on the bag's receive times; yield what the node would publish.

    Poses are delivered at their receive times, ticks happen every ``1 / rate_hz`` from the
    first pose on, until ``tail_s`` after the last pose (so the stale-pose stop shows).

    Parameters
    ----------
    logic_factory : callable
        Builds the logic from the simulated clock.
    poses : RecordedPoses
        Input poses.
    rate_hz : float
        Tick rate.
    tail_s : float
        Simulated time after the last pose.

    Yields
    ------
    (kind, time_ns, payload)
        ``('pose', t, index)``, ``('command', t, Command copy)`` or ``('omega_exit', t, bool)``.
    """
    now = [0.0]
    logic = logic_factory(lambda: now[0])
    start_ns = int(poses.receive_ns[0])
    period_ns = round(1e9 / rate_hz)
    end_ns = int(poses.receive_ns[-1]) + round(tail_s * 1e9)
    tick_ns = start_ns
    index = 0
    n_poses = len(poses)

    def drain(t_ns: int) -> Iterator[tuple[str, int, Any]]:
        for event in logic.drain_events():
            if event.omega_exit is not None:
                yield 'omega_exit', t_ns, event.omega_exit

    yield from drain(start_ns)
    while tick_ns <= end_ns:
        # Poses received up to (and at) this tick come first, as in the node's executor.
        while index < n_poses and poses.receive_ns[index] <= tick_ns:
            t_ns = int(poses.receive_ns[index])
            now[0] = (t_ns - start_ns) * 1e-9
            logic.on_pose(poses.frame_ids[index], poses.positions[index],
                          poses.orientations[index])
            yield 'pose', t_ns, index
            yield from drain(t_ns)
            index += 1
        now[0] = (tick_ns - start_ns) * 1e-9
        command = logic.tick()
        if command is not None:
            yield 'command', tick_ns, Command(
                kind=command.kind, linear=command.linear.copy(), angular=command.angular.copy(),
                position=command.position.copy(), orientation=command.orientation.copy(),
                is_stop=command.is_stop)
        yield from drain(tick_ns)
        tick_ns += period_ns


def run_offline(bag: str, topic: str, model_path: str, output: str, *,
                parameters: dict[str, Any], overwrite: bool = False) -> dict[str, int]:
    """Write the commands the generator logic would publish for a bag's poses to MCAP.

    Parameters
    ----------
    bag, topic : str
        Recording and its pose topic.
    model_path : str
        Model file.
    output : str
        MCAP file to write.
    parameters : dict
        Generator parameters (see ``config/generator.yaml``).
    overwrite : bool
        Replace an existing output.

    Returns
    -------
    dict of str to int
        Messages written per topic.
    """
    from stable_vf_ros import load_model

    config = config_from_parameters(parameters)
    try:
        model = load_model(model_path)
    except (OSError, ValueError) as error:
        raise ReplayError(f'cannot load model {model_path!r}: {error}') from error
    poses = read_recorded_poses(bag, topic)
    try:
        frame_probe = GeneratorLogic(model, config)
    except GeneratorConfigError as error:
        raise ReplayError(f'{error} (model {model_path!r})') from error
    frame_id = frame_probe.frame_id
    recorder = McapRecorder(output, overwrite=overwrite)
    try:
        events = simulate(lambda clock: GeneratorLogic(model, config, clock=clock), poses,
                          config.rate_hz, tail_s=config.pose_timeout + 3.0 / config.rate_hz)
        for kind, t_ns, payload in events:
            if kind == 'pose':
                recorder.write_message('/current_pose', POSE_STAMPED, t_ns, _pose_stamped(
                    recorder, int(poses.stamp_ns[payload]), poses.frame_ids[payload],
                    poses.positions[payload], poses.orientations[payload]))
            elif kind == 'command':
                name, msgtype, message = _command_message(recorder, t_ns, frame_id, payload)
                recorder.write_message(name, msgtype, t_ns, message)
            else:
                recorder.write_message('/omega_exit', BOOL, t_ns,
                                       _msg_class(recorder, BOOL)(data=bool(payload)))
        recorder.close()
    except BaseException:
        recorder.abort()
        raise
    return dict(recorder.counts)


# ------------------------------------------------------------------------------ live mode
def ensure_loopback_profile() -> None:
    """Point Fast DDS at the package's loopback profile unless the caller chose one."""
    if os.environ.get('FASTDDS_DEFAULT_PROFILES_FILE') or os.environ.get(
            'FASTRTPS_DEFAULT_PROFILES_FILE'):
        profile = (os.environ.get('FASTDDS_DEFAULT_PROFILES_FILE')
                   or os.environ['FASTRTPS_DEFAULT_PROFILES_FILE'])
    else:
        profile = str(default_loopback_profile())
    # Fast DDS 2.14 (Jazzy) reads FASTRTPS_*, 3.x reads FASTDDS_*: set both to the same file.
    os.environ['FASTDDS_DEFAULT_PROFILES_FILE'] = profile
    os.environ['FASTRTPS_DEFAULT_PROFILES_FILE'] = profile


def default_loopback_profile() -> pathlib.Path:
    """Return the shipped loopback profile (share dir when installed, else the source tree)."""
    try:
        from ament_index_python.packages import get_package_share_directory

        candidate = pathlib.Path(get_package_share_directory('stable_vf_ros')) / 'config' / \
            'fastdds_loopback.xml'
        if candidate.exists():
            return candidate
    except (ImportError, LookupError, ValueError):
        pass
    candidate = pathlib.Path(__file__).resolve().parent.parent / 'config' / 'fastdds_loopback.xml'
    if not candidate.exists():
        raise ReplayError('cannot find config/fastdds_loopback.xml: set '
                          'FASTDDS_DEFAULT_PROFILES_FILE')
    return candidate


def _record_type(topic: str, explicit: dict[str, str]) -> str:
    if topic in explicit:
        return explicit[topic]
    msgtype = RECORD_TYPES.get(topic.rstrip('/').rsplit('/', 1)[-1])
    if msgtype is None:
        raise ReplayError(f'unknown type of record topic {topic!r}: give it as '
                          f'{topic}:pkg/msg/Type')
    return msgtype


def _ros_message_class(msgtype: str) -> Any:
    package, _, name = msgtype.split('/')
    module = __import__(f'{package}.msg', fromlist=[name])
    return getattr(module, name)


def run_live(poses: RecordedPoses, *, publish_topic: str, rate: float, keep_stamps: bool,
             record: str | None, record_topics: Sequence[str], overwrite: bool,
             wait_for_subscriber: float, linger: float, ros_args: Sequence[str] | None) -> int:
    """Publish the poses with their timing; optionally record the generator's output.

    Returns
    -------
    int
        Number of poses published.
    """
    ensure_loopback_profile()
    import rclpy
    from geometry_msgs.msg import PoseStamped
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    recorder = McapRecorder(record, overwrite=overwrite) if record else None
    explicit: dict[str, str] = {}
    topics: list[str] = []
    for item in record_topics:
        name, _, msgtype = item.partition(':')
        if msgtype:
            explicit[name] = msgtype
        topics.append(name)
    context = rclpy.Context()
    rclpy.init(args=list(ros_args) if ros_args else None, context=context)
    node = Node(NODE_NAME, context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    spinner = threading.Thread(target=_spin_quietly, args=(executor,), daemon=True)
    published = 0
    try:
        if recorder is not None:
            for topic in topics:
                msgtype = _record_type(topic, explicit)
                resolved = node.resolve_topic_name(topic)
                recorder.add_topic(resolved, msgtype)
                qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
                if msgtype == BOOL:
                    qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
                node.create_subscription(
                    _ros_message_class(msgtype), topic, _make_recorder_callback(
                        recorder, resolved), qos, raw=True)
        publisher = node.create_publisher(PoseStamped, publish_topic, 10)
        spinner.start()
        deadline = time.monotonic() + wait_for_subscriber
        while publisher.get_subscription_count() == 0 and time.monotonic() < deadline:
            time.sleep(0.01)
        if publisher.get_subscription_count() == 0:
            node.get_logger().warning(f'no subscriber on {publisher.topic_name} after '
                                      f'{wait_for_subscriber} s: publishing anyway')
        message = PoseStamped()
        start = time.monotonic()
        first_ns = int(poses.receive_ns[0])
        for i in range(len(poses)):
            due = start + (int(poses.receive_ns[i]) - first_ns) * 1e-9 / rate
            delay = due - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            if keep_stamps:
                stamp = int(poses.stamp_ns[i])
                message.header.stamp.sec, message.header.stamp.nanosec = (
                    stamp // 1_000_000_000, stamp % 1_000_000_000)
            else:
                message.header.stamp = node.get_clock().now().to_msg()
            message.header.frame_id = poses.frame_ids[i]
            p, q = poses.positions[i], poses.orientations[i]
            position, orientation = message.pose.position, message.pose.orientation
            position.x, position.y, position.z = float(p[0]), float(p[1]), float(p[2])
            orientation.x, orientation.y, orientation.z, orientation.w = (
                float(q[0]), float(q[1]), float(q[2]), float(q[3]))
            publisher.publish(message)
            published += 1
        time.sleep(max(linger, 0.0))
        if recorder is not None:
            recorder.close()
            counts = ', '.join(f'{t}: {n}' for t, n in recorder.counts.items())
            node.get_logger().info(f'recorded {recorder.path} ({counts})')
            recorder = None
    finally:
        if recorder is not None:
            recorder.abort()
        executor.shutdown(timeout_sec=1.0)
        node.destroy_node()
        context.try_shutdown()
        if spinner.is_alive():
            spinner.join(timeout=2.0)
    return published


def _spin_quietly(executor: Any) -> None:
    from rclpy.executors import ExternalShutdownException

    try:
        executor.spin()
    except (ExternalShutdownException, KeyboardInterrupt):
        pass
    except Exception:  # the context is shut down while spinning at exit
        if executor.context.ok():
            raise


def _make_recorder_callback(recorder: McapRecorder, topic: str) -> Callable[[bytes], None]:
    def callback(data: bytes) -> None:
        recorder.write_cdr(topic, time.time_ns(), data)

    return callback


# ------------------------------------------------------------------------------ command line
def build_parser() -> argparse.ArgumentParser:
    """Return the command-line parser of ``replay``."""
    parser = argparse.ArgumentParser(
        prog='replay', description=__doc__.split('\n\n')[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog='examples:\n'
               '  replay demo_bag --topic /pose --record out.mcap\n'
               '  replay demo_bag --topic /pose --offline --model model.json --record off.mcap')
    parser.add_argument('bag', help='rosbag2 directory, .mcap, .db3 or ROS 1 .bag file')
    parser.add_argument('--topic', required=True, help='pose topic in the bag')
    parser.add_argument('--publish-topic', default='current_pose',
                        help='topic to publish the poses on (live; default current_pose)')
    parser.add_argument('--rate', type=float, default=1.0,
                        help='playback speed factor (live; 2 = twice as fast)')
    parser.add_argument('--keep-stamps', action='store_true',
                        help='keep the recorded header stamps (live; default: now)')
    parser.add_argument('--record', help='MCAP file to write (live: what the generator '
                                         'publishes; offline: poses and commands)')
    parser.add_argument('--record-topics', nargs='+', default=list(DEFAULT_RECORD_TOPICS),
                        help='topics to record live (name or name:pkg/msg/Type)')
    parser.add_argument('--overwrite', action='store_true', help='replace an existing output')
    parser.add_argument('--wait-for-subscriber', type=float, default=5.0,
                        help='seconds to wait for the generator to subscribe (live)')
    parser.add_argument('--linger', type=float, default=0.5,
                        help='seconds to keep recording after the last pose (live)')
    parser.add_argument('--offline', action='store_true',
                        help='run the generator logic on the poses without DDS')
    parser.add_argument('--model', help='model file (offline)')
    parser.add_argument('--params-file', help='generator parameters YAML (offline)')
    parser.add_argument('-p', '--param', action='append', default=[], metavar='NAME=VALUE',
                        help='generator parameter override (offline), repeatable')
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``replay``; return the exit code (0 success, 1 error, 2 usage)."""
    arguments = list(sys.argv[1:] if argv is None else argv)
    ros_args: list[str] = []
    if '--ros-args' in arguments:
        split = arguments.index('--ros-args')
        arguments, ros_args = arguments[:split], arguments[split:]
    options = build_parser().parse_args(arguments)
    try:
        if not math.isfinite(options.rate) or options.rate <= 0.0:
            raise ReplayError(f'--rate must be > 0, got {options.rate}')
        if options.offline:
            if not options.model or not options.record:
                raise ReplayError('--offline needs --model MODEL and --record OUT.mcap')
            parameters = load_generator_parameters(options.params_file, options.param)
            counts = run_offline(options.bag, options.topic, options.model, options.record,
                                 parameters=parameters, overwrite=options.overwrite)
            print(f'wrote {options.record}: ' + ', '.join(f'{t}: {n}' for t, n in counts.items()))
            return 0
        poses = read_recorded_poses(options.bag, options.topic)
        published = run_live(
            poses, publish_topic=options.publish_topic, rate=options.rate,
            keep_stamps=options.keep_stamps, record=options.record,
            record_topics=options.record_topics, overwrite=options.overwrite,
            wait_for_subscriber=options.wait_for_subscriber, linger=options.linger,
            ros_args=['replay', *ros_args] if ros_args else None)
        print(f'published {published} poses from {options.bag} {options.topic}')
        return 0
    except ReplayError as error:
        print(f'replay: error: {error}', file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 130


if __name__ == '__main__':
    sys.exit(main())
