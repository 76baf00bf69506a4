"""Smoke run of test/benchmarks/benchmark_trainer_start.py (2 runs), so the benchmark cannot rot."""

from __future__ import annotations

import re
import subprocess
import sys

from conftest import REPO_ROOT, ros_env


def test_benchmark_trainer_start_runs_and_reports_figures() -> None:
    result = subprocess.run(
        [sys.executable, str(REPO_ROOT / 'test' / 'benchmarks' / 'benchmark_trainer_start.py'),
         '--runs', '2'], cwd=REPO_ROOT, env=ros_env(), capture_output=True, text=True,
        timeout=240, check=False)
    assert result.returncode == 0, result.stdout + result.stderr
    figures = {event: [float(value) for value in values] for event, *values in re.findall(
        r'(first line|recording read): median +([\d.]+) ms, max +([\d.]+) ms, min +([\d.]+) ms',
        result.stdout)}
    assert set(figures) == {'first line', 'recording read'}, result.stdout
    assert figures['first line'][0] < figures['recording read'][0]  # the order of the events
    assert 'exit 130, nothing written' in result.stdout
