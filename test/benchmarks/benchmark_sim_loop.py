"""Closed loop with the simulated arm: reach figures and the picture of a run.

Run from the repository root (after ``bash .ci/bootstrap``, in ``source .ci/ros_env.sh``)::

    python test/benchmarks/benchmark_sim_loop.py                       # 4 new starts
    python test/benchmarks/benchmark_sim_loop.py --figure doc/sim_arm_run.png
    python test/benchmarks/benchmark_sim_loop.py --random 20       # 20 seeded random starts
    python test/benchmarks/benchmark_sim_loop.py --space joint --random 20 --rate-hz 500

Records the example demonstrations with the installed ``record_sim_demos``, trains with the
installed trainer on ``/ee_pose``, then for each new start runs the installed ``sim_arm`` and
``generator`` over loopback DDS until the end effector is within 1 % of Omega's diagonal of
the goal (or ``--timeout``), and prints per start: time to reach (from pose stamps), final
distance, samples outside Omega, omega_exit trues, smallest distance to Omega's border, and the
rates of ee_pose and of the commands (against the configured 500 Hz and ``--rate-hz``).
``--space joint`` trains on ``/joint_states`` instead (demonstrations taught in joint space)
and runs the generator with ``output:=joint_velocity``; distances are then in rad. Last, a bare
rclpy timer at ``--rate-hz`` runs beside the arm for ``--baseline`` s, seen by the same observer:
the command rate is reported as a ratio against it.
"""

from __future__ import annotations

import argparse
import itertools
import pathlib
import sys
import tempfile

REPO_ROOT = pathlib.Path(__file__).resolve().parent.parent.parent
sys.path.insert(0, str(REPO_ROOT / 'test'))

import conftest  # noqa: E402  (loopback DDS profile and a domain of our own, before rclpy)
import numpy as np  # noqa: E402
from sim_loop import (  # noqa: E402
    NEW_STARTS,
    closed_loop,
    distance_to_goal,
    inside_omega,
    omega_diagonal,
    position_part,
    record_and_train,
)


def random_starts(model: object, count: int, seed: int) -> np.ndarray:
    """Joint positions near READY (seeded) whose end effector lies inside Ω, 2 cm from its
    border, and at least 5 cm from the goal."""
    from stable_vf_ros.sim import SimulatedArm
    from stable_vf_ros.sim.arm import LOWER_LIMITS, READY, UPPER_LIMITS

    rng = np.random.default_rng(seed)
    arm = SimulatedArm()
    goal, low, high = position_part(model)
    low, high = low + 0.02, high - 0.02
    starts = []
    while len(starts) < count:
        q = np.clip(READY + rng.uniform(-0.6, 0.6, size=7) * [1, 1, 0.5, 1, 0.5, 1, 0.5],
                    LOWER_LIMITS + 0.05, UPPER_LIMITS - 0.05)
        arm.reset(q)
        position, orientation = arm.ee_pose()
        if np.all((position > low) & (position < high)) and np.linalg.norm(
                position - goal) > 0.05 and orientation_inside(model, orientation):
            starts.append(q)
    return np.array(starts)


BARE_TIMER = """
import sys, time, rclpy
from std_msgs.msg import Float64MultiArray
rclpy.init()
node = rclpy.create_node('bare_timer_baseline')
publisher = node.create_publisher(Float64MultiArray, 'bare_timer', 10)
message = Float64MultiArray(data=[0.0] * 7)
node.create_timer(1.0 / float(sys.argv[1]), lambda: publisher.publish(message))
end = time.monotonic() + float(sys.argv[2])
while time.monotonic() < end:
    rclpy.spin_once(node, timeout_sec=0.1)
"""
"""A bare rclpy timer publishing what the joint-velocity generator publishes."""


def bare_timer_arrivals(harness: object, rate_hz: float, seconds: float,
                        log_dir: pathlib.Path) -> list[float]:
    """Arrival times (monotonic) of a bare timer's messages, sim_arm running beside it."""
    import subprocess
    import time

    from sim_processes import installed_process
    from std_msgs.msg import Float64MultiArray

    from stable_vf_ros.sim.arm import READY

    arrivals: list[float] = []
    node = harness.create_node('bare_timer_observer')  # type: ignore[attr-defined]
    node.create_subscription(Float64MultiArray, 'bare_timer',
                             lambda m: arrivals.append(time.monotonic()), 100)
    with installed_process('sim_arm', log_dir / 'sim_arm_baseline.log',
                           {'initial_positions': READY}):
        process = subprocess.Popen([sys.executable, '-c', BARE_TIMER, str(rate_hz),
                                    str(seconds + 2.0)], env=conftest.ros_env())
        try:
            harness.spin_until(  # type: ignore[attr-defined]
                lambda: process.poll() is not None, seconds + 30.0)
        finally:
            if process.poll() is None:
                process.kill()
            process.wait()
    return arrivals


