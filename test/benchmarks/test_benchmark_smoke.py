"""Smoke run of ``test/benchmark_lasa.py`` (one shape, one seed) so the script cannot rot."""

from __future__ import annotations

import json
import re

import benchmark_lasa
import numpy as np
import pytest
from numpy.testing import assert_allclose

import stable_vf_ros


def test_the_26_single_pattern_shapes_are_listed():
    shapes = benchmark_lasa.single_pattern_shapes()
    assert len(shapes) == 26
    assert 'Sshape' in shapes and not any(s.startswith('Multi_Models') for s in shapes)


def test_lpv_metrics_match_their_definitions():
    rng = np.random.default_rng(0)
    x = rng.normal(size=(50, 2))
    v = rng.normal(size=(50, 2))
    v[-1] = 0.0  # a demonstration's last sample: the cosine is undefined and skipped
    exact = benchmark_lasa.lpv_errors(lambda _: v, x, v)
    assert_allclose([exact['rmse'], exact['e_dot']], [0.0, 0.0], atol=1e-12)
    doubled = benchmark_lasa.lpv_errors(lambda _: 2 * v, x, v)
    assert_allclose(doubled['rmse'], np.mean(np.sqrt(np.mean(v**2, axis=1))))
    assert_allclose(doubled['e_dot'], 0.0, atol=1e-12)
    reversed_field = benchmark_lasa.lpv_errors(lambda _: -v, x, v)
    assert_allclose(reversed_field['e_dot'], 2.0)


def test_benchmark_runs_on_one_shape_and_one_seed(tmp_path, capsys):
    output = tmp_path / 'lasa.md'
    assert benchmark_lasa.main(['--quick', '--shapes', 'Sshape', '--seeds', '1', '--quiet',
                                '--output', str(output)]) == 0
    table = output.read_text()
    assert table in capsys.readouterr().out  # printed and written alike
    for heading in ('## Time per 2-D model', '## Paper protocol, S-shape (Tab. 1)',
                    '## LPV-DS protocol'):
        assert heading in table
    assert '| -4 | with |' in table and '| -4 | without |' in table
    records = json.loads(output.with_suffix('.json').read_text())
    assert [r['protocol'] for r in records] == ['paper', 'lpv']
    for record in records:
        assert record['shape'] == 'Sshape' and record['seed'] == 0
        # timings are reported, not compared: a loaded machine reorders them
        assert record['ridge_seconds'] > 0 and record['fit_seconds'] > 0
        assert 0 <= record['S_over_Ns'] <= 1
        assert record['certificate_seconds'] > 0
        assert isinstance(record['certified'], bool)
        assert record['certified'] <= record['dense_passed']  # certified implies dense ok
    paper, lpv = records
    assert paper['eps'] == 1e-4 and paper['n_U1'] >= 0
    assert lpv['test_rmse'] > 0 and 0 <= lpv['test_e_dot'] <= 2
    # the table shows this run's figures, not only the anchors
    row = rf"\| Sshape( \*)? \| {lpv['test_rmse']:.2f} \| {lpv['test_e_dot']:.3f} \|"
    assert re.search(row, table), row


def test_unknown_shape_is_rejected():
    with pytest.raises(SystemExit):
        benchmark_lasa.parse_arguments(['--shapes', 'NoSuchShape'])


def test_a_model_that_cannot_be_trained_is_recorded_not_fatal():
    def failing():
        raise stable_vf_ros.TrainingError('Alg. 1 did not converge')

    kept, lines = [], []
    benchmark_lasa.run([({'protocol': 'lpv', 'shape': 'Sshape', 'seed': 3}, failing)],
                       kept.append, lines.append)
    assert kept == [{'protocol': 'lpv', 'shape': 'Sshape', 'seed': 3,
                     'error': 'TrainingError: Alg. 1 did not converge'}]
    assert 'TRAINING FAILED' in lines[0]


def _dtw_double_loop(a: np.ndarray, b: np.ndarray, combine=lambda cost, best: cost + best):
    table = np.full((len(a) + 1, len(b) + 1), np.inf)
    table[0, 0] = 0.0
    for i in range(1, len(a) + 1):
        for j in range(1, len(b) + 1):
            best = min(table[i - 1, j], table[i, j - 1], table[i - 1, j - 1])
            table[i, j] = combine(np.linalg.norm(a[i - 1] - b[j - 1]), best)
    return table[-1, -1]


@pytest.mark.parametrize(('n', 'm'), [(1, 1), (1, 7), (9, 4), (37, 53)])
def test_vectorised_dtw_and_frechet_match_the_double_loop(n, m):
    from stable_vf_ros.core.evaluation import dtw_distance, frechet_distance

    rng = np.random.default_rng(n * 100 + m)
    a, b = rng.normal(size=(n, 2)), rng.normal(size=(m, 2))
    assert_allclose(dtw_distance(a, b), _dtw_double_loop(a, b), rtol=1e-12)
    assert_allclose(frechet_distance(a, b), _dtw_double_loop(a, b, max), rtol=1e-12)
    assert dtw_distance(a, a) == 0.0


