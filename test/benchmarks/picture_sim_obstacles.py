"""Picture of the sim arm going around a box on its path, static and moving (doc/ figure).

Runs the closed loop of ``test/ros/test_sim_obstacles.py`` twice (installed sim_arm and
generator over loopback DDS: a box from an obstacles file, then a box sliding across the path on
the ``obstacles`` topic) and draws the end effector's path in the x-y and x-z planes with the
box (the moving one at a few instants), the start and the goal.

    python test/benchmarks/picture_sim_obstacles.py [--output doc/sim_arm_obstacles.png]
"""

from __future__ import annotations

import argparse
import pathlib
import sys
import tempfile

REPO_ROOT = pathlib.Path(__file__).resolve().parent.parent.parent
for path in (REPO_ROOT, REPO_ROOT / 'test'):
    if str(path) not in sys.path:
        sys.path.insert(0, str(path))

import conftest  # noqa: E402  (the loopback DDS profile and a domain of our own)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--output', default=str(REPO_ROOT / 'doc' / 'sim_arm_obstacles.png'))
    options = parser.parse_args(argv)
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    import rclpy
    from matplotlib.patches import Rectangle
    from rclpy.context import Context
    from sim_loop import record_and_train, run_around_a_box

    with tempfile.TemporaryDirectory(prefix='sim_obstacles_') as directory:
        work = pathlib.Path(directory)
        model_path, model, _ = record_and_train(work, '-p', 'plot:=false')
        context = Context()
        rclpy.init(context=context)
        harness = conftest.RosHarness(context)
        try:
            runs = {moving: run_around_a_box(harness, model_path, model, work, moving=moving)
                    for moving in (False, True)}
        finally:
            harness.close()
            context.try_shutdown()
    figure, axes = plt.subplots(2, 2, figsize=(10, 9))
    for column, (moving, run) in enumerate(runs.items()):
        for row, (i, j, label) in enumerate(((0, 1, 'y'), (0, 2, 'z'))):
            ax = axes[row, column]
            snapshots = run.boxes[:: max(1, len(run.boxes) // 5)] if moving else run.boxes[:1]
            for k, centre in enumerate(snapshots):
                ax.add_patch(Rectangle((centre[i] - run.half[i], centre[j] - run.half[j]),
                                       2 * run.half[i], 2 * run.half[j], color='tab:red',
                                       alpha=0.15 + 0.5 * k / max(len(snapshots), 1)))
            ax.plot(run.positions[:, i], run.positions[:, j], color='tab:blue', lw=1.5,
                    label='end effector')
            ax.plot(*run.start[[i, j]], 'o', color='tab:green', label='start')
            ax.plot(*run.goal[[i, j]], '*', color='k', ms=12, label='goal')
            ax.set_xlabel('x [m]')
            ax.set_ylabel(f'{label} [m]')
            ax.set_aspect('equal', adjustable='datalim')
            ax.set_title(('moving box (0.02 m/s across the path)' if moving else
                          'static box (obstacles file)') + f': gap >= {run.gaps.min():.3f} m')
    axes[0, 0].legend(loc='upper left', bbox_to_anchor=(0.0, -0.12), ncol=3, fontsize=8)
    figure.tight_layout()
    figure.savefig(options.output, dpi=110)
    print(f'wrote {options.output}: reached {[run.reached for run in runs.values()]}, '
          f'smallest gap to the box {[round(float(run.gaps.min()), 4) for run in runs.values()]}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
