"""Smoke run of ``test/benchmarks/benchmark_dimensions.py`` (small sets) so it cannot rot."""

from __future__ import annotations

import benchmark_dimensions
import numpy as np
from numpy.testing import assert_allclose


def test_the_data_sets_have_the_documented_shapes() -> None:
    for n_dims in (2, 5, 7):
        x, v, goal = benchmark_dimensions.lasa_stacked(n_dims)
        assert x.shape == v.shape == (750, n_dims) and goal.shape == (n_dims,)
    x, v, goal = benchmark_dimensions.joint_reaches()
    assert x.shape == v.shape == (1503, 7)
    # Smooth reaches: they start at rest and end at rest on the goal.
    assert_allclose(x[500], goal, atol=1e-12)
    assert_allclose(v[[0, 500, 501, 1002]], 0.0, atol=1e-12)
    assert np.all(np.abs(np.diff(v[:501], axis=0)) < 0.01)


def test_benchmark_prints_the_table(tmp_path, capsys) -> None:
    output = tmp_path / 'dimensions.md'
    assert benchmark_dimensions.main(['--sets', 'lasa2', 'lasa3', '--repeats', '1',
                                      '--solvers', '2', '--ticks', '200',
                                      '--output', str(output)]) == 0
    table = output.read_text()
    assert table == capsys.readouterr().out.rstrip('\n') + '\n'
    assert table.startswith('Command: `python test/benchmarks/benchmark_dimensions.py --sets')
    rows = [line for line in table.splitlines() if line.startswith('| lasa')]
    assert [row.split('|')[1].strip() for row in rows] == ['lasa2', 'lasa3']
    assert all('certified' in row for row in rows)
    solvers = [line.split('|')[1].strip() for line in table.splitlines()
               if line.startswith(('| daqp', '| nnls', '| osqp'))]
    assert solvers == ['daqp', 'nnls', 'osqp']
    outputs = [line.split('|')[1].strip() for line in table.splitlines()
               if line.startswith(('| twist', '| pose'))]
    assert outputs == ['twist', 'pose']
    # 2-D: auto's neural candidate, proven by the grid; 3-D: auto's filter pool
    assert 'certified (grid)' in rows[0] and 'certified (filter)' in rows[1]


def test_above_four_dimensions_the_filter_proves(capsys) -> None:
    row = benchmark_dimensions.record('lasa5', 1, True, {})
    assert row['certified'] and row['proof'] == 'filter'
    assert row['filter']['on_omega']['points'] == 100_000
    table = benchmark_dimensions.render([row], [], ['--sets', 'lasa5'])
    assert 'certified (filter)' in table and ' / ' in table.splitlines()[-1]
