"""Smoke run of ``test/benchmarks/benchmark_obstacles.py`` so it cannot rot."""

from __future__ import annotations

import re

import benchmark_obstacles


def test_benchmark_prints_the_table_for_2d_and_3d(capsys) -> None:
    assert benchmark_obstacles.main(['--quick']) == 0
    out = capsys.readouterr().out
    # Every generated set is reported, rejected ones with their rule.
    sets = re.findall(r'^  (\w+) set \d+: \d+ (static|moving) obstacles: (accepted|rejected)',
                      out, flags=re.MULTILINE)
    assert {name for name, _, _ in sets} == {'Sshape', 'example3d'}
    for name in ('Sshape', 'example3d'):
        summary = re.search(rf'^{name}: (\d+) sets generated, (\d+) accepted', out,
                            flags=re.MULTILINE)
        assert summary is not None, out
        assert int(summary.group(1)) == sum(1 for n, _, _ in sets if n == name)
        assert int(summary.group(2)) == 2
    rows = re.findall(r'^  \| with avoidance \| (\d+) \| (\d+) \| (\d+) ', out, flags=re.MULTILINE)
    assert len(rows) == 2 and all(row[:2] == ('0', '0') for row in rows), out
    assert all(int(row[2]) >= 5 for row in rows), out  # of 2 sets x 3 starts
    assert len(re.findall(r'^  \| stop at contact \|', out, flags=re.MULTILINE)) == 2
    assert re.search(r'per-tick cost .* 10: [\d.]+ us', out)
