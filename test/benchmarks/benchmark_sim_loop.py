"""Closed loop with the simulated arm: reach figures and the picture of a run.

Run from the repository root (after ``bash .ci/bootstrap``, in ``source .ci/ros_env.sh``)::

    python test/benchmarks/benchmark_sim_loop.py                       # 4 new starts
    python test/benchmarks/benchmark_sim_loop.py --figure doc/sim_arm_run.png
    python test/benchmarks/benchmark_sim_loop.py --random 20       # 20 seeded random starts

Records the example demonstrations with the installed ``record_sim_demos``, trains with the
installed trainer on ``/ee_pose``, then for each new start runs the installed ``sim_arm`` and
``generator`` over loopback DDS until the end effector is within 1 % of Omega's diagonal of
the goal (or ``--timeout``), and prints per start: time to reach (from pose stamps), final
distance, samples outside Omega, omega_exit trues, smallest distance to Omega's border, and the
rates of ee_pose and cmd_twist from their stamps (against the configured 500 Hz and 100 Hz).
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
        position, _ = arm.ee_pose()
        if np.all((position > low) & (position < high)) and np.linalg.norm(
                position - goal) > 0.05:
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
    args = parser.parse_args(argv)
    directory = pathlib.Path(tempfile.mkdtemp(prefix='sim_loop_'))
    model_path, model, _ = record_and_train(directory, '-p', 'plot:=false')
    tolerance = 0.01 * omega_diagonal(model)
    goal, low, high = position_part(model)
    print(f'model {model_path}: space {model.space}, certified {model.certified}, position Ω '
          f'{np.round(low, 3)} .. {np.round(high, 3)}, reach tolerance {tolerance * 1000:.1f} mm')
    print('| start | reached | time to reach (s) | final error (mm) | outside Ω | omega_exit '
          '| min border distance (mm) | ee_pose Hz (mean / median) '
          '| cmd_twist Hz (mean / median) |')
    print('|---|---|---|---|---|---|---|---|---|')
    import rclpy

    context = rclpy.context.Context()
    rclpy.init(context=context)
    paths, failures = [], 0
    try:
        starts = (random_starts(model, args.random, args.seed) if args.random
                  else NEW_STARTS[:args.starts])
        for index, start in enumerate(starts):
            harness = conftest.RosHarness(context)
            run_dir = directory / f'run{index}'
            run_dir.mkdir()
            try:
                with closed_loop(harness, model_path, start, run_dir) as run:
                    reached = harness.spin_until(
                        lambda run=run: distance_to_goal(run, model) < tolerance, args.timeout)
                    harness.spin_for(0.5)
                    stamps = np.array([s for s, _, _ in run.watcher.poses])
                    positions = run.positions()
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
            print(f'| {index} | {reached} | {reach_time:.2f} | {error * 1000:.2f} | {outside} | '
                  f'{run.omega_exit.count(True)} | {border * 1000:.1f} | {pose_rate} | '
                  f'{command_rate} |', flush=True)
    finally:
        context.try_shutdown()
    if args.figure is not None:
        draw(args.figure, model, paths)
        print(f'wrote {args.figure} ({args.figure.stat().st_size // 1024} KB)')
    print(f'{len(paths) - failures} of {len(paths)} starts reached the goal without leaving Ω')
    return 1 if failures else 0


if __name__ == '__main__':
    sys.exit(main())