def orientation_inside(model: object, orientation: np.ndarray) -> bool:
    """For a pose model (learned orientation): r = log(q_goal^-1 q) lies inside Omega's r box,
    5 % of each side in from its faces (always true for a position model)."""
    if getattr(model, 'space', 'task') != 'pose':
        return True
    from stable_vf_ros.core.quaternion import relative_rotation

    low, high = np.asarray(model.workspace_low)[3:], np.asarray(model.workspace_high)[3:]
    inset = 0.05 * (high - low)
    r = relative_rotation(model.goal_orientation, orientation)
    return bool(np.all((r > low + inset) & (r < high - inset)))


def random_joint_starts(model: object, count: int, seed: int) -> np.ndarray:
    """Seeded joint positions inside the joint Ω (5 % of each side in from its faces), at least
    10 % of Ω's diagonal from the goal."""
    rng = np.random.default_rng(seed)
    goal, low, high = position_part(model)
    inset = 0.05 * (high - low)
    starts: list[np.ndarray] = []
    while len(starts) < count:
        q = rng.uniform(low + inset, high - inset)
        if np.linalg.norm(q - goal) > 0.1 * np.linalg.norm(high - low):
            starts.append(q)
    return np.array(starts)


def rate(stamps: list[float] | np.ndarray) -> str:
    """Mean rate first to last stamp, and 1 / median period (robust to an observer's drops)."""
    t = np.array(stamps)
    if len(t) < 2:
        return '-'
    return f'{(len(t) - 1) / (t[-1] - t[0]):.0f} / {1 / np.median(np.diff(t)):.0f}'


