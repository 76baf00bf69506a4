"""One lint configuration for package and tests, run as part of the suite."""

from __future__ import annotations

import shutil
import subprocess
import sys

from conftest import REPO_ROOT


def _ruff() -> list[str]:
    executable = shutil.which('ruff')
    return [executable] if executable else [sys.executable, '-m', 'ruff']


def test_ruff_is_clean() -> None:
    result = subprocess.run(
        [*_ruff(), 'check', '--config', str(REPO_ROOT / '.ci' / 'ruff.toml'), '--no-cache',
         'stable_vf_ros', 'test', 'setup.py'],
        cwd=REPO_ROOT, capture_output=True, text=True, timeout=120, check=False)
    assert result.returncode == 0, result.stdout + result.stderr
