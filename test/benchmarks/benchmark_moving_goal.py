"""Tracking of a moving goal: lag and final error at 10 %, 50 % and 100 % of the speed bound.

The generator logic (ROS-free, the command law the node runs) drives a kinematic robot (the
commanded twist integrated at the command rate) on a certified 2-D model; the goal moves on a
straight line at a fraction of ``goal_speed_fraction x max_linear_speed`` for ``--move`` s
through :class:`~stable_vf_ros.runtime.moving_goal.MovingGoal`, then stops. Printed per speed:
the lag (distance from the robot to the goal) when the goal stops, its mean over the last half
of the motion, the final error ``--settle`` s later, and how many goal poses were held.

    python test/benchmarks/benchmark_moving_goal.py [--move 2.0] [--settle 3.0]
"""

from __future__ import annotations

import argparse
import pathlib
import sys

import numpy as np

REPO_ROOT = pathlib.Path(__file__).resolve().parent.parent.parent
for path in (REPO_ROOT, REPO_ROOT / 'test'):
    if str(path) not in sys.path:
        sys.path.insert(0, str(path))

from spiral_demos import SPIRAL_GOAL, SPIRAL_WORKSPACE, spiral_demonstrations  # noqa: E402

import stable_vf_ros  # noqa: E402
from stable_vf_ros.runtime.config import GeneratorConfig  # noqa: E402
from stable_vf_ros.runtime.moving_goal import MovingGoal  # noqa: E402
from stable_vf_ros.runtime.supervisor import GeneratorLogic  # noqa: E402

RATE_HZ = 100.0
MAX_SPEED = 0.25
SPEED_FRACTION = 0.5


def track(model: object, fraction: float, move_s: float, settle_s: float) -> dict[str, float]:
    """Run one moving goal; return lag at the stop, mean lag, final error, held poses."""
    clock = [0.0]
    logic = GeneratorLogic(model, GeneratorConfig(  # type: ignore[arg-type]
        max_linear_speed=MAX_SPEED, goal_tolerance=1e-3, pose_timeout=1.0, frame_id='world'),
        clock=lambda: clock[0])
    goal = MovingGoal(SPEED_FRACTION, 0.02)
    q = np.array([0.0, 0.0, 0.0, 1.0])
    robot = np.array([SPIRAL_GOAL[0], SPIRAL_GOAL[1], 0.0])
    target = robot.copy()
    velocity = np.array([0.0, -fraction * SPEED_FRACTION * MAX_SPEED, 0.0])
    dt = 1.0 / RATE_HZ
    lags, held = [], 0
    steps = int((move_s + settle_s) * RATE_HZ)
    for k in range(steps):
        clock[0] = k * dt
        moving = k * dt < move_s
        if moving:
            target = target + velocity * dt
        if not goal.offer(logic, 'world', target, q, round(clock[0] * 1e9)) and goal.rejected:
            held += 1
        logic.on_pose('world', robot, q)
        command = logic.tick()
        if command is not None:
            robot = robot + dt * command.linear
        if moving and k * dt >= move_s / 2:
            lags.append(float(np.linalg.norm(robot - target)))
        if moving and (k + 1) * dt >= move_s:
            lag_at_stop = float(np.linalg.norm(robot - target))
    return {'lag_at_stop': lag_at_stop, 'mean_lag': float(np.mean(lags)),
            'final_error': float(np.linalg.norm(robot - target)), 'held': float(held),
            'goal_speed': float(np.linalg.norm(velocity))}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--move', type=float, default=2.0, help='goal motion, s')
    parser.add_argument('--settle', type=float, default=3.0, help='time after it stops, s')
    options = parser.parse_args(argv)
    x, v = spiral_demonstrations()
    model = stable_vf_ros.fit(x, v, SPIRAL_GOAL, workspace=stable_vf_ros.Workspace(
        *SPIRAL_WORKSPACE), seed=0, lyapunov='quadratic', proof='filter', hidden_neurons=30,
        frame_id='world')
    bound = SPEED_FRACTION * MAX_SPEED
    print(f'moving goal, 2-D spiral model (certified: {model.certified}), {RATE_HZ:g} Hz, '
          f'speed bound {bound:g} m/s (goal_speed_fraction {SPEED_FRACTION} x '
          f'max_linear_speed {MAX_SPEED}), {options.move:g} s of motion, {options.settle:g} s '
          'to settle')
    print('| goal speed | % of bound | lag at stop [mm] | mean lag [mm] | final error [mm] | '
          'held poses |')
    print('|---|---|---|---|---|---|')
    for fraction in (0.1, 0.5, 1.0):
        figures = track(model, fraction, options.move, options.settle)
        print(f"| {figures['goal_speed']:.4f} m/s | {100 * fraction:.0f} | "
              f"{1e3 * figures['lag_at_stop']:.1f} | {1e3 * figures['mean_lag']:.1f} | "
              f"{1e3 * figures['final_error']:.2f} | {figures['held']:.0f} |")
    return 0


if __name__ == '__main__':
    sys.exit(main())
