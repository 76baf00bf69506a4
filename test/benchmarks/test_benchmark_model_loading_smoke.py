"""Smoke run of test/benchmarks/benchmark_model_loading.py at a tiny size, so it cannot rot."""

from __future__ import annotations

import re
import subprocess
import sys

from conftest import REPO_ROOT

BENCHMARKS = REPO_ROOT / 'test' / 'benchmarks'


def test_benchmark_model_loading_runs_and_reports_figures() -> None:
    result = subprocess.run(
        [sys.executable, str(BENCHMARKS / 'benchmark_model_loading.py'), '--hidden-neurons',
         '200', '--no-dense', '--padded-mib', '1'],
        cwd=REPO_ROOT, capture_output=True, text=True, timeout=240, check=False)
    assert result.returncode == 0, result.stdout + result.stderr
    out = result.stdout
    figures = r'\s+[\d.]+ s \(CPU\s+[\d.]+ s\)  peak\s+\d+ MiB \(after imports\s+\d+\)  '
    assert re.search(r'over limit: .*\n  this checkout:' + figures + r'refused \(\d+ bytes is '
                     'too large', out), out
    assert re.search(r'largest model: .*\n  this checkout:' + figures + 'loaded', out), out
    assert re.search(r'padded model 1 MiB: .*\n  this checkout:' + figures + 'loaded', out), out
