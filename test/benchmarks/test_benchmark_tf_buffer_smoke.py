"""Smoke run of test/benchmarks/benchmark_tf_buffer.py at a tiny size, so it cannot rot."""

from __future__ import annotations

import re
import subprocess
import sys

from conftest import REPO_ROOT

BENCHMARKS = REPO_ROOT / 'test' / 'benchmarks'


def test_benchmark_tf_buffer_runs_and_reports_figures() -> None:
    result = subprocess.run(
        [sys.executable, str(BENCHMARKS / 'benchmark_tf_buffer.py'), '--calls', '200',
         '--times', '5000'],
        cwd=REPO_ROOT, capture_output=True, text=True, timeout=120, check=False)
    assert result.returncode == 0, result.stdout + result.stderr
    out = result.stdout
    for pattern in (r'add one /tf message \(7 transforms\):\s+[\d.]+ us .*ratio [\d.]+ x',
                    r'lookup at a common sample:\s+[\d.]+ us .*ratio [\d.]+ x',
                    r'lookup, 6 links blended:\s+[\d.]+ us',
                    r'recorded chain, 3 links x 5000 times: compose [\d.]+ ms .*ratio [\d.]+ x'):
        assert re.search(pattern, out), (pattern, out)