def test_dtwd_protocol_runs_per_candidate(tmp_path):
    output = tmp_path / 'dtwd.md'
    assert benchmark_lasa.main(['--protocols', 'dtwd', '--shapes', 'Line', '--seeds', '1',
                                '--candidates', 'quadratic', '--quiet',
                                '--output', str(output)]) == 0
    table = output.read_text()
    assert '## DTWD protocol' in table
    assert '| LPV-DS (Figueroa & Billard 2018) | 1749 ± 1608 |' in table
    (record,) = json.loads(output.with_suffix('.json').read_text())
    assert record['protocol'] == 'dtwd' and record['candidate'] == 'quadratic'
    assert len(record['dtwd_demos']) == 3 and record['dtwd'] > 0
    assert record['frechet_100'] > 0 and record['dtw_100_per_point'] > 0
    assert record['dtwd'] < 1000  # mm: Line is easy for every candidate (~240)
    assert f"| quadratic | {record['dtwd']:.0f} ± 0 | Line ({record['dtwd']:.0f}) | 0 |" in table
    assert '| 1/1 | 1/1 | 0 |' in table  # certified, S/N_s = 1, no start left Omega


def test_tilted_planes_are_rigid_seeded_and_off_every_axis():
    first = benchmark_lasa.tilted_embeddings(5, translation=300.0)
    again = benchmark_lasa.tilted_embeddings(5, translation=300.0)
    assert [e.rotation.tolist() for e in first] == [e.rotation.tolist() for e in again]
    rng = np.random.default_rng(1)
    planar = rng.normal(size=(20, 2)) * 100.0
    for embedding in first:
        normal = embedding.normal
        # the plane's normal is >= 20 deg from every coordinate axis, so no rotation is about one
        assert np.degrees(np.arccos(np.max(np.abs(normal)))) >= 20.0 - 1e-9
        assert_allclose(np.linalg.norm(embedding.translation), 300.0)
        mapped = embedding.points(planar)
        assert_allclose(np.linalg.norm(mapped[:, None] - mapped[None], axis=-1),
                        np.linalg.norm(planar[:, None] - planar[None], axis=-1), atol=1e-9)
        assert_allclose((mapped - embedding.translation) @ normal, 0.0, atol=1e-9)
        assert_allclose(embedding.vectors(planar), mapped - embedding.translation, atol=1e-9)


def test_tilted_embedding_prints_the_table_beside_2d(tmp_path):
    output = tmp_path / 'tilted.md'
    assert benchmark_lasa.main(['--protocols', 'dtwd', '--embedding', 'tilted', '--rotations',
                                '2', '--shapes', 'Line', '--seeds', '1', '--candidates',
                                'quadratic', '--translation', '100', '--quiet',
                                '--output', str(output)]) == 0
    table = output.read_text()
    assert '## Tilted planes in 3-D (DTWD protocol), 1 shapes × 1 seed(s) × 2 rotation(s)' in table
    records = json.loads(output.with_suffix('.json').read_text())
    planar = [r for r in records if r['embedding'] == 'plane']
    tilted = [r for r in records if r['embedding'] == 'tilted']
    assert len(planar) == 1 and sorted(r['rotation'] for r in tilted) == [0, 1]
    for record in tilted:
        assert len(record['omega_low']) == 3 and np.isfinite(record['dtwd'])
        assert 0 < record['dtwd'] < 2000  # mm: Line stays easy in a tilted plane (~250)
    # Omega is the box fit builds around the rotated training data (none is passed to fit)
    embeddings = benchmark_lasa.tilted_embeddings(2, translation=100.0)
    demos = benchmark_lasa.load_demos('Line', every=2, scale=1.0)
    for record in tilted:
        embedding = embeddings[record['rotation']]
        x, _ = embedding.demos(demos).stacked([0, 1, 2, 3])
        omega = stable_vf_ros.Workspace.around(x, embedding.translation)
        assert_allclose(record['omega_low'], omega.low, rtol=1e-12)
        assert_allclose(record['omega_high'], omega.high, rtol=1e-12)
    ratio = np.mean([r['dtwd'] for r in tilted]) / planar[0]['dtwd']
    section = table.split('## Tilted planes in 3-D')[1]
    row = next(line for line in section.splitlines() if line.startswith('| quadratic |'))
    cells = [cell.strip() for cell in row.split('|')[1:-1]]
    assert cells[2] == f"{planar[0]['dtwd']:.0f}" and cells[3] == f'{ratio:.2f}'
    assert cells[11] == '1.00'  # the quadratic candidate is its own timing baseline
    assert '| LPV-DS (Figueroa & Billard 2018, 2-D) | | 1749 ± 1608 |' in table
    frame = next(line for line in table.splitlines() if line.startswith('- quadratic: mean DTWD'))
    assert 'largest relative deviation from their mean' in frame
    assert '| Line |' in table
