"""Smoke run of ``test/benchmarks/benchmark_joint_space.py`` so it cannot rot."""

from __future__ import annotations

import benchmark_joint_space


def test_benchmark_prints_a_row_per_storage(capsys) -> None:
    assert benchmark_joint_space.main(['--storages', 'mcap', 'ros1', '--repeats', '1',
                                       '--no-certify']) == 0
    rows = [line.split('|') for line in capsys.readouterr().out.splitlines()
            if line.startswith(('| mcap', '| ros1'))]
    assert [row[1].strip() for row in rows] == ['mcap', 'ros1']
    assert all(row[2].strip() == '7' and int(row[3]) > 500 for row in rows)
