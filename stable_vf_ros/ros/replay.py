"""Replay a recorded pose topic to the generator, live or offline (console script ``replay``).

Live mode (default)
    Publishes the poses of one topic of a bag (rosbag2 directory, bare ``.mcap``/``.db3``, ROS 1
    ``.bag``) as geometry_msgs/PoseStamped on ``current_pose`` with their original timing
    (receive times; ``--rate 2`` plays twice as fast), restamped with the current time unless
    ``--keep-stamps``. With ``--record OUT.mcap`` it records what the generator publishes
    (``cmd_twist``, ``cmd_pose``, ``omega_exit``, ``/diagnostics``,
    ``/stable_vf_generator/planned_path`` by default) into an MCAP file Foxglove opens.
Offline mode (``--offline --model MODEL``)
    :func:`stable_vf_ros.runtime.replay.run_offline`: the generator logic on a simulated clock
    (no DDS), poses and commands written to ``--record OUT.mcap``.

Both modes write the MCAP file atomically and refuse to replace an existing file unless
``--overwrite``. Errors name the bag, topic or field; exit code 1. DDS is configured by the
user's environment as for any ROS tool (``--ros-args`` are passed to rclpy).
"""

from __future__ import annotations

import argparse
import math
import sys
import threading
import time
from collections.abc import Callable, Sequence
from typing import Any

import rclpy
from geometry_msgs.msg import PoseStamped
from rclpy.context import Context
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from stable_vf_ros.recordings.reader import PoseMessages, read_pose_messages
from stable_vf_ros.recordings.samples import RecordingError
from stable_vf_ros.recordings.writer import McapRecorder
from stable_vf_ros.runtime.replay import (
    BOOL,
    GENERATOR_NODE_NAME,
    POSE_STAMPED,
    TWIST_STAMPED,
    ReplayError,
    load_generator_parameters,
    open_recorder,
    run_offline,
)

NODE_NAME = 'stable_vf_replay'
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
RECORD_QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
# omega_exit is latched (transient local) by the generator: hear the value it holds.
LATCHED_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)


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


def run_live(poses: PoseMessages, *, publish_topic: str, rate: float, keep_stamps: bool,
             record: str | None, record_topics: Sequence[str], overwrite: bool,
             wait_for_subscriber: float, linger: float, ros_args: Sequence[str] | None) -> int:
    """Publish the poses with their timing; optionally record the generator's output.

    Returns
    -------
    int
        Number of poses published.
    """
    recorder = open_recorder(record, overwrite=overwrite) if record else None
    explicit: dict[str, str] = {}
    topics: list[str] = []
    for item in record_topics:
        name, _, msgtype = item.partition(':')
        if msgtype:
            explicit[name] = msgtype
        topics.append(name)
    context = Context()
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
                qos = LATCHED_QOS if msgtype == BOOL else RECORD_QOS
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
               '  replay demo_bag --topic /pose --offline --model model.json --record off.mcap'
               ' -p rate_hz:=200')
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
    parser.add_argument('-p', '--param', action='append', default=[], metavar='NAME:=VALUE',
                        help='generator parameter override (offline), repeatable, as ros2 run '
                             'takes it: -p rate_hz:=200 (the old NAME=VALUE is deprecated)')
    return parser


def split_ros_args(arguments: Sequence[str]) -> tuple[list[str], list[str]]:
    """Split a command line into replay's own arguments and its ``--ros-args ... [--]`` ones.

    Not rclpy's ``remove_ros_args``: rcl also takes a ``NAME:=VALUE`` outside ``--ros-args``
    as a (legacy) remapping, and would swallow the offline ``-p NAME:=VALUE`` overrides.

    Returns
    -------
    (list of str, list of str)
        The arguments for argparse (program name first) and those for rclpy (each section
        with its ``--ros-args``).
    """
    own: list[str] = []
    ros: list[str] = []
    inside = False
    for item in arguments:
        if item == '--ros-args':
            inside = True
            ros.append(item)
        elif inside and item == '--':
            inside = False
        else:
            (ros if inside else own).append(item)
    return own, ros


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``replay``; return the exit code (0 success, 1 error, 2 usage)."""
    own, ros_args = split_ros_args(sys.argv if argv is None else ['replay', *argv])
    options = build_parser().parse_args(own[1:])
    try:
        if not math.isfinite(options.rate) or options.rate <= 0.0:
            raise ReplayError(f'--rate must be > 0, got {options.rate}')
        if options.offline:
            if not options.model or not options.record:
                raise ReplayError('--offline needs --model MODEL and --record OUT.mcap')
            parameters = load_generator_parameters(
                options.params_file, options.param,
                warn=lambda line: print(f'replay: warning: {line}', file=sys.stderr))
            counts = run_offline(options.bag, options.topic, options.model, options.record,
                                 parameters=parameters, overwrite=options.overwrite)
            print(f'wrote {options.record}: ' + ', '.join(f'{t}: {n}' for t, n in counts.items()))
            return 0
        poses = read_pose_messages(options.bag, options.topic)
        published = run_live(
            poses, publish_topic=options.publish_topic, rate=options.rate,
            keep_stamps=options.keep_stamps, record=options.record,
            record_topics=options.record_topics, overwrite=options.overwrite,
            wait_for_subscriber=options.wait_for_subscriber, linger=options.linger,
            ros_args=[own[0], *ros_args])
        print(f'published {published} poses from {options.bag} {options.topic}')
        return 0
    except (ReplayError, RecordingError) as error:
        print(f'replay: error: {error}', file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 130


if __name__ == '__main__':
    sys.exit(main())
