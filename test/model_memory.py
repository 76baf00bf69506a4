"""Model files at the loader's limits, and a loader in a subprocess that reports its peak memory.

:func:`largest_model` is the largest model file the trainer can write today, built at its
sizes (not trained). What grows in a model file (``StableVectorField.to_content``), at the
trainer's maxima:

* the network: ``input_weights`` (R, d), ``biases`` (R,), ``output_weights`` (d, R), with R the
  trainer's cap on ``hidden_neurons`` (100 000) and d = ``MAX_CORNER_DIMS`` = 10, the largest
  dimension Alg. 1 treats fully (Omega's corners are part of every draw up to it; task space
  has 2-3 axes, pose 6, a joint model one per joint);
* the report's constraint points ``U1_points`` and ``U2_points``: Alg. 1 adds at most
  ``violators_per_iteration`` points per condition and iteration, for ``max_iterations``
  iterations in each of ``certificate_rounds + 1`` rounds, plus the certificate's listed
  failing cells (``MAX_LISTED_CELLS`` each for the interior and the border) after each round;
  the iteration count is at the trainer's default (``max_iterations`` has no cap, but each
  iteration re-solves a QP with R d unknowns: at these sizes one constraint row alone is 8 MB);
* everything else (the candidate P (d, d), the filter, metadata, options, timings, the
  certificate) is a few kB.

The weights are drawn like a fit's (:meth:`ExtremeLearningMachine.initialize`, read-out of the
size a fit gives), so their ``repr`` takes the characters real ones take.
"""

from __future__ import annotations

import dataclasses
import json
import os
import pathlib
import subprocess
import sys
from typing import Any

import numpy as np
from certificates import make_certificate

from stable_vf_ros import FitOptions, StableVectorField
from stable_vf_ros.core.certificate.cover import MAX_LISTED_CELLS
from stable_vf_ros.core.elm import ExtremeLearningMachine
from stable_vf_ros.core.model import (
    FORMAT_TAG,
    FORMAT_VERSION,
    MAX_CORNER_DIMS,
    MAX_FILE_BYTES,
    MAX_JSON_ITEMS,
)
from stable_vf_ros.core.workspace import Workspace
from stable_vf_ros.trainer.config import TrainerConfig

LARGEST_HIDDEN = int(next(spec for spec in dataclasses.fields(TrainerConfig)
                          if spec.name == 'hidden_neurons').metadata['high'])
LARGEST_DIMS = MAX_CORNER_DIMS
_OPTIONS = FitOptions()
LARGEST_POINTS_PER_CONDITION = (_OPTIONS.certificate_rounds + 1) * (
    _OPTIONS.max_iterations * _OPTIONS.violators_per_iteration + MAX_LISTED_CELLS)


def largest_model(n_hidden: int = LARGEST_HIDDEN, n_dims: int = LARGEST_DIMS,
                  n_points: int = LARGEST_POINTS_PER_CONDITION,
                  seed: int = 0) -> StableVectorField:
    """A model with the arrays and report point lists of the largest file (random values).

    Parameters
    ----------
    n_hidden, n_dims : int
        R and d.
    n_points : int
        Constraint points stored per condition (``U1_points``, ``U2_points``).
    seed : int
        Seeds the values.
    """
    rng = np.random.default_rng(seed)
    space = Workspace(-rng.uniform(0.5, 1.0, n_dims), rng.uniform(0.5, 1.0, n_dims))
    elm = ExtremeLearningMachine.initialize(space, n_hidden, rng, input_gain=6.0,
                                            output_scale=0.37)
    elm.output_weights = rng.normal(scale=1.0 / np.sqrt(n_hidden), size=(n_dims, n_hidden))
    report = {
        'seed': seed, 'options': dataclasses.asdict(_OPTIONS), 'n_dims': n_dims,
        'U1_points': space.sample_interior(rng, n_points).tolist(),
        'U2_points': space.sample_border(rng, n_points)[0].tolist(),
        'timings': {'total': 1.0}, 'certified': True}
    model = StableVectorField(elm, np.diag(np.linspace(0.1, 1.0, n_dims)), np.zeros(n_dims),
                              space, frame_id='base_link', units='rad',
                              axes=[f'joint_{k}' for k in range(n_dims)], report=report,
                              space='joint')
    model.certificate = make_certificate(n_dims=n_dims, hidden_neurons=n_hidden,
                                         field_digest=model.field_digest())
    return model


def write_densest_array(path: pathlib.Path, size: int = MAX_FILE_BYTES) -> int:
    """Write ``[0,0,...,0]`` of exactly ``size`` bytes: the most JSON values per byte.

    Returns
    -------
    int
        The number of values in the array.
    """
    count = (size - 1) // 2  # '[' then count - 1 times '0,' then '0]'
    block = b'0,' * 2**20
    with path.open('wb') as stream:
        stream.write(b'[' + b' ' * (size - 1 - 2 * count))
        remaining = count - 1
        while remaining > 0:
            stream.write(block[:2 * min(remaining, 2**20)])
            remaining -= 2**20
        stream.write(b'0]')
    assert path.stat().st_size == size
    return count


