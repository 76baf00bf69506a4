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


def test_mypy_is_clean(tmp_path) -> None:
    """Strict type check of the package (``.ci/mypy.ini``); zero errors."""
    result = subprocess.run(
        [sys.executable, '-m', 'mypy', '--config-file', str(REPO_ROOT / '.ci' / 'mypy.ini'),
         '--cache-dir', str(tmp_path / 'mypy_cache')],
        cwd=REPO_ROOT, capture_output=True, text=True, timeout=600, check=False)
    assert result.returncode == 0, result.stdout + result.stderr
    assert 'Success: no issues found' in result.stdout
