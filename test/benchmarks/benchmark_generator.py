"""Benchmark of the generator node: rate, jitter, tick cost, latency and CPU (real rclpy, loopback).

Run from the repository root::

    python test/benchmarks/benchmark_generator.py               # 30 s per phase
    python test/benchmarks/benchmark_generator.py --duration 5  # quicker
    python test/benchmarks/benchmark_generator.py --smoke       # tiny run (part of the suite)

Phases, one after the other in this run (each publisher in its own process; this process is the
observer, so latency is measured by a second process):

1. ``bare``: a bare rclpy timer (SingleThreadedExecutor) publishing TwistStamped at 1 kHz;
2. ``thread``: the generator at 1 kHz with its dedicated loop thread (opt-in ``timer_mode``);
3. ``executor``: the generator at 1 kHz on an rclpy timer in a SingleThreadedExecutor;
4. ``100hz``: the generator at its default rate and timer mode (100 Hz, executor);
5. ``flood``: the same while a second process floods ``current_pose`` with ``--flood-rate``
   (default 10 kHz) poses per second: the command rate must hold.

The observer publishes poses (distinct random positions in Omega) at ``--pose-rate``, by
default half the command rate of the phase, with random spacing (0.5 to 1.5 pose periods):
every pose then lives for at least one tick, so every pose is commanded, and its phase
relative to the ticks is uniform, so the latency is not biased. About every second tick
evaluates the field for a new pose. The observer records every
command. Rate and period jitter come from the publisher's own tick times (monotonic clock,
measuring window only); the delivered rate counts what the observer received. Latency: from
publishing a pose to the first received command whose twist equals the field at that pose. The
tick cost is measured inside the generator's tick (``GeneratorNode.tick_log``: the logic's
field + state machine, not the publish). CPU: utime + stime of the publisher process from
/proc over the measuring window, in % of one core.

The script loads the loopback Fast DDS profile (``config/fastdds_loopback.xml``) and picks a
ROS_DOMAIN_ID of its own unless they are set.
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import subprocess
import sys
import tempfile
import time
from typing import Any

REPO_ROOT = pathlib.Path(__file__).resolve().parent.parent.parent
if str(REPO_ROOT) not in sys.path:
    sys.path.insert(0, str(REPO_ROOT))
sys.path.insert(0, str(REPO_ROOT / 'test'))  # spiral_demos


def configure_dds_environment() -> None:
    """Loopback profile (both variable names) and a domain of our own, unless already set."""
    profile = (os.environ.get('FASTDDS_DEFAULT_PROFILES_FILE')
               or os.environ.get('FASTRTPS_DEFAULT_PROFILES_FILE')
               or str(REPO_ROOT / 'config' / 'fastdds_loopback.xml'))
    os.environ['FASTDDS_DEFAULT_PROFILES_FILE'] = profile
    os.environ['FASTRTPS_DEFAULT_PROFILES_FILE'] = profile
    os.environ.setdefault('ROS_DOMAIN_ID', str(220 + os.getpid() % 13))
    os.environ.setdefault('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp')
    os.environ.pop('ROS_LOCALHOST_ONLY', None)


configure_dds_environment()

import numpy as np  # noqa: E402

CLOCK_TICKS = os.sysconf('SC_CLK_TCK')


def stop_requested_after(run_s: float, on_start: Any = None) -> Any:
    """Return a predicate: True after ``run_s`` s or once the observer writes ``stop``.

    A ``start`` line from the observer (the measuring window opens) calls ``on_start``.
    """
    import threading

    stop = threading.Event()

    def read_commands() -> None:
        for line in sys.stdin:
            if line.strip() == 'start' and on_start is not None:
                on_start()
            elif line.strip() == 'stop':
                break
        stop.set()

    threading.Thread(target=read_commands, daemon=True).start()
    end = time.monotonic() + run_s
    return lambda: stop.is_set() or time.monotonic() >= end


# ------------------------------------------------------------------------------ publisher roles
def run_bare(rate_hz: float, run_s: float) -> dict[str, Any]:
    """A bare rclpy timer publishing TwistStamped: the baseline."""
    import rclpy
    from geometry_msgs.msg import TwistStamped
    from rclpy.executors import SingleThreadedExecutor

    rclpy.init()
    node = rclpy.create_node('benchmark_bare_timer')
    publisher = node.create_publisher(TwistStamped, 'cmd_twist', 10)
    message = TwistStamped()
    message.header.frame_id = 'world'
    log: list[int] = []

    def tick() -> None:
        log.append(time.monotonic_ns())
        message.header.stamp = node.get_clock().now().to_msg()
        message.twist.linear.x = 0.1
        publisher.publish(message)

    node.create_timer(1.0 / rate_hz, tick)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    window: list[int] = [0]

    def window_opens() -> None:
        window[0] = len(log)

    done = stop_requested_after(run_s, on_start=window_opens)
    while not done():
        executor.spin_once(timeout_sec=0.1)
    node.destroy_node()
    rclpy.try_shutdown()
    return publisher_figures(np.array(log[window[0]:], dtype=float))


def publisher_figures(tick_ns: np.ndarray) -> dict[str, Any]:
    """Rate and period jitter of the publisher's own ticks (monotonic ns)."""
    if tick_ns.size < 3:
        return {}
    periods = np.diff(tick_ns) * 1e-9
    deviation = np.abs(periods - np.median(periods))
    return {'pub_rate_hz': float((tick_ns.size - 1) / ((tick_ns[-1] - tick_ns[0]) * 1e-9)),
            'pub_jitter_ms_p50': float(np.percentile(deviation, 50) * 1e3),
            'pub_jitter_ms_p99': float(np.percentile(deviation, 99) * 1e3)}


