"""Smoke run of test/benchmark_reading.py at a tiny size, so the benchmark cannot rot."""

from __future__ import annotations

import re
import subprocess
import sys

from conftest import REPO_ROOT

BENCHMARKS = REPO_ROOT / 'test' / 'benchmarks'


def test_benchmark_reading_runs_and_reports_figures() -> None:
    result = subprocess.run(
        [sys.executable, str(BENCHMARKS / 'benchmark_reading.py'), '--messages', '3000',
         '--repeat', '1'],
        cwd=REPO_ROOT, capture_output=True, text=True, timeout=240, check=False)
    assert result.returncode == 0, result.stdout + result.stderr
    out = result.stdout
    fast = re.search(r'fast path \(read_pose_track\):\s+([\d,]+) msg/s  \((\d+) poses', out)
    baseline = re.search(r'rosbags AnyReader\+deserialize:\s+([\d,]+) msg/s  \((\d+) poses', out)
    assert fast and baseline, out
    # Both ways read every message of the 1 kHz topic.
    assert int(fast.group(2)) == int(baseline.group(2)) == 3000
    assert re.search(r'ratio fast / rosbags:\s+[\d.]+ x', out), out
    assert re.search(r'tracemalloc peak [\d.]+ MiB', out), out
    assert re.search(r'10 Hz topic from the same bag \(fast path\): 30 poses', out), out
