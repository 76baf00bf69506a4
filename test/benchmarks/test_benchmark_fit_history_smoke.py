"""Smoke run of ``test/benchmarks/benchmark_fit_history.py`` (one shape, HEAD as the old code)."""

from __future__ import annotations

import benchmark_fit_history
import numpy as np


def test_two_codes_run_side_by_side(tmp_path, capsys) -> None:
    output = tmp_path / 'history.md'
    # HEAD's package exported beside this checkout's: every clone has HEAD
    assert benchmark_fit_history.main(['--before', 'HEAD', '--shapes', 'Line', '--blocks', '1',
                                       '--output', str(output)]) == 0
    table = output.read_text()
    assert table in capsys.readouterr().out
    rows = [[cell.strip() for cell in line.split('|')[1:-1]] for line in table.splitlines()
            if line.startswith(('| before |', '| today |'))]
    assert [row[:2] for row in rows] == [['before', 'evaluation_starts=0'],
                                         ['today', 'evaluation_starts=0'],
                                         ['before', 'defaults'], ['today', 'defaults']]
    for row in rows:
        assert row[2] == '1' and all(np.isfinite(float(cell)) and float(cell) > 0
                                     for cell in row[3:])
    assert rows[0][5] == '1.00'  # the old code's call is its own baseline
    # the same commit's quadratic fit gives the same field in both processes
    agreement = table.split('largest speed: ')[1]
    values = [float(part.split()[-1].rstrip('.')) for part in agreement.split(', ')]
    assert max(values) < 1e-9
