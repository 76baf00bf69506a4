"""The frame every executable runs in (rclpy started and stopped once), and the node loop.

While a node spins, SIGINT / SIGTERM only set a flag that the loop reads between waits: a
KeyboardInterrupt raised inside rclpy's C++ calls (taking a message at 500 Hz) comes out of
pybind11 as a RuntimeError, with a traceback instead of a clean stop (and, for the generator,
without its stop command). Before and after spinning, the handlers of
:mod:`~stable_vf_ros.ros.entry_points` raise KeyboardInterrupt.
"""

from __future__ import annotations

import contextlib
import signal
import sys
import threading
from collections.abc import Callable, Iterator, Sequence
from types import FrameType
from typing import TypeVar

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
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


SPIN_TIMEOUT_S = 0.1
"""Longest wait of one spin: with rclpy's signal handlers off, a signal is seen between waits."""

NodeT = TypeVar('NodeT', bound=Node)


def spin_until_interrupted(node_name: str, make_node: Callable[[], NodeT],
                           startup_error: type[Exception], args: Sequence[str] | None, *,
                           on_interrupt: Callable[[NodeT], None] | None = None,
                           failed: Callable[[NodeT], bool] | None = None) -> int:
    """Start rclpy, make the node, spin it until interrupted; return the exit code.

    Parameters
    ----------
    node_name : str
        Logger name for a start-up error.
    make_node : callable
        Makes the node (after ``rclpy.init``).
    startup_error : type
        The exception ``make_node`` raises for bad parameters: logged, exit code 1.
    args : sequence of str, optional
        Command line (default ``sys.argv``), including ``--ros-args ...``.
    on_interrupt : callable, optional
        Called with the node on Ctrl-C / SIGTERM while the context is still up (e.g. to send
        a stop command).
    failed : callable, optional
        True when the node ended on a fault (exit code 1).

    Returns
    -------
    int
        0 after a clean shutdown, 1 when rclpy or the node could not start or the node failed.
    """
    exit_code = 0
    stop = threading.Event()

    def request_stop(signum: int, frame: FrameType | None) -> None:
        stop.set()

    try:
        with ros_process(args):
            node: NodeT | None = None
            try:
                node = make_node()
                executor = SingleThreadedExecutor()
                executor.add_node(node)
                signal.signal(signal.SIGINT, request_stop)
                signal.signal(signal.SIGTERM, request_stop)
                while node.context.ok() and not stop.is_set():
                    executor.spin_once(timeout_sec=SPIN_TIMEOUT_S)
                if stop.is_set():
                    raise KeyboardInterrupt
            except startup_error as error:
                rclpy.logging.get_logger(node_name).error(str(error))
                exit_code = 1
            except (KeyboardInterrupt, ExternalShutdownException):
                if node is not None and on_interrupt is not None:
                    on_interrupt(node)
            except Exception:
                # Whatever broke the spin, the node's stop (a generator's stop command) first.
                if node is not None and on_interrupt is not None:
                    on_interrupt(node)
                raise
            finally:
                install_interrupt_handlers()
                if node is not None:
                    if failed is not None and failed(node):
                        exit_code = 1
                    node.destroy_node()
    except RosStartError as error:
        print(f'[{node_name}] cannot start: {error}', file=sys.stderr)
        exit_code = 1
    return exit_code


__all__ = ['SPIN_TIMEOUT_S', 'RosStartError', 'ros_process', 'spin_until_interrupted']
