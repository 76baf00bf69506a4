"""Joint-space training: read a 7-joint JointState recording and learn from it, per storage.

For each storage a recording of three bent minimum-jerk reaches of a 7-joint arm plus a still
gripper joint (100 Hz, ``test/demo_bags.py``) is written to a temporary directory; the trainer's
pipeline reads it (``space: joint``, default joints: the 7 that move) and fits the field
without the certificate (median of ``--repeats`` runs), then once with it. Prints a Markdown
table.

    PYTHONPATH=test:. python test/benchmarks/benchmark_joint_space.py [--storages ...]
"""

from __future__ import annotations

import argparse
import pathlib
import statistics
import sys
import tempfile
import time
from collections.abc import Sequence

from bag_factory import STORAGES
from demo_bags import write_joint_bag

from stable_vf_ros.trainer.pipeline import TrainerConfig, fit_model, load_training_data

SUFFIX = {'mcap': '.mcap', 'db3': '.db3', 'ros1': '.bag'}


def measure(storage: str, repeats: int, certify: bool, directory: pathlib.Path) -> str:
    """Return one table row for ``storage``."""
    bag = write_joint_bag(directory / f'reaches_{storage}{SUFFIX.get(storage, "")}',
                          storage=storage, extra_joints=1)
    config = TrainerConfig(bags=(str(bag),), space='joint', certify=False, output='unused')
    reads, fits = [], []
    for _ in range(repeats):
        tick = time.perf_counter()
        data = load_training_data(config)
        reads.append(time.perf_counter() - tick)
        tick = time.perf_counter()
        model = fit_model(config, data)
        fits.append(time.perf_counter() - tick)
    row = (f'| {storage} | {len(data.axes)} | {sum(d.n_samples for d in data.demonstrations)} | '
           f'{statistics.median(reads):.3f} | {statistics.median(fits):.2f} | '
           f'{model.report["iterations"]} |')
    if not certify:
        return row + ' - | - |'
    tick = time.perf_counter()
    certified = fit_model(TrainerConfig(bags=(str(bag),), space='joint', output='unused'), data)
    return row + (f' {time.perf_counter() - tick:.2f} | '
                  f'{"certified" if certified.certified else "not certified"} |')


def main(argv: Sequence[str] | None = None) -> int:
    """Run the benchmark and print the table."""
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--storages', nargs='+', default=list(STORAGES), choices=STORAGES)
    parser.add_argument('--repeats', type=int, default=3)
    parser.add_argument('--no-certify', action='store_true')
    arguments = parser.parse_args(argv)
    command = ' '.join(['python test/benchmarks/benchmark_joint_space.py', *argv])
    lines = [f'Command: `{command}`', '',
             '| storage | joints | samples | read + segment s | fit s (no certificate) | '
             'iterations | fit + certificate s | certificate |',
             '|---|---|---|---|---|---|---|---|']
    with tempfile.TemporaryDirectory() as scratch:
        lines += [measure(storage, arguments.repeats, not arguments.no_certify,
                          pathlib.Path(scratch)) for storage in arguments.storages]
    print('\n'.join(lines))
    return 0


if __name__ == '__main__':
    sys.exit(main())
