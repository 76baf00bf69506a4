"""Smoke run of ``test/benchmark_generator.py`` (tiny windows), so the benchmark cannot rot."""

from __future__ import annotations

import subprocess
import sys

import pytest
from conftest import REPO_ROOT, ros_env

BENCHMARKS = REPO_ROOT / 'test' / 'benchmarks'

pytestmark = pytest.mark.ros


def test_benchmark_smoke_run() -> None:
    """A tiny run of test/benchmark_generator.py, so the benchmark cannot rot."""
    result = subprocess.run(
        [sys.executable, str(BENCHMARKS / 'benchmark_generator.py'), '--smoke'],
        env=ros_env(), capture_output=True, text=True, timeout=180)
    assert result.returncode == 0, result.stderr[-2000:]
    lines = result.stdout.splitlines()
    for phase in ('bare', 'thread', 'executor', '100hz'):
        row = next(line for line in lines if line.startswith(phase))
        assert float(row.split()[1]) > 0.0 and float(row.split()[3]) > 0.0, row  # rates
    assert any(line.startswith('targets (thread):') for line in lines)
