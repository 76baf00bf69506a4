"""Benchmark: PoseStamped messages per second from an MCAP bag into position arrays.

Writes a rosbag2 MCAP bag like ``ros2 bag record`` (default 1M PoseStamped at 1 kHz, ~17 min,
plus a 10 Hz second pose topic and a 10 Hz std_msgs/String topic interleaved), then reads
the 1 kHz topic in fresh subprocesses, each reporting its own time and peak memory:

* ``fast``: ``stable_vf_ros.recordings.reader.read_pose_track`` (fast MCAP path, with sorting and
  checks), also under tracemalloc for the Python-heap peak;
* ``rosbags``: the baseline, plain rosbags ``AnyReader`` + ``deserialize`` of every message of
  the topic into the same arrays;
* ``slow-topic``: the fast path reading the 10 Hz topic from the same big bag: streaming means
  its peak memory stays near one chunk, far below the file size.

Run: ``python test/benchmark_reading.py [--messages N] [--compression none|zstd]``.
Not collected by pytest; ``test/test_benchmark_reading_smoke.py`` runs a tiny size.
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import tempfile
import time
import tracemalloc
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
REPO_ROOT = HERE.parent.parent
sys.path.insert(0, str(REPO_ROOT))
sys.path.insert(0, str(HERE.parent))  # test/: bag_factory

TOPIC = '/ee_pose'
SLOW_TOPIC = '/ee_pose_slow'
FRAME = 'base_link'


def write_bag(path: Path, n_messages: int, rate_hz: float, compression: str) -> None:
    """Write the benchmark bag: ``n_messages`` at ``rate_hz`` plus 10 Hz side topics."""
    from bag_factory import POSE_STAMPED, encode_pose_stamped_cdr, ros2_typestore
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.rosbag2.enums import CompressionFormat, CompressionMode

    store = ros2_typestore()
    rng = np.random.default_rng(0)
    start_ns = 1_700_000_000 * 10**9
    stamps_ns = start_ns + np.round(np.arange(n_messages) * 1e9 / rate_hz).astype(np.int64)
    phase = np.arange(n_messages) / rate_hz
    positions = np.column_stack([0.4 + 0.2 * np.cos(phase), 0.2 * np.sin(phase),
                                 0.3 + 0.01 * rng.standard_normal(n_messages)])
    orientations = np.tile([0.0, 1.0, 0.0, 0.0], (n_messages, 1))
    step = max(1, round(rate_hz / 10.0))
    writer = Writer(path, version=9, storage_plugin=StoragePlugin.MCAP)
    if compression == 'zstd':
        writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
    string_type = store.types['std_msgs/msg/String']
    block = 100_000
    with writer:
        fast = writer.add_connection(TOPIC, POSE_STAMPED, typestore=store)
        slow = writer.add_connection(SLOW_TOPIC, POSE_STAMPED, typestore=store)
        text = writer.add_connection('/status', 'std_msgs/msg/String', typestore=store)
        for first in range(0, n_messages, block):
            part = slice(first, min(n_messages, first + block))
            payloads = encode_pose_stamped_cdr(stamps_ns[part], positions[part],
                                               orientations[part], FRAME)
            for offset, payload in enumerate(payloads):
                index = first + offset
                receive = int(stamps_ns[index]) + 300_000
                writer.write(fast, receive, payload)
                if index % step == 0:
                    writer.write(slow, receive, payload)
                    writer.write(text, receive, bytes(store.serialize_cdr(
                        string_type(data=f'tick {index}'), 'std_msgs/msg/String')))


def _read_rosbags(path: Path, topic: str) -> int:
    """Return the number of poses read with plain AnyReader + deserialize into arrays."""
    from rosbags.highlevel import AnyReader

    values: list[tuple[float, ...]] = []
    stamps: list[int] = []
    with AnyReader([path]) as reader:
        connections = [c for c in reader.connections if c.topic == topic]
        for connection, _, raw in reader.messages(connections=connections):
            msg = reader.deserialize(raw, connection.msgtype)
            p, q = msg.pose.position, msg.pose.orientation
            stamps.append(msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec)
            values.append((p.x, p.y, p.z, q.x, q.y, q.z, q.w))
    table = np.asarray(values, dtype=np.float64)
    return len(table)


def measure(path: Path, mode: str, repeat: int) -> dict[str, float]:
    """Read ``repeat`` times in this process (fast / fast-tracemalloc / rosbags / slow-topic).

    Reports the best and the first (cold: first call in a fresh process) time.
    """
    from stable_vf_ros.recordings.reader import read_pose_track

    times = []
    traced_peak = 0.0
    for _ in range(repeat):
        if mode == 'fast-tracemalloc':
            tracemalloc.start()
        started = time.perf_counter()
        if mode == 'rosbags':
            count = _read_rosbags(path, TOPIC)
        else:
            track = read_pose_track(path, topic=SLOW_TOPIC if mode == 'slow-topic' else TOPIC)
            count = len(track)
            del track
        times.append(time.perf_counter() - started)
        if mode == 'fast-tracemalloc':
            traced_peak = max(traced_peak, tracemalloc.get_traced_memory()[1] / 2**20)
            tracemalloc.stop()
    return {'messages': count, 'seconds': min(times), 'first_seconds': times[0],
            'peak_rss_mb': resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
            'tracemalloc_peak_mb': traced_peak}


def _baseline_rss_mb() -> float:
    """Peak RSS of a subprocess that only imports the reader (subtracted from the figures)."""
    code = ('import resource, stable_vf_ros.recordings.reader; '
            'print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0)')
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                         check=True, cwd=REPO_ROOT)
    return float(out.stdout.strip().splitlines()[-1])


def _run_child(path: Path, mode: str, repeat: int) -> dict[str, float]:
    out = subprocess.run([sys.executable, __file__, '--read', str(path), '--mode', mode,
                          '--repeat', str(repeat)],
                         capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main(argv: list[str] | None = None) -> int:
    """Write the bag, read it each way in subprocesses, print figures and ratios."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--messages', type=int, default=1_000_000)
    parser.add_argument('--rate', type=float, default=1000.0, help='Hz of the main topic')
    parser.add_argument('--compression', choices=('none', 'zstd'), default='none')
    parser.add_argument('--repeat', type=int, default=2,
                        help='reads per way; the best time is reported')
    parser.add_argument('--read', type=Path, help=argparse.SUPPRESS)
    parser.add_argument('--mode', default='fast', help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.read is not None:
        print(json.dumps(measure(args.read, args.mode, args.repeat)))
        return 0

    with tempfile.TemporaryDirectory(prefix='benchmark_reading_') as scratch:
        bag = Path(scratch) / 'bag'
        started = time.perf_counter()
        write_bag(bag, args.messages, args.rate, args.compression)
        file_mb = sum(f.stat().st_size for f in bag.iterdir()) / 2**20
        duration = args.messages / args.rate
        print(f'wrote {args.messages} PoseStamped ({args.rate:g} Hz, {duration:.0f} s)'
              f' + 10 Hz side topics, compression {args.compression}: {file_mb:.1f} MiB '
              f'in {time.perf_counter() - started:.1f} s')
        base_mb = _baseline_rss_mb()
        fast = _run_child(bag, 'fast', args.repeat)
        rosbags = _run_child(bag, 'rosbags', args.repeat)
        traced = _run_child(bag, 'fast-tracemalloc', 1)
        slow = _run_child(bag, 'slow-topic', 1)
    kept_mb = fast['messages'] * (1 + 3 + 4) * 8 / 2**20
    fast_rate = fast['messages'] / fast['seconds']
    rosbags_rate = rosbags['messages'] / rosbags['seconds']
    print(f'fast path (read_pose_track):   {fast_rate:12,.0f} msg/s  ({fast["messages"]} poses in '
          f'{fast["seconds"]:.2f} s; first call in a fresh process {fast["first_seconds"]:.2f} s '
          f'= {fast["messages"] / fast["first_seconds"]:,.0f} msg/s)')
    print(f'rosbags AnyReader+deserialize: {rosbags_rate:12,.0f} msg/s  ({rosbags["messages"]} '
          f'poses in {rosbags["seconds"]:.2f} s)')
    print(f'ratio fast / rosbags:          {fast_rate / rosbags_rate:12.1f} x   '
          f'(target: >= 200,000 msg/s: {"met" if fast_rate >= 200_000 else "NOT met"})')
    print(f'memory (file {file_mb:.1f} MiB, poses kept {kept_mb:.1f} MiB as float64, '
          f'interpreter+imports {base_mb:.0f} MiB RSS):')
    print(f'  fast path:   peak RSS {fast["peak_rss_mb"]:.0f} MiB '
          f'(+{fast["peak_rss_mb"] - base_mb:.0f}),'
          f' tracemalloc peak {traced["tracemalloc_peak_mb"]:.1f} MiB '
          f'= {traced["tracemalloc_peak_mb"] / max(kept_mb, 1e-9):.2f} x kept, '
          f'{traced["tracemalloc_peak_mb"] / file_mb:.2f} x file')
    print(f'  rosbags:     peak RSS {rosbags["peak_rss_mb"]:.0f} MiB '
          f'(+{rosbags["peak_rss_mb"] - base_mb:.0f})')
    print(f'  10 Hz topic from the same bag (fast path): {slow["messages"]} poses, peak RSS '
          f'{slow["peak_rss_mb"]:.0f} MiB (+{slow["peak_rss_mb"] - base_mb:.0f}) in '
          f'{slow["seconds"]:.2f} s')
    return 0


if __name__ == '__main__':
    sys.exit(main())