def draw(figure_path: pathlib.Path, model: object, paths: list[np.ndarray]) -> None:
    """Top and side view of the demonstrations, the runs, Omega and the goal."""
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    from stable_vf_ros.sim.demonstrations import teach_reaches

    demos = teach_reaches(seed=0)
    cuts = [0, *(np.flatnonzero(np.diff(demos.stamps) > 0.5) + 1), len(demos.stamps)]
    goal, low, high = position_part(model)
    figure, axes = plt.subplots(1, 2, figsize=(9, 4.2))
    for axis, (i, j), title in zip(axes, [(0, 1), (0, 2)], ['top view', 'side view'],
                                   strict=True):
        axis.add_patch(plt.Rectangle((low[i], low[j]), high[i] - low[i], high[j] - low[j],
                                     fill=False, linestyle='--', color='0.4', label='Ω'))
        for k, (a, b) in enumerate(itertools.pairwise(cuts)):
            axis.plot(demos.ee_positions[a:b, i], demos.ee_positions[a:b, j], color='0.6',
                      linewidth=2, label='demonstrations' if k == 0 else None)
        for k, path in enumerate(paths):
            axis.plot(path[:, i], path[:, j], linewidth=1.2,
                      label='sim_arm + generator' if k == 0 else None, color=f'C{k}')
            axis.plot(path[0, i], path[0, j], 'o', color=f'C{k}', markersize=4)
        axis.plot(goal[i], goal[j], '*', color='k', markersize=12, label='goal')
        axis.set_xlabel('xyz'[i] + ' (m)')
        axis.set_ylabel('xyz'[j] + ' (m)')
        axis.set_title(title)
        axis.set_aspect('equal')
    axes[0].legend(loc='lower left', fontsize=7)
    figure.suptitle('Task-space closed loop: end-effector paths from new starts')
    figure.tight_layout()
    figure.savefig(figure_path, dpi=80)


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark; return the exit code (1 when a start failed to reach the goal)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--starts', type=int, default=len(NEW_STARTS),
                        help='how many of the fixed new starts of test/sim_loop.py')
    parser.add_argument('--random', type=int, default=0,
                        help='instead: this many seeded random starts with the ee inside Ω')
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument('--timeout', type=float, default=30.0)
    parser.add_argument('--figure', type=pathlib.Path, default=None)
    parser.add_argument('--space', choices=('task', 'joint'), default='task')
    parser.add_argument('--rate-hz', type=float, default=100.0, help="the generator's rate_hz")
    parser.add_argument('--baseline', type=float, default=10.0,
                        help='seconds of the bare-timer baseline (0: none)')
    args = parser.parse_args(argv)
    directory = pathlib.Path(tempfile.mkdtemp(prefix='sim_loop_'))
    joint = args.space == 'joint'
    model_path, model, _ = record_and_train(
        directory, '-p', 'plot:=false', *(('-p', 'space:=joint') if joint else ()),
        topic='/joint_states' if joint else '/ee_pose')
    generator = ({'output': 'joint_velocity'} if joint else {}) | {'rate_hz': args.rate_hz}
    tolerance = 0.01 * omega_diagonal(model)
    goal, low, high = position_part(model)
    unit = 'mrad' if joint else 'mm'
    print(f'model {model_path}: space {model.space}, certified {model.certified} '
          f'({model.certificate.proof if model.certificate else "-"}), Ω {np.round(low, 3)} .. '
          f'{np.round(high, 3)}, reach tolerance {tolerance * 1000:.1f} {unit}, generator '
          f'{generator}')
    print(f'| start | reached | time to reach (s) | final error ({unit}) | outside Ω | '
          f'omega_exit | min border distance ({unit}) | '
          f'{"joint_states" if joint else "ee_pose"} Hz (mean / median) | '
          f'{"joint velocity commands" if joint else "cmd_twist"} Hz (mean / median) |')
    print('|---|---|---|---|---|---|---|---|---|')
    import rclpy

    context = rclpy.context.Context()
    rclpy.init(context=context)
    paths, failures = [], 0
    command_rates: list[float] = []
    try:
        if joint:
            starts = random_joint_starts(model, args.random or args.starts, args.seed)
        else:
            starts = (random_starts(model, args.random, args.seed) if args.random
                      else NEW_STARTS[:args.starts])
        for index, start in enumerate(starts):
            harness = conftest.RosHarness(context)
            run_dir = directory / f'run{index}'
            run_dir.mkdir()
            try:
                with closed_loop(harness, model_path, start, run_dir, **generator) as run:
                    reached = harness.spin_until(
                        lambda run=run: distance_to_goal(run, model) < tolerance, args.timeout)
                    harness.spin_for(0.5)
                    stamps = np.array([s for s, _, _ in run.watcher.poses])
                    positions = (np.array([q for _, q, _ in run.watcher.joints]) if joint
                                 else run.positions())
                    if joint:
                        stamps = np.array([s for s, _, _ in run.watcher.joints])
                    error = distance_to_goal(run, model)
                    pose_rate, command_rate = rate(stamps), rate(run.commands)
            finally:
                harness.close()
            paths.append(positions)
            # From the first pose that moved 1 mm to the first within the tolerance (stamps).
            moved = np.linalg.norm(positions - positions[0], axis=1) > 0.001
            near = np.linalg.norm(positions - goal, axis=1) < tolerance
            reach_time = (stamps[np.argmax(near)] - stamps[np.argmax(moved)] if near.any()
                          else float('nan'))
            border = np.minimum(positions - low, high - positions).min()
            outside = int((~inside_omega(positions, model)).sum())
            failures += not reached or outside > 0
            command_rates.append(len(run.commands) / max(run.commands[-1] - run.commands[0],
                                                          1e-9) if len(run.commands) > 1
                                 else 0.0)
            print(f'| {index} | {reached} | {reach_time:.2f} | {error * 1000:.2f} | {outside} | '
                  f'{run.omega_exit.count(True)} | {border * 1000:.1f} | {pose_rate} | '
                  f'{command_rate} |', flush=True)
        if args.baseline > 0:
            harness = conftest.RosHarness(context)
            try:
                bare = bare_timer_arrivals(harness, args.rate_hz, args.baseline, directory)
            finally:
                harness.close()
            bare_rate = (len(bare) - 1) / max(bare[-1] - bare[0], 1e-9) if len(bare) > 1 else 0
            commands = float(np.median(command_rates)) if command_rates else 0.0
            print(f'commands at rate_hz {args.rate_hz:g}: median over runs {commands:.1f} Hz; '
                  f'bare rclpy timer beside sim_arm, same observer: {bare_rate:.1f} Hz '
                  f'(ratio {commands / max(bare_rate, 1e-9):.3f})')
    finally:
        context.try_shutdown()
    if args.figure is not None and not joint:
        draw(args.figure, model, paths)
        print(f'wrote {args.figure} ({args.figure.stat().st_size // 1024} KB)')
    print(f'{len(paths) - failures} of {len(paths)} starts reached the goal without leaving Ω')
    return 1 if failures else 0


if __name__ == '__main__':
    sys.exit(main())
