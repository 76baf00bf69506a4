"""The closed loop with the simulated arm, from the installed executables.

record_sim_demos writes demonstrations, the trainer learns a certified model from their
``/ee_pose`` (task space) or their ``/joint_states`` (joint space, ``space:=joint``), and the
generator runs it against sim_arm over DDS: in task space with ``-r current_pose:=ee_pose``
(the generator's ``cmd_twist`` is the arm's), in joint space with ``output:=joint_velocity``
(the arm listens where ros2_control's forward velocity controller does). Used by
``test/ros/test_sim_closed_loop.py`` and ``test/benchmarks/benchmark_sim_loop.py``.
"""

from __future__ import annotations

import contextlib
import pathlib
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from conftest import run_installed
from sim_processes import ArmWatcher, installed_process, stamp_seconds

import stable_vf_ros
from stable_vf_ros.ros.topics import JOINT_VELOCITY_TOPIC
from stable_vf_ros.sim import SimulatedArm
from stable_vf_ros.sim.arm import READY

#: New starts (not the demonstrations'), as offsets from READY; their ee lies inside Omega.
NEW_START_OFFSETS = np.array([
    [0.3, 0.1, 0.0, 0.1, 0.0, 0.05, 0.0],
    [-0.35, -0.1, 0.0, -0.2, 0.0, 0.0, 0.0],
    [0.0, 0.3, 0.0, 0.45, 0.0, 0.1, 0.0],
    [0.4, -0.1, 0.0, 0.0, 0.0, 0.0, 0.0],
])
NEW_STARTS = READY + NEW_START_OFFSETS
GENERATOR_PARAMETERS = {'pose_timeout': 1.0, 'goal_tolerance': 0.002}


def record_and_train(directory: pathlib.Path, *extra: str, topic: str = '/ee_pose'
                     ) -> tuple[pathlib.Path, Any, str]:
    """Record the example demonstrations and train on them; return (model path, model, log)."""
    space = 'joint' if topic == '/joint_states' else 'task'
    bag = directory / f'sim_demos_{space}.mcap'
    if not bag.exists():
        result = run_installed('record_sim_demos', str(bag), '--space', space, timeout=120)
        assert result.returncode == 0, result.stdout + result.stderr
    model_path = directory / f'sim_model{topic.replace("/", "_")}.json'
    result = run_installed('trainer', '--ros-args', '-p', f'bags:=[{bag}]', '-p',
                           f'topic:={topic}', '-p', f'output:={model_path}', *extra, timeout=180)
    log = result.stdout + result.stderr
    assert result.returncode == 0, log
    return model_path, stable_vf_ros.load_model(model_path), log


@dataclass
class Run:
    """What the test node saw of one closed-loop run."""

    watcher: ArmWatcher
    omega_exit: list[bool] = field(default_factory=list)
    commands: list[float] = field(default_factory=list)  # header stamps, s

    def positions(self) -> np.ndarray:
        return np.array([p for _, p, _ in self.watcher.poses])


