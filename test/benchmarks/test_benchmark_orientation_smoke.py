"""Smoke run of ``test/benchmarks/benchmark_orientation.py`` so it cannot rot."""

from __future__ import annotations

import benchmark_orientation


def test_benchmark_prints_learned_and_goal_law_figures(capsys) -> None:
    assert benchmark_orientation.main(['--gains', '2', '--starts', '10']) == 0
    out = capsys.readouterr().out
    rows = [line.split('|') for line in out.splitlines() if line.startswith('| #')]
    assert len(rows) == 3
    assert all(float(row[2]) < 5.0 < float(row[4]) for row in rows), out
    assert '| 10 | 10 | 0 |' in out
