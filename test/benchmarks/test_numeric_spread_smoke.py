"""Smoke run of test/benchmarks/numeric_spread.py on one setting, so the script cannot rot."""

from __future__ import annotations

import re
import subprocess
import sys

from conftest import REPO_ROOT


def test_numeric_spread_runs_and_reports_every_quantity() -> None:
    result = subprocess.run(
        [sys.executable, str(REPO_ROOT / 'test' / 'benchmarks' / 'numeric_spread.py'),
         '--settings', 'native:1'],
        cwd=REPO_ROOT, capture_output=True, text=True, timeout=300, check=False)
    assert result.returncode == 0, result.stdout + result.stderr
    out = result.stdout
    assert 'spread over 1 settings' in out, out
    # one setting: no spread, every discrete outcome the same
    spreads = re.findall(r'^  array: .*: max relative spread (\S+)$', out, flags=re.MULTILINE)
    assert len(spreads) >= 5 and all(float(value) == 0.0 for value in spreads), out
    assert re.search(r'quadratic fit, certified: the same in every setting: true', out), out
    assert 'DIFFERS' not in out, out
