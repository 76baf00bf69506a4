"""The main loop of a long-running node: start, spin until interrupted, shut down.

Shared by the nodes that run until Ctrl-C / SIGTERM (``sim_arm``; the generator has the same
loop plus its stop command). rclpy's own signal handlers are off. Until the node spins, the
interrupt handlers of :mod:`~stable_vf_ros.ros.entry_points` raise KeyboardInterrupt; while it
spins, a signal only sets a flag that the loop reads between waits: a KeyboardInterrupt raised
inside rclpy's C++ calls (taking a message at 500 Hz) comes out as a RuntimeError from pybind11
and a traceback instead of a clean stop.
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Callable, Sequence
from types import FrameType

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from rclpy.utilities import try_shutdown

from stable_vf_ros.ros.entry_points import install_interrupt_handlers

SPIN_TIMEOUT_S = 0.1
"""Longest wait of one spin: with rclpy's signal handlers off, Ctrl-C is seen between waits."""


def spin_until_interrupted(node_name: str, make_node: Callable[[], Node],
                           startup_error: type[Exception], args: Sequence[str] | None, *,
                           on_interrupt: Callable[[Node], None] | None = None) -> int:
    """Initialise rclpy, make the node, spin it until interrupted; return the exit code.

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

    Returns
    -------
    int
        0 after a clean shutdown, 1 when the node could not start.
    """
    install_interrupt_handlers()
    rclpy.init(args=None if args is None else list(args),
               signal_handler_options=SignalHandlerOptions.NO)
    node: Node | None = None
    exit_code = 0
    stop = threading.Event()

    def request_stop(signum: int, frame: FrameType | None) -> None:
        stop.set()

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
    finally:
        install_interrupt_handlers()
        if node is not None:
            node.destroy_node()
        try_shutdown()
    return exit_code


__all__ = ['SPIN_TIMEOUT_S', 'spin_until_interrupted']
