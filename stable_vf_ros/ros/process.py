"""The frame every executable of the package runs in: rclpy started and stopped once."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator, Sequence

import rclpy
from rclpy.signals import SignalHandlerOptions
from rclpy.utilities import try_shutdown

from stable_vf_ros.ros.entry_points import install_interrupt_handlers


class RosStartError(RuntimeError):
    """rclpy could not start (e.g. a malformed ``--ros-args`` or params file)."""


@contextlib.contextmanager
def ros_process(args: Sequence[str] | None) -> Iterator[None]:
    """Start rclpy for this process and shut it down on the way out.

    Ctrl-C and SIGTERM raise KeyboardInterrupt in the main thread (rclpy's own handlers are
    off), so a node can still publish its stop command, and a training can remove its staged
    outputs, before rclpy's context goes away.

    Parameters
    ----------
    args : sequence of str or None
        The command line, ``--ros-args ...`` included (None: ``sys.argv``).

    Raises
    ------
    RosStartError
        If ``rclpy.init`` refuses the command line.
    """
    install_interrupt_handlers()  # again here for callers of main() (see entry_points)
    try:
        rclpy.init(args=None if args is None else list(args),
                   signal_handler_options=SignalHandlerOptions.NO)
    except Exception as error:
        raise RosStartError(str(error)) from error
    try:
        yield
    finally:
        try_shutdown()


__all__ = ['RosStartError', 'ros_process']