def run_flood(rate_hz: float, run_s: float) -> dict[str, Any]:
    """Flood ``current_pose`` with one valid pose at ``rate_hz`` (batches of 100), for run_s."""
    import rclpy
    from geometry_msgs.msg import PoseStamped

    rclpy.init()
    node = rclpy.create_node('benchmark_pose_flood')
    publisher = node.create_publisher(PoseStamped, 'current_pose', 10)
    message = PoseStamped()
    message.header.frame_id = 'world'
    message.pose.position.x, message.pose.position.y = 0.3, 0.3
    message.pose.orientation.w = 1.0
    sent, start = 0, time.monotonic()
    end = start + run_s
    while (now := time.monotonic()) < end:
        due = int((now - start) * rate_hz)
        for _ in range(min(due - sent, 100)):
            message.header.stamp = node.get_clock().now().to_msg()
            publisher.publish(message)
            sent += 1
        if sent >= due:
            time.sleep(0.001)
    elapsed = time.monotonic() - start
    node.destroy_node()
    rclpy.try_shutdown()
    return {'flood_sent': sent, 'flood_hz': sent / elapsed}


def obstacles_file(path: pathlib.Path, count: int) -> pathlib.Path:
    """``count`` spheres (radius 0.02) in a column at x = 1.15, inside Omega ([-0.5, 1.2]^2),
    clear of its faces, apart from each other, and out of reach of the observer's poses
    (x <= 1.1): their cost is the per-tick distance check; the modulation near an obstacle is
    measured by benchmark_obstacles.py."""
    import yaml

    spheres = [{'name': f'sphere{k}', 'shape': 'sphere', 'size': 0.02,
                'center': [1.15, float(y), 0.0]}
               for k, y in enumerate(np.linspace(-0.35, 1.05, count))]
    path.write_text(yaml.safe_dump({'obstacles': spheres}))
    return path


