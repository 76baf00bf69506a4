"""Smoke test of benchmark_moving_goal.py: the table comes out, lag grows with the goal speed."""

from __future__ import annotations

import re

import benchmark_moving_goal
import pytest


def test_the_lag_table_is_printed_and_grows_with_the_goal_speed(
        capsys: pytest.CaptureFixture[str]) -> None:
    assert benchmark_moving_goal.main(['--move', '1.0', '--settle', '0.5']) == 0
    rows = re.findall(r'^\| [\d.]+ m/s \| (\d+) \| ([\d.]+) \| ([\d.]+) \| ([\d.]+) \| (\d+) \|$',
                      capsys.readouterr().out, flags=re.MULTILINE)
    assert [row[0] for row in rows] == ['10', '50', '100']
    lags = [float(row[1]) for row in rows]
    assert lags[0] < lags[1] < lags[2] and all(row[4] == '0' for row in rows)