def write_densest_document(path: pathlib.Path, size: int = MAX_FILE_BYTES,
                           items: int = MAX_JSON_ITEMS) -> int:
    """Write a model-file document whose content is one array of numbers, at both limits.

    ``{"content": {"padding": [...]}, "format": ..., "sha256": <wrong>, "version": ...}`` with
    as many numbers as the item limit allows, each literal as long as the size limit then
    allows (distinct values, so each parses to a float object of its own). The loader parses
    it and computes its checksum (the memory-heavy steps) before refusing it.

    Returns
    -------
    int
        The number of numbers.
    """
    head = b'{"content": {"padding": ['
    tail = (f'0]}}, "format": "{FORMAT_TAG}", "sha256": "{"0" * 64}", "version": '
            f'{FORMAT_VERSION}}}').encode()
    count = items - 10  # the other items: 3 brackets, 5 colons, 3 commas of the document
    digits = (size - len(head) - len(tail)) // (count - 1) - 3  # '0.' digits ','
    rng = np.random.default_rng(0)
    block = b''.join(f'0.{value:0{digits}d},'.encode()
                     for value in rng.integers(10**(digits - 1), 10**digits, size=4096,
                                               dtype=np.int64))
    with path.open('wb') as stream:
        stream.write(head)
        remaining = count - 1
        while remaining > 0:
            stream.write(block[:(digits + 3) * min(remaining, 4096)])
            remaining -= 4096
        stream.write(tail)
    assert path.stat().st_size <= size
    return count


# The peak is the process's VmHWM: its ru_maxrss (RUSAGE_SELF) starts at the parent's high-water
# mark on Linux (inherited through fork and exec: a child of a 300 MiB parent reports 311 MiB
# where its own peak is 11 MiB), so it would hide a load's peak below the test process's.
_LOADER = """
import json, resource, sys, time
from stable_vf_ros import ModelFileError, load_model
def status(field):
    with open('/proc/self/status') as stream:
        return int(stream.read().split(field + ':')[1].split()[0]) * 1024
if len(sys.argv) > 2:  # cap the address space at what the process has now plus a headroom
    resource.setrlimit(resource.RLIMIT_AS, (status('VmSize') + int(sys.argv[2]),
                                            resource.RLIM_INFINITY))
before = status('VmHWM')
start, start_cpu = time.perf_counter(), time.process_time()
try:
    load_model(sys.argv[1])
    outcome = 'loaded'
except ModelFileError as error:
    outcome = 'refused: ' + str(error)
seconds, cpu_seconds = time.perf_counter() - start, time.process_time() - start_cpu
print(json.dumps({'outcome': outcome, 'peak_before': before, 'peak': status('VmHWM'),
                  'ru_maxrss': resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024,
                  'seconds': seconds, 'cpu_seconds': cpu_seconds}))
"""


def load_in_subprocess(path: pathlib.Path, address_space_headroom: int | None = None,
                       root: pathlib.Path | None = None) -> dict[str, Any]:
    """Load a model file in a fresh interpreter.

    Parameters
    ----------
    path : path
        The model file.
    address_space_headroom : int, optional
        Limit the process's address space (``RLIMIT_AS``) to what it maps after the imports
        plus this many bytes, so that a larger allocation raises ``MemoryError``.
    root : path, optional
        The checkout whose ``stable_vf_ros`` loads (default: this one; the benchmark compares
        with another).

    Returns
    -------
    dict
        ``outcome`` ('loaded' or 'refused: <message>'), ``peak_before`` and ``peak`` (bytes:
        the process's peak resident set, VmHWM, after the imports and after loading),
        ``ru_maxrss`` (bytes; includes the parent's high-water mark), ``seconds`` (wall) and
        ``cpu_seconds`` (the process's CPU time: the figure on a shared machine).
    """
    root = root or pathlib.Path(__file__).resolve().parent.parent
    env = {**os.environ, 'PYTHONPATH': os.pathsep.join(
        [str(root), os.environ.get('PYTHONPATH', '')])}
    extra = [] if address_space_headroom is None else [str(address_space_headroom)]
    result = subprocess.run([sys.executable, '-c', _LOADER, str(path), *extra],
                            capture_output=True, text=True, env=env, cwd=root, timeout=600,
                            check=False)
    assert result.returncode == 0, result.stdout + result.stderr
    report: dict[str, Any] = json.loads(result.stdout.strip().splitlines()[-1])
    return report


def memory_bound(size: int) -> int:
    """The bound of issue 17 on a load's peak memory: 10 x the file size + 200 MB (bytes)."""
    return 10 * size + 200 * 10**6