@contextlib.contextmanager
def closed_loop(ros: Any, model_path: pathlib.Path, start: np.ndarray, log_dir: pathlib.Path,
                ready: Callable[[Run], bool] | None = None,
                **generator_parameters: object) -> Iterator[Run]:
    """sim_arm at ``start`` and the generator on the model, both installed; yield a Run.

    Yields once ``ready(run)`` holds (default: the test node has had 4 commands). The test
    node may discover the generator seconds after the arm does on a loaded machine: a test
    that must act while the arm moves should say so with ``ready``.
    """
    if ready is None:
        def ready(run: Run) -> bool:
            return len(run.commands) > 3

    from geometry_msgs.msg import TwistStamped
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Bool, Float64MultiArray

    joint_output = str(generator_parameters.get('output', 'twist')).startswith('joint')

    with installed_process('sim_arm', log_dir / 'sim_arm.log',
                           {'initial_positions': start}) as arm:
        watcher = ArmWatcher(ros, name=f'loop_watcher_{time.monotonic_ns()}')
        run = Run(watcher)
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        watcher.node.create_subscription(Bool, 'omega_exit',
                                         lambda m: run.omega_exit.append(bool(m.data)), latched)
        if joint_output:  # Float64MultiArray has no stamp: the arrival time
            watcher.node.create_subscription(
                Float64MultiArray, JOINT_VELOCITY_TOPIC,
                lambda m: run.commands.append(time.monotonic()), 100)
        else:
            watcher.node.create_subscription(
                TwistStamped, 'cmd_twist', lambda m: run.commands.append(stamp_seconds(m.header)),
                100)
        watcher.wait_ready(arm)
        parameters = {'model_path': model_path, **GENERATOR_PARAMETERS, **generator_parameters}
        with installed_process('generator', log_dir / 'generator.log', parameters,
                               remaps=['current_pose:=ee_pose']) as generator:
            assert ros.spin_until(lambda: generator.poll() is not None or ready(run), 30.0), (
                'the generator did not take over: '
                + (log_dir / 'generator.log').read_text()[-2000:])
            assert generator.poll() is None, (log_dir / 'generator.log').read_text()
            yield run


