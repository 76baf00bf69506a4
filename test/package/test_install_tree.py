"""colcon's install tree is what `ros2 run` and ament_index expect."""

from __future__ import annotations

import subprocess
import sys

from conftest import REPO_ROOT, install_prefix, ros_env

PACKAGE = 'stable_vf_ros'


def test_install_tree_has_executables_index_and_share() -> None:
    prefix = install_prefix() / PACKAGE
    for executable in ('trainer', 'generator', 'replay', 'make_example_bag', 'sim_arm',
                       'record_sim_demos'):
        path = prefix / 'lib' / PACKAGE / executable
        assert path.is_file(), f'{path} missing'
        assert path.stat().st_mode & 0o111, f'{path} is not executable'
    assert (prefix / 'share' / 'ament_index' / 'resource_index' / 'packages' / PACKAGE).is_file()
    assert (prefix / 'share' / PACKAGE / 'package.xml').is_file()
    for config in sorted((REPO_ROOT / 'config').iterdir()):
        installed = prefix / 'share' / PACKAGE / 'config' / config.name
        assert installed.is_file(), f'{config.name} not installed to {installed}'
        assert installed.read_bytes() == config.read_bytes(), f'{installed} is stale'


def test_ament_index_finds_the_share_directory() -> None:
    script = ('from ament_index_python.packages import get_package_share_directory; '
              f'print(get_package_share_directory({PACKAGE!r}))')
    result = subprocess.run([sys.executable, '-c', script], env=ros_env(), capture_output=True,
                            text=True, timeout=60, check=False)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == str(install_prefix() / PACKAGE / 'share' / PACKAGE)


def test_installed_package_imports_from_the_install_tree() -> None:
    script = ('import stable_vf_ros, sys; print(stable_vf_ros.__file__); '
              'print("rclpy" in sys.modules)')
    result = subprocess.run([sys.executable, '-c', script], env=ros_env(), capture_output=True,
                            text=True, timeout=60, check=False, cwd='/')
    assert result.returncode == 0, result.stderr
    module_file, rclpy_loaded = result.stdout.split()
    # the library layer must not drag rclpy in
    assert rclpy_loaded == 'False'
    assert module_file.endswith('stable_vf_ros/__init__.py')