def run_generator(model_path: str, rate_hz: float, timer_mode: str, run_s: float,
                  obstacles: str = '') -> dict[str, Any]:
    """The generator node, with its in-tick timing switched on."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter

    from stable_vf_ros.ros.generator_node import GeneratorNode

    rclpy.init()
    node = GeneratorNode(parameter_overrides=[
        Parameter('model_path', value=model_path), Parameter('rate_hz', value=rate_hz),
        Parameter('timer_mode', value=timer_mode), Parameter('allow_uncertified', value=True),
        Parameter('max_linear_speed', value=0.0), Parameter('pose_timeout', value=0.5),
        Parameter('path_rate_hz', value=0.0), Parameter('obstacles_file', value=obstacles)])
    node.tick_log = []
    executor = SingleThreadedExecutor()
    executor.add_node(node)

    def window_opens() -> None:
        node.tick_log = []  # the ticks of the measuring window only

    done = stop_requested_after(run_s, on_start=window_opens)
    while not done():
        executor.spin_once(timeout_sec=0.1)
    log = np.array(node.tick_log, dtype=float).reshape(-1, 2)
    node.destroy_node()
    rclpy.try_shutdown()
    durations = log[:, 1]
    figures = publisher_figures(log[:, 0])
    figures.update({'tick_us_p50': float(np.percentile(durations, 50) / 1e3),
                    'tick_us_p99': float(np.percentile(durations, 99) / 1e3),
                    'tick_us_mean': float(durations.mean() / 1e3), 'ticks': int(durations.size)})
    return figures


# ------------------------------------------------------------------------------ observer
def train_model(path: pathlib.Path) -> Any:
    """A 2-D model (R = 100, no certificate: it does not change the tick cost)."""
    from spiral_demos import SPIRAL_GOAL, SPIRAL_WORKSPACE, spiral_demonstrations

    import stable_vf_ros

    positions, velocities = spiral_demonstrations()
    model = stable_vf_ros.fit(positions, velocities, SPIRAL_GOAL,
                              workspace=stable_vf_ros.Workspace(*SPIRAL_WORKSPACE),
                              seed=0, certify=False, frame_id='world')
    model.save(path)
    return stable_vf_ros.load_model(path)


def cpu_seconds(pid: int) -> float:
    """User + system CPU time of a process, s."""
    fields = pathlib.Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLOCK_TICKS


class Observer:
    """Publishes poses, records commands (receive time, stamp, twist) in this process."""

    def __init__(self, model: Any, seed: int) -> None:
        import rclpy
        from geometry_msgs.msg import PoseStamped, TwistStamped
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import QoSProfile, ReliabilityPolicy

        rclpy.init()
        self.node = rclpy.create_node('benchmark_observer')
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.node)
        self.model = model
        self.pose_period = 1.0
        self.rng = np.random.default_rng(seed)
        self.pose_pub = self.node.create_publisher(PoseStamped, 'current_pose', QoSProfile(
            depth=10, reliability=ReliabilityPolicy.RELIABLE))
        self.node.create_subscription(TwistStamped, 'cmd_twist', self._on_command, 1000)
        self._pose = PoseStamped()
        self._pose.header.frame_id = 'world'
        self._pose.pose.orientation.w = 1.0
        self.reset()

    def reset(self) -> None:
        self.receive_ns: list[int] = []
        self.dds_receive_ns: list[int] = []  # set by the middleware on arrival (system clock)
        self.pose_sent_system_ns: list[int] = []
        self.stamp_ns: list[int] = []
        self.twists: list[tuple[float, float]] = []
        self.pose_sent_ns: list[int] = []
        self.pose_expected: list[np.ndarray] = []

    def _on_command(self, msg: Any, info: Any) -> None:
        self.receive_ns.append(time.monotonic_ns())
        self.dds_receive_ns.append(int(info.get('received_timestamp') or 0))
        self.stamp_ns.append(msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec)
        self.twists.append((msg.twist.linear.x, msg.twist.linear.y))

    def publish_pose(self) -> None:
        point = self.rng.uniform([-0.4, -0.4], [1.1, 1.1])
        self.pose_expected.append(self.model.velocity(point))
        self._pose.header.stamp = self.node.get_clock().now().to_msg()
        self._pose.pose.position.x, self._pose.pose.position.y = float(point[0]), float(point[1])
        self.pose_sent_ns.append(time.monotonic_ns())
        self.pose_sent_system_ns.append(time.time_ns())
        self.pose_pub.publish(self._pose)

    def run(self, duration: float, *, poses: bool) -> None:
        """Spin for ``duration`` s, publishing a pose every pose period when ``poses``."""
        end = time.monotonic() + duration
        next_pose = time.monotonic()
        while (now := time.monotonic()) < end:
            if poses and now >= next_pose:
                self.publish_pose()
                # Random spacing (mean: the pose period, never below one command period at
                # half the command rate): a fixed pose-to-tick phase would bias the latency.
                next_pose += self.pose_period * self.rng.uniform(0.5, 1.5)
            timeout = max(0.0, min(next_pose - time.monotonic(), end - time.monotonic()))
            self.executor.spin_once(timeout_sec=timeout if poses else 0.05)

    def wait_for_publisher(self, process: subprocess.Popen[bytes], timeout: float) -> None:
        end = time.monotonic() + timeout
        while self.node.count_publishers('cmd_twist') == 0 and time.monotonic() < end:
            if process.poll() is not None:
                raise RuntimeError(f'publisher process exited with {process.returncode}')
            self.executor.spin_once(timeout_sec=0.05)
        if self.node.count_publishers('cmd_twist') == 0:
            raise RuntimeError('publisher did not appear')

    def figures(self, window_s: float) -> dict[str, Any]:
        stamps = np.array(self.stamp_ns, dtype=float) * 1e-9
        receive = np.array(self.receive_ns, dtype=float) * 1e-9
        if stamps.size < 3:
            return {'messages': int(stamps.size)}
        periods = np.diff(stamps)
        receive_periods = np.diff(receive)
        figures = {
            'messages': int(stamps.size),
            'rate_hz': float((stamps.size - 1) / (stamps[-1] - stamps[0])),
            'received_per_s': float(stamps.size / window_s),
            'period_ms_p50': float(np.percentile(periods, 50) * 1e3),
            'jitter_ms_p50': float(np.percentile(np.abs(periods - np.median(periods)), 50)
                                   * 1e3),
            'jitter_ms_p99': float(np.percentile(np.abs(periods - np.median(periods)), 99)
                                   * 1e3),
            'receive_jitter_ms_p99': float(
                np.percentile(np.abs(receive_periods - np.median(receive_periods)), 99) * 1e3),
        }
        latencies, dds_latencies = self._latencies()
        if latencies.size:
            figures.update({'latency_ms_p50': float(np.percentile(latencies, 50) * 1e3),
                            'latency_ms_p99': float(np.percentile(latencies, 99) * 1e3),
                            'dds_latency_ms_p50': float(np.percentile(dds_latencies, 50) * 1e3),
                            'dds_latency_ms_p99': float(np.percentile(dds_latencies, 99) * 1e3),
                            'latency_samples': int(latencies.size),
                            'poses_sent': len(self.pose_sent_ns)})
        return figures

    def _latencies(self) -> tuple[np.ndarray, np.ndarray]:
        """Pose publish -> first command equal to the field at that pose, s.

        Returns the latency to the observer's callback and to the middleware's receive
        timestamp of that command (without the observer's own executor queueing).
        """
        if not self.pose_expected:
            return np.zeros(0), np.zeros(0)
        dds_receive = np.array(self.dds_receive_ns)
        sent_system = np.array(self.pose_sent_system_ns)
        dds_latencies = []
        twists = np.array(self.twists)
        receive = np.array(self.receive_ns)
        sent = np.array(self.pose_sent_ns)
        expected = np.array(self.pose_expected)
        latencies = []
        cursor = 0
        for index in range(sent.size):
            cursor = int(np.searchsorted(receive, sent[index], side='left'))
            limit = int(np.searchsorted(receive, sent[index] + 50_000_000, side='right'))
            candidates = twists[cursor:limit]
            if not candidates.size:
                continue
            hits = np.flatnonzero(np.all(np.isclose(candidates, expected[index], rtol=1e-9,
                                                    atol=1e-12), axis=1))
            if hits.size:
                latencies.append((receive[cursor + hits[0]] - sent[index]) * 1e-9)
                dds_latencies.append((dds_receive[cursor + hits[0]] - sent_system[index]) * 1e-9)
        return np.array(latencies), np.array(dds_latencies)


def start_role(role: str, *args: str, log_path: pathlib.Path) -> subprocess.Popen[bytes]:
    with log_path.open('wb') as log:  # the child keeps its own handle
        return subprocess.Popen([sys.executable, __file__, '--role', role, *args],
                                stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=log,
                                env=os.environ)


def measure_phase(observer: Observer, process: subprocess.Popen[bytes], duration: float,
                  warmup: float, *, poses: bool) -> dict[str, Any]:
    observer.wait_for_publisher(process, timeout=30.0)
    observer.run(warmup, poses=poses)
    observer.reset()
    assert process.stdin is not None
    process.stdin.write(b'start\n')
    process.stdin.flush()
    cpu_start, wall_start = cpu_seconds(process.pid), time.monotonic()
    observer.run(duration, poses=poses)
    cpu = cpu_seconds(process.pid) - cpu_start
    wall = time.monotonic() - wall_start
    figures = observer.figures(wall)
    figures['cpu_percent'] = 100.0 * cpu / wall
    figures['poses_sent_hz'] = len(observer.pose_sent_ns) / wall
    output, _ = process.communicate(input=b'stop\n', timeout=60.0)  # also closes stdin
    lines = [line for line in output.decode().splitlines() if line.startswith('{')]
    if lines:
        figures.update(json.loads(lines[-1]))
    return figures


def observe(options: argparse.Namespace) -> int:
    duration = options.duration
    warmup = 0.3 if options.smoke else 2.0
    with tempfile.TemporaryDirectory(prefix='benchmark_generator_') as directory:
        model_path = pathlib.Path(directory) / 'model.json'
        model = train_model(model_path)
        observer = Observer(model, seed=0)
        # Each role runs for warm-up + window + start-up margin, then reports and exits.
        run_s = str(warmup + duration + 60.0)
        phases = [('bare', 1000.0, ('bare', '--rate-hz', '1000', '--run-s', run_s)),
                  ('thread', 1000.0, ('generator', '--model', str(model_path), '--rate-hz',
                                      '1000', '--timer-mode', 'thread', '--run-s', run_s)),
                  ('executor', 1000.0, ('generator', '--model', str(model_path), '--rate-hz',
                                        '1000', '--timer-mode', 'executor', '--run-s', run_s)),
                  ('100hz', 100.0, ('generator', '--model', str(model_path), '--rate-hz',
                                    '100', '--timer-mode', 'executor', '--run-s', run_s)),
                  ('flood', 100.0, ('generator', '--model', str(model_path), '--rate-hz',
                                    '100', '--timer-mode', 'executor', '--run-s', run_s))]
        for count in options.obstacles:
            cell = obstacles_file(pathlib.Path(directory) / f'obstacles{count}.yaml', count)
            phases.append((f'executor+{count}obs', 1000.0, (
                'generator', '--model', str(model_path), '--rate-hz', '1000', '--timer-mode',
                'executor', '--run-s', run_s, '--obstacles-file', str(cell))))
        results: dict[str, dict[str, Any]] = {}
        for name, rate_hz, role in phases:
            pose_rate = options.pose_rate or rate_hz / 2.0
            observer.pose_period = 1.0 / pose_rate
            log_path = pathlib.Path(directory) / f'{name}.log'
            process = start_role(*role, log_path=log_path)
            # The flood outlasts the window (start-up margin) and reports when it ends.
            flooder = (start_role('flood', '--rate-hz', str(options.flood_rate), '--run-s',
                                  str(warmup + duration + 10.0),
                                  log_path=pathlib.Path(directory) / 'flood.log')
                       if name == 'flood' else None)
            try:
                results[name] = measure_phase(observer, process, duration, warmup,
                                              poses=name != 'bare')
                if flooder is not None:
                    output, _ = flooder.communicate(timeout=60.0)
                    lines = [line for line in output.decode().splitlines()
                             if line.startswith('{')]
                    results[name].update(json.loads(lines[-1]) if lines else {})
            except RuntimeError as error:
                raise RuntimeError(f'phase {name}: {error}; its log:\n'
                                   f'{log_path.read_text()[-3000:]}') from error
            finally:
                for child in (process, flooder):
                    if child is not None and child.poll() is None:
                        child.kill()
                        child.wait()
            results[name]['pose_rate_hz'] = pose_rate if name != 'bare' else 0.0
        observer.node.destroy_node()
        import rclpy

        rclpy.try_shutdown()
    print_results(results, duration)
    if options.json:
        pathlib.Path(options.json).write_text(json.dumps(results, indent=2))
    return 0


def print_results(results: dict[str, dict[str, Any]], duration: float) -> None:
    bare = results['bare']
    print(f'generator benchmark: {duration:g} s windows, loopback DDS, '
          f'{os.cpu_count()} cores, ROS_DOMAIN_ID {os.environ["ROS_DOMAIN_ID"]}, load average '
          f'{os.getloadavg()[0]:.2f} at the end')
    pose_rates = ', '.join(f'{name} {figures.get("pose_rate_hz", 0.0):g} Hz'
                           for name, figures in results.items() if name != 'bare')
    print('rate/jitter: publisher side (its own tick times); delivered: received by the '
          "observer; lat: pose published -> matching command in the observer's callback; dds: "
          f'the same to the middleware receive stamp of that command; poses at {pose_rates}')
    header = (f'{"phase":<15}{"rate Hz":>9}{"ratio":>7}{"deliv Hz":>9}{"jit p50 ms":>11}'
              f'{"jit p99 ms":>11}{"tick p50 us":>12}{"tick p99 us":>12}{"lat p50 ms":>11}'
              f'{"lat p99 ms":>11}{"dds p50":>8}{"dds p99":>8}{"CPU %":>7}')
    print(header)
    for name, figures in results.items():
        def cell(key: str, width: int, fmt: str, figures: dict[str, Any] = figures) -> str:
            value = figures.get(key)
            return f'{value:>{width}{fmt}}' if isinstance(value, float) else f'{"-":>{width}}'

        ratio = (figures.get('pub_rate_hz', 0.0) / bare['pub_rate_hz']
                 if name not in ('100hz', 'flood') and bare.get('pub_rate_hz') else None)
        ratio_text = f'{ratio:>7.3f}' if ratio is not None else f'{"-":>7}'
        print(f'{name:<15}{cell("pub_rate_hz", 9, ".1f")}{ratio_text}{cell("rate_hz", 9, ".1f")}'
              f'{cell("pub_jitter_ms_p50", 11, ".3f")}{cell("pub_jitter_ms_p99", 11, ".3f")}'
              f'{cell("tick_us_p50", 12, ".1f")}{cell("tick_us_p99", 12, ".1f")}'
              f'{cell("latency_ms_p50", 11, ".3f")}{cell("latency_ms_p99", 11, ".3f")}'
              f'{cell("dds_latency_ms_p50", 8, ".3f")}{cell("dds_latency_ms_p99", 8, ".3f")}'
              f'{cell("cpu_percent", 7, ".1f")}')
    flood, steady = results.get('flood', {}), results.get('100hz', {})
    if flood and steady:
        flood_rate = flood.get('pub_rate_hz', 0.0)
        steady_rate = steady.get('pub_rate_hz', 0.0)
        ratio = flood_rate / steady_rate if steady_rate else 0.0
        print(f"flood: {flood.get('flood_hz', 0.0):.0f} poses/s from a flood process (plus "
              f"the observer's {flood.get('poses_sent_hz', 0.0):.0f}/s); command rate "
              f'{flood_rate:.1f} Hz against {steady_rate:.1f} Hz without the flood (ratio '
              f"{ratio:.3f}); target rate >= 0.99 x steady: {'met' if ratio >= 0.99 else 'MISSED'}")
    obstacle_phases = [name for name in results if name.startswith('executor+')]
    for name in obstacle_phases:
        ratio = results[name].get('pub_rate_hz', 0.0) / bare.get('pub_rate_hz', 1e9)
        print(f'{name}: 1 kHz executor with obstacles, rate {ratio:.3f} x bare, tick p99 '
              f"{results[name].get('tick_us_p99', 0.0):.1f} us (executor without: "
              f"{results['executor'].get('tick_us_p99', 0.0):.1f} us); target rate >= 0.99 x "
              f"bare: {'met' if ratio >= 0.99 else 'MISSED'}")
    for mode in ('thread', 'executor'):
        figures = results[mode]
        checks = {
            'rate >= 0.99 x bare': figures.get('pub_rate_hz', 0.0)
            >= 0.99 * bare.get('pub_rate_hz', 1e9),
            'rate >= 990 Hz': figures.get('pub_rate_hz', 0.0) >= 990.0,
            'tick p99 < 50 us': figures.get('tick_us_p99', 1e9) < 50.0,
            'latency p99 < 2 ms (callback)': figures.get('latency_ms_p99', 1e9) < 2.0,
            'latency p99 < 2 ms (dds receive)': figures.get('dds_latency_ms_p99', 1e9) < 2.0,
        }
        print(f'targets ({mode}): ' + ', '.join(
            f'{name}: {"met" if ok else "MISSED"}' for name, ok in checks.items()))
    print('json: ' + json.dumps(results))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--duration', type=float, default=30.0, help='window per phase, s')
    parser.add_argument('--pose-rate', type=float, default=0.0,
                        help='poses per second (default: half the phase\'s command rate)')
    parser.add_argument('--flood-rate', type=float, default=10_000.0,
                        help='poses per second in the flood phase')
    parser.add_argument('--smoke', action='store_true', help='tiny run for the test suite')
    parser.add_argument('--json', help='also write the figures to this file')
    parser.add_argument('--role', choices=('observer', 'bare', 'generator', 'flood'),
                        default='observer')
    parser.add_argument('--model')
    parser.add_argument('--rate-hz', type=float, default=1000.0)
    parser.add_argument('--timer-mode', default='thread')
    parser.add_argument('--run-s', type=float, default=10.0)
    parser.add_argument('--obstacles', type=int, nargs='*', default=[],
                        help='extra 1 kHz executor phases with this many obstacles (e.g. 1 10)')
    parser.add_argument('--obstacles-file', default='')
    options = parser.parse_args(argv)
    if options.smoke:
        options.duration = min(options.duration, 0.5)
    if options.role == 'bare':
        print(json.dumps(run_bare(options.rate_hz, options.run_s)), flush=True)
        return 0
    if options.role == 'flood':
        print(json.dumps(run_flood(options.rate_hz, options.run_s)), flush=True)
        return 0
    if options.role == 'generator':
        print(json.dumps(run_generator(options.model, options.rate_hz, options.timer_mode,
                                       options.run_s, options.obstacles_file)), flush=True)
        return 0
    return observe(options)


if __name__ == '__main__':
    sys.exit(main())