def position_part(model: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Goal and Omega of the model's position axes (all of them but a pose model's r axes)."""
    n = 3 if model.space == 'pose' else len(model.axes)
    return (np.asarray(model.goal)[:n], np.asarray(model.workspace_low)[:n],
            np.asarray(model.workspace_high)[:n])


def distance_to_goal(run: Run, model: Any) -> float:
    """Distance of the joints (joint space) or of the end effector from the goal position."""
    goal = position_part(model)[0]
    if model.space == 'joint':
        return float(np.linalg.norm(run.watcher.joints[-1][1] - goal))
    return float(np.linalg.norm(run.watcher.latest_position() - goal))


def joint_positions(run: Run) -> np.ndarray:
    return np.array([q for _, q, _ in run.watcher.joints])


def inside_omega(positions: np.ndarray, model: Any) -> np.ndarray:
    _, low, high = position_part(model)
    return np.all((positions >= low) & (positions <= high), axis=1)


def omega_diagonal(model: Any) -> float:
    _, low, high = position_part(model)
    return float(np.linalg.norm(high - low))


@dataclass
class BoxRun:
    """What :func:`run_around_a_box` saw: each ee pose and where the box was at its stamp."""

    start: np.ndarray
    goal: np.ndarray
    half: np.ndarray
    positions: np.ndarray  # every ee position received while the generator ran, shape (n, 3)
    boxes: np.ndarray  # the box centre at each of those poses' stamps, shape (n, 3)
    gaps: np.ndarray  # the ee's distance outside the box (max-norm) at each pose, shape (n,)
    reached: bool
    log: str


def run_around_a_box(ros: Any, model_path: pathlib.Path, model: Any, log_dir: pathlib.Path, *,
                     moving: bool, timeout: float = 60.0, tolerance: float = 0.01) -> BoxRun:
    """The arm from NEW_STARTS[0] to the goal with a box on the straight line between them.

    Static: the box comes from an obstacles file. Moving: a CUBE marker on ``obstacles`` slides
    across the path at 0.02 m/s (20 % of ``max_linear_speed`` 0.1), crossing it 1 s after the
    generator is enabled. The generator starts disabled and is enabled once its diagnostics
    name the box (an obstacle it has not heard of does not exist for it, and discovery of the
    obstacles topic may come after the pose's on a loaded machine). The box's place is a
    function of time, published every step with its stamp, and every ee pose is judged against
    the box at the pose's own stamp: a slow test loop or a late pose makes neither the box jump
    nor the judgement wrong.
    """
    import yaml
    from diagnostic_msgs.msg import DiagnosticArray
    from std_srvs.srv import SetBool
    from visualization_msgs.msg import Marker, MarkerArray

    start, _ = SimulatedArm(NEW_STARTS[0]).ee_pose()
    goal = model.goal[:3]
    centre = (start + goal) / 2
    half = np.full(3, 0.15 * np.linalg.norm(goal - start))
    parameters = {'model_path': model_path, **GENERATOR_PARAMETERS, 'goal_tolerance': 0.005,
                  'max_linear_speed': 0.1, 'start_enabled': False}
    watcher = ArmWatcher(ros, name=f'box_watcher_{time.monotonic_ns()}')
    publisher = watcher.node.create_publisher(MarkerArray, 'obstacles', 10)
    enable = watcher.node.create_client(SetBool, '/box_generator/enable')
    known: list[str] = []  # the generator's 'obstacles' diagnostics value, newest last

    def on_diagnostics(message: Any) -> None:
        for status in message.status:
            if status.name.startswith('box_generator:'):
                known.extend(item.value for item in status.values if item.key == 'obstacles')

    watcher.node.create_subscription(DiagnosticArray, '/diagnostics', on_diagnostics, 10)
    velocity = np.zeros(3)
    first = centre
    if moving:
        direction = np.cross(goal - start, [0.0, 0.0, 1.0])
        velocity = 0.02 * direction / np.linalg.norm(direction)
        first = centre - 1.0 * velocity
    else:
        cell = log_dir / 'cell.yaml'
        cell.write_text(yaml.safe_dump({'obstacles': [
            {'name': 'box', 'shape': 'box', 'center': centre.tolist(), 'size': half.tolist()}]}))
        parameters['obstacles_file'] = str(cell)
    name = 'cell/0' if moving else 'box'
    began: float | None = None  # when the generator was enabled (the box stands before)

    def box_at(stamp: float) -> np.ndarray:
        return first + velocity * max(0.0, stamp - (began if began is not None else stamp))

    def step() -> None:
        if moving:
            now = watcher.node.get_clock().now()
            stamp = now.nanoseconds * 1e-9
            marker = Marker()
            marker.header.frame_id = 'base'
            marker.header.stamp = now.to_msg()
            marker.ns, marker.id, marker.type, marker.action = 'cell', 0, Marker.CUBE, Marker.ADD
            marker.pose.position.x, marker.pose.position.y, marker.pose.position.z = (
                float(v) for v in box_at(stamp))
            marker.pose.orientation.w = 1.0
            marker.scale.x, marker.scale.y, marker.scale.z = (float(2 * h) for h in half)
            publisher.publish(MarkerArray(markers=[marker]))
        ros.spin_for(0.02)

    with installed_process('sim_arm', log_dir / 'sim_arm.log',
                           {'initial_positions': NEW_STARTS[0]}) as arm:
        watcher.wait_ready(arm)
        with installed_process('generator', log_dir / 'generator.log', parameters,
                               remaps=['current_pose:=ee_pose', '__node:=box_generator']):
            deadline = time.monotonic() + timeout
            while not (known and name in known[-1].split(', ')):
                assert time.monotonic() < deadline, f'the generator never named {name!r}: {known}'
                step()
            assert enable.wait_for_service(timeout_sec=10.0)
            began = watcher.node.get_clock().now().nanoseconds * 1e-9
            first_pose = len(watcher.poses)
            answer = enable.call_async(SetBool.Request(data=True))
            assert ros.spin_until(answer.done, 10.0) and answer.result().success, answer.result()
            reached = False
            while time.monotonic() < deadline and not reached:
                step()
                reached = bool(np.linalg.norm(watcher.latest_position() - goal) < tolerance)
    seen = watcher.poses[first_pose:]
    positions = np.array([p for _, p, _ in seen]).reshape(-1, 3)
    boxes = np.array([box_at(stamp) for stamp, _, _ in seen]).reshape(-1, 3)
    gaps = np.max(np.abs(positions - boxes) - half, axis=1)
    return BoxRun(start, goal, half, positions, boxes, gaps, reached,
                  (log_dir / 'generator.log').read_text())
