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


def test_the_fidelity_sets_keep_demonstrations_apart_and_consistent() -> None:
    stacked = benchmark_dimensions.fidelity_set('stacked3')
    assert len(stacked.positions) == 7 and stacked.positions[0].shape == (500, 3)
    joints = benchmark_dimensions.fidelity_set('joints7_away')
    assert len(joints.positions) == 7 and joints.positions[0].shape[1] == 7
    for demos in (stacked, joints):
        for positions, velocities in zip(demos.positions, demos.velocities, strict=True):
            # v points along the path (one clock for every coordinate of the stacked shapes)
            steps = np.gradient(positions, axis=0)[3:-3]
            moving = velocities[3:-3]
            keep = np.linalg.norm(moving, axis=1) > 0.05 * np.abs(moving).max()
            cosine = np.sum(steps[keep] * moving[keep], axis=1) / (
                np.linalg.norm(steps[keep], axis=1) * np.linalg.norm(moving[keep], axis=1))
            assert np.percentile(cosine, 5) > 0.999  # one clock each: 0.95 without
    # joint velocities in rad/s at 50 Hz (every 2nd sample of 100 Hz)
    derivative = np.gradient(joints.positions[0], 0.02, axis=0)
    assert_allclose(derivative[2:-2], joints.velocities[0][2:-2], atol=1e-3)
    for positions in joints.positions:
        offset = positions[0] - joints.goal
        # every joint first moves away from its goal value, then ends on it
        assert np.all(np.sign(positions[10] - positions[0]) == np.sign(offset))
        assert_allclose(positions[-1], joints.goal, atol=1e-9)
    nearest = benchmark_dimensions.nearest_training_dtwd(stacked)
    assert len(nearest) == 3 and all(np.isfinite(nearest)) and min(nearest) > 0


def test_fidelity_table_is_printed_with_finite_figures(tmp_path) -> None:
    output = tmp_path / 'fidelity.md'
    assert benchmark_dimensions.main(['--fidelity', 'stacked2', '--candidates', 'quadratic',
                                      '--quiet', '--output', str(output)]) == 0
    table = output.read_text()
    assert '| set | d | samples |' not in table  # --fidelity alone: no Alg. 1 table
    (row,) = [line for line in table.splitlines() if line.startswith('| stacked2 |')]
    cells = [cell.strip() for cell in row.split('|')[1:-1]]
    assert cells[:4] == ['stacked2', '2', '2000', 'quadratic']
    dtwd, nearest, ratio = (float(cells[k]) for k in (4, 5, 6))
    assert all(np.isfinite([dtwd, nearest, ratio])) and dtwd > 0 and nearest > 0
    assert abs(ratio - dtwd / nearest) < 0.02 * ratio + 0.01
    assert cells[7].startswith('1/1') and cells[10] == '1.00'


def test_raw_clocks_keep_lasa_velocities_as_they_are() -> None:
    one = benchmark_dimensions.stacked_demos(4)
    raw = benchmark_dimensions.stacked_demos(4, one_clock=False)
    for k in range(7):
        assert_allclose(raw.positions[k], one.positions[k])
        assert_allclose(raw.velocities[k][:, :2], one.velocities[k][:, :2])  # the first clock
        ratio = one.velocities[k][:, 2:] / np.where(raw.velocities[k][:, 2:] == 0, np.nan,
                                                    raw.velocities[k][:, 2:])
        assert np.nanstd(ratio) < 1e-9 * np.nanmean(ratio)  # one factor: the periods' ratio
    assert not np.allclose(raw.velocities[0], one.velocities[0])
