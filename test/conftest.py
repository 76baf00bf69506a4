"""Shared pytest configuration: loopback-only DDS, a ROS domain of our own, rclpy fixtures.

The environment is set at import time, before any test module can import rclpy, so that
every DDS participant of this process and of the subprocesses it starts loads the loopback
Fast DDS profile.
"""

from __future__ import annotations

import os
import pathlib
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from typing import Any

import pytest

REPO_ROOT = pathlib.Path(__file__).resolve().parent.parent
LOOPBACK_PROFILE = REPO_ROOT / 'config' / 'fastdds_loopback.xml'


def _pick_domain_id() -> int:
    """Return a ROS domain for this test process (explicit override, else derived from the pid)."""
    override = os.environ.get('STABLE_VF_TEST_DOMAIN_ID')
    if override:
        return int(override)
    # 0..232 are valid with the default port mapping; keep away from 0 (everyone's default).
    return 30 + os.getpid() % 190


TEST_DOMAIN_ID = _pick_domain_id()

# Fast DDS 2.14 (Jazzy) reads FASTRTPS_DEFAULT_PROFILES_FILE; 3.x reads FASTDDS_...: set both.
os.environ['FASTDDS_DEFAULT_PROFILES_FILE'] = str(LOOPBACK_PROFILE)
os.environ['FASTRTPS_DEFAULT_PROFILES_FILE'] = str(LOOPBACK_PROFILE)
os.environ['ROS_DOMAIN_ID'] = str(TEST_DOMAIN_ID)
os.environ.setdefault('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp')
os.environ.pop('ROS_LOCALHOST_ONLY', None)


def install_prefix() -> pathlib.Path:
    """Return the colcon install tree the tests run against (``STABLE_VF_INSTALL`` or ./install)."""
    return pathlib.Path(os.environ.get('STABLE_VF_INSTALL', REPO_ROOT / 'install')).resolve()


def installed_executable(name: str) -> pathlib.Path:
    """Return ``install/stable_vf_ros/lib/stable_vf_ros/<name>``: what ``ros2 run`` executes."""
    path = install_prefix() / 'stable_vf_ros' / 'lib' / 'stable_vf_ros' / name
    if not path.exists():
        pytest.fail(f'{path} does not exist: run `colcon build` first (see README)')
    return path


def _prepend(paths: list[str], existing: str) -> str:
    return os.pathsep.join(p for p in (*paths, existing) if p)


def ros_env(**extra: str) -> dict[str, str]:
    """Environment for a subprocess: this process's DDS settings plus the install tree.

    Every package of the install tree (stable_vf_ros, stable_vf_ros_interfaces and, in the
    venv, tf2_msgs) is on the ament, Python and library paths, as ``setup.bash`` would put it.
    """
    env = dict(os.environ)
    python = f'python{sys.version_info.major}.{sys.version_info.minor}'
    packages = sorted(share.parent for share in install_prefix().glob('*/share'))
    env['AMENT_PREFIX_PATH'] = _prepend([str(p) for p in packages],
                                        env.get('AMENT_PREFIX_PATH', ''))
    env['PYTHONPATH'] = _prepend([str(p / 'lib' / python / 'site-packages') for p in packages],
                                 env.get('PYTHONPATH', ''))
    env['LD_LIBRARY_PATH'] = _prepend([str(p / 'lib') for p in packages if (p / 'lib').is_dir()],
                                      env.get('LD_LIBRARY_PATH', ''))
    env['PYTHONUNBUFFERED'] = '1'
    env.update(extra)
    return env


def run_installed(name: str, *args: str, timeout: float = 120.0,
                  **popen_kwargs: Any) -> subprocess.CompletedProcess[str]:
    """Run an installed executable to completion, as ``ros2 run stable_vf_ros <name> ...`` would."""
    return subprocess.run(
        [str(installed_executable(name)), *args], env=ros_env(), capture_output=True, text=True,
        timeout=timeout, check=False, **popen_kwargs)


def wait_for(predicate: Callable[[], bool], timeout: float, *,
             spin: Callable[[], None] | None = None, poll: float = 0.01) -> bool:
    """Poll ``predicate`` (spinning ``spin`` in between) until it holds or ``timeout`` passes."""
    deadline = time.monotonic() + timeout
    while True:
        if predicate():
            return True
        if time.monotonic() > deadline:
            return False
        if spin is not None:
            spin()
        else:
            time.sleep(poll)


@pytest.fixture
def ros_context() -> Iterator[Any]:
    """A fresh rclpy context for one test, shut down afterwards."""
    import rclpy
    from rclpy.context import Context

    context = Context()
    rclpy.init(context=context)
    try:
        yield context
    finally:
        context.try_shutdown()


class RosHarness:
    """Nodes and an executor in one rclpy context; ``spin_until`` polls with a timeout."""

    def __init__(self, context: Any) -> None:
        from rclpy.executors import SingleThreadedExecutor

        self.context = context
        self.executor = SingleThreadedExecutor(context=context)
        self.nodes: list[Any] = []

    def add_node(self, node: Any) -> Any:
        self.nodes.append(node)
        self.executor.add_node(node)
        return node

    def create_node(self, name: str, **kwargs: Any) -> Any:
        from rclpy.node import Node

        return self.add_node(Node(name, context=self.context, **kwargs))

    def spin_once(self, timeout: float = 0.01) -> None:
        self.executor.spin_once(timeout_sec=timeout)

    def spin_until(self, predicate: Callable[[], bool], timeout: float) -> bool:
        return wait_for(predicate, timeout, spin=self.spin_once)

    def spin_for(self, duration: float) -> None:
        end = time.monotonic() + duration
        while time.monotonic() < end:
            self.spin_once()

    def close(self) -> None:
        for node in self.nodes:
            self.executor.remove_node(node)
            node.destroy_node()
        self.executor.shutdown()


@pytest.fixture
def ros(ros_context: Any) -> Iterator[RosHarness]:
    """A :class:`RosHarness` whose nodes are destroyed at teardown."""
    harness = RosHarness(ros_context)
    try:
        yield harness
    finally:
        harness.close()
