"""Console scripts: interrupt handlers first, then the heavy imports (rclpy, numpy, scipy).

A shell without job control starts background jobs with SIGINT ignored, and Python then installs
no handler of its own: a Ctrl-C (or ``kill -INT``) that arrives while the nodes import rclpy and
the learner would be dropped, and the run would go on. These entry points install the handlers
before importing anything heavy (the package's top level is lazy), so that the window in which a
signal can be lost is the interpreter's own start-up.
"""

from __future__ import annotations

import signal
import sys


def install_interrupt_handlers() -> None:
    """Make SIGINT and SIGTERM raise KeyboardInterrupt, even when inherited as ignored."""
    signal.signal(signal.SIGINT, signal.default_int_handler)
    signal.signal(signal.SIGTERM, signal.default_int_handler)


def _interrupted_while_starting(name: str) -> int:
    print(f'[{name}] interrupted while starting', file=sys.stderr)
    return 130


def trainer() -> int:
    """``ros2 run stable_vf_ros trainer``."""
    install_interrupt_handlers()
    try:
        from stable_vf_ros.ros.trainer_node import main
    except KeyboardInterrupt:
        return _interrupted_while_starting('stable_vf_trainer')
    return main()


def generator() -> int:
    """``ros2 run stable_vf_ros generator``."""
    install_interrupt_handlers()
    try:
        from stable_vf_ros.ros.generator_node import main
    except KeyboardInterrupt:
        return _interrupted_while_starting('stable_vf_generator')
    return main()


def sim_arm() -> int:
    """``ros2 run stable_vf_ros sim_arm``."""
    install_interrupt_handlers()
    try:
        from stable_vf_ros.ros.sim_arm_node import main
    except KeyboardInterrupt:
        return _interrupted_while_starting('stable_vf_sim_arm')
    return main()


def replay() -> int:
    """``ros2 run stable_vf_ros replay``."""
    install_interrupt_handlers()
    try:
        from stable_vf_ros.ros.replay import main
    except KeyboardInterrupt:
        return _interrupted_while_starting('replay')
    return main()


__all__ = ['generator', 'install_interrupt_handlers', 'replay', 'sim_arm', 'trainer']
