"""Benchmark: time and peak memory of ``load_model`` on model files at the loader's limits.

Writes, in a temporary directory, the files of ``test/core/test_model_memory.py`` and loads
each in a fresh interpreter that reports its time and peak resident set (VmHWM, the
interpreter and imports included; not ``ru_maxrss``, which starts at the parent's high-water
mark):

* ``over limit``: a sparse file one byte over ``MAX_FILE_BYTES`` (refused by its size);
* ``densest array``: ``[0,0,...]`` of ``MAX_FILE_BYTES`` bytes (refused by its item count);
* ``densest document``: a model-file document of ``MAX_JSON_ITEMS`` numbers filling
  ``MAX_FILE_BYTES`` (parsed and checksummed, refused by its checksum);
* ``largest model``: the largest model the trainer can write (``model_memory.largest_model``);
* ``padded model`` (``--padded-mib``): a valid model whose report is padded with numbers to
  that size, as in issue 17 (200 MiB: 43 s and 3.6 GiB before; now over the limit).

``--baseline-root`` loads the same files with another checkout too (e.g. the code before this
change), printing both figures and their ratio from the same run. The bound of issue 17 is
peak <= 10 x file size + 200 MB.

Run: ``python test/benchmarks/benchmark_model_loading.py [--baseline-root DIR]``.
Not collected by pytest; ``test_benchmark_model_loading_smoke.py`` runs a tiny size.
"""

from __future__ import annotations

import argparse
import pathlib
import sys
import tempfile
from typing import Any

HERE = pathlib.Path(__file__).resolve().parent
REPO_ROOT = HERE.parent.parent
sys.path.insert(0, str(REPO_ROOT))
sys.path.insert(0, str(HERE.parent))  # test/: model_memory, certificates

MB = 10**6


def padded_model(path: pathlib.Path, size_mib: float) -> None:
    """Write a valid (small) model whose report carries numbers up to ``size_mib`` MiB."""
    import numpy as np
    from model_memory import largest_model

    model = largest_model(n_hidden=100, n_dims=3, n_points=10)
    # ~21 bytes a number in the file (repr of a random double and ', ').
    model.report['padding'] = np.random.default_rng(0).normal(
        size=int(size_mib * 2**20 / 21)).tolist()
    model.save(path)


def describe(result: dict[str, Any]) -> str:
    outcome = result['outcome']
    if outcome.startswith('refused: '):
        reason = outcome.split(': ', 2)[-1]
        outcome = 'refused (' + (reason if len(reason) < 60 else reason[:57] + '...') + ')'
    return (f'{result["seconds"]:7.2f} s (CPU {result["cpu_seconds"]:6.2f} s)  '
            f'peak {result["peak"] / 2**20:7.0f} MiB '
            f'(after imports {result["peak_before"] / 2**20:4.0f})  {outcome}')


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--hidden-neurons', type=int, default=None,
                        help='R of the largest model (default: the trainer cap)')
    parser.add_argument('--no-dense', action='store_true', help='skip the two dense files')
    parser.add_argument('--padded-mib', type=float, default=200.0,
                        help='size of the padded valid model (0: none)')
    parser.add_argument('--baseline-root', type=pathlib.Path, default=None,
                        help='another checkout to load the same files with')
    arguments = parser.parse_args()

    from model_memory import (
        LARGEST_HIDDEN,
        largest_model,
        load_in_subprocess,
        memory_bound,
        write_densest_array,
        write_densest_document,
    )

    from stable_vf_ros.core.model import MAX_FILE_BYTES, MAX_JSON_ITEMS

    print(f'limits: MAX_FILE_BYTES {MAX_FILE_BYTES} ({MAX_FILE_BYTES / 2**20:.0f} MiB), '
          f'MAX_JSON_ITEMS {MAX_JSON_ITEMS}')
    with tempfile.TemporaryDirectory() as scratch:
        directory = pathlib.Path(scratch)
        cases: list[tuple[str, pathlib.Path]] = []
        over = directory / 'over_limit.json'
        with over.open('wb') as stream:
            stream.truncate(MAX_FILE_BYTES + 1)
        cases.append(('over limit', over))
        if not arguments.no_dense:
            write_densest_array(directory / 'densest_array.json')
            cases.append(('densest array', directory / 'densest_array.json'))
            write_densest_document(directory / 'densest_document.json')
            cases.append(('densest document', directory / 'densest_document.json'))
        largest = directory / 'largest_model.json'
        largest_model(n_hidden=arguments.hidden_neurons or LARGEST_HIDDEN).save(largest)
        cases.append(('largest model', largest))
        if arguments.padded_mib > 0:
            padded_model(directory / 'padded.json', arguments.padded_mib)
            cases.append((f'padded model {arguments.padded_mib:g} MiB', directory / 'padded.json'))
        for name, path in cases:
            size = path.stat().st_size
            print(f'{name}: {size / MB:.1f} MB, bound {memory_bound(size) / 2**20:.0f} MiB')
            result = load_in_subprocess(path)
            print(f'  this checkout: {describe(result)}')
            if arguments.baseline_root is not None:
                baseline = load_in_subprocess(path, root=arguments.baseline_root)
                print(f'  baseline:      {describe(baseline)}')
                speedup = baseline['cpu_seconds'] / max(result['cpu_seconds'], 1e-3)
                print(f'  ratio baseline / this: CPU time {speedup:.1f} x, '
                      f'peak {baseline["peak"] / result["peak"]:.1f} x')


if __name__ == '__main__':
    main()
