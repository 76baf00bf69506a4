"""Learned orientation vs the goal law on reaches whose orientation turns through 90 degrees.

Three bent minimum-jerk reaches (100 Hz, ``test/orientation_demos.py``) turn the tool through
90 degrees about slightly different axes while their rotation vector swings sideways by
0.55 rad on the way (a curved orientation profile; the recorder flips the quaternion sign of
every third sample). The trainer's pipeline learns the pose-space model (``orientation:
auto``, certified); per demonstration the reproduction from its start is compared with the
demonstrated orientation profile, as is the generator's fixed goal law
``omega = -k log(q q_goal^-1)`` from the same start (``--gains``). Then 100 random starts in
Omega are integrated (S/N_s). Prints Markdown tables.

    PYTHONPATH=test:. python test/benchmarks/benchmark_orientation.py [--seed 0]
"""

from __future__ import annotations

import argparse
import pathlib
import sys
import tempfile
import time
from collections.abc import Sequence

import numpy as np
from orientation_demos import orientation_profiles, write_orientation_bag

from stable_vf_ros.core.evaluation import convergence_from_random_starts
from stable_vf_ros.trainer.pipeline import TrainerConfig, fit_model, load_training_data


def main(argv: Sequence[str] | None = None) -> int:
    """Run the benchmark and print the tables."""
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument('--gains', type=float, nargs='+', default=[0.5, 2.0, 8.0])
    parser.add_argument('--starts', type=int, default=100)
    arguments = parser.parse_args(argv)
    command = ' '.join(['PYTHONPATH=test:. python test/benchmarks/benchmark_orientation.py',
                        *argv])
    with tempfile.TemporaryDirectory() as scratch:
        bag = write_orientation_bag(pathlib.Path(scratch) / 'turns')
        config = TrainerConfig(bags=(str(bag),), output='unused', seed=arguments.seed)
        tick = time.perf_counter()
        data = load_training_data(config)
        model = fit_model(config, data)
        seconds = time.perf_counter() - tick
    lines = [f'Command: `{command}`', '',
             f'Model: d = {model.n_dims} ({", ".join(model.axes)}), '
             f'{"certified" if model.certified else "NOT certified"} '
             f'({model.certificate.proof if model.certificate else "-"}), read + fit '
             f'{seconds:.2f} s', '',
             '| demo | learned: Frechet deg | learned: DTW/point deg | '
             + ' | '.join(f'goal law k={k:g}: Frechet deg | DTW/point deg'
                          for k in arguments.gains) + ' |',
             '|---|---|---|' + '---|---|' * len(arguments.gains)]
    per_gain = [orientation_profiles(model, data, gain=k) for k in arguments.gains]
    for number, row in enumerate(per_gain[0]):
        cells = [f'{row["learned"]["frechet_deg"]:.2f}',
                 f'{row["learned"]["dtw_per_point_deg"]:.2f}']
        for rows in per_gain:
            law = rows[number]['goal_law']
            cells += [f'{law["frechet_deg"]:.1f}', f'{law["dtw_per_point_deg"]:.1f}']
        lines.append(f'| #{number} | ' + ' | '.join(cells) + ' |')
    result = convergence_from_random_starts(model.velocity, model.goal, model.workspace,
                                            n_starts=arguments.starts, seed=arguments.seed)
    lines += ['', '| random starts in Omega | converged | left Omega | largest final distance '
              '(bounds the angle) |', '|---|---|---|---|',
              f'| {result["n_starts"]} | {result["n_converged"]} | '
              f'{result["n_left_workspace"]} | {result["final_distance_max"]:.4f} '
              f'({np.degrees(result["final_distance_max"]):.2f} deg) |']
    print('\n'.join(lines))
    return 0


if __name__ == '__main__':
    sys.exit(main())
