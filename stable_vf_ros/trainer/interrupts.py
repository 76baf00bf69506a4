"""Interrupts (SIGINT, SIGTERM) that end a training run without cutting a file operation in two.

The trainer executable installs :func:`handler` for both signals before it logs its first line
(:mod:`~stable_vf_ros.ros.trainer_node`). From then on:

* the first interrupt raises KeyboardInterrupt in the main thread and later ones are ignored,
  so that removing the staged outputs on the way out runs to its end;
* inside :func:`held` (making or removing a staging directory, the write probe, recovering a
  killed run's outputs) an interrupt waits until the block ends, then raises;
* after :func:`finish` (called once the output set is committed) interrupts are ignored: the
  model is written and the run ends with exit 0.

So an interrupt either ends the run with nothing written (exit 130) or comes after the commit.
Without the handler installed (a Python caller keeps its own), :func:`held` and :func:`finish`
change nothing. No rclpy here; imports only the standard library, so the trainer can install
the handler before numpy and scipy load.
"""

from __future__ import annotations

import contextlib
import threading
from collections.abc import Iterator
from types import FrameType


class _State:
    """What the handler does with the next interrupt (one process, one run)."""

    depth = 0  # nesting of held() blocks in the main thread
    pending = False  # an interrupt arrived inside held()
    ignoring = False  # after the first interrupt, or after finish()


def handler(signum: int, frame: FrameType | None) -> None:
    """Signal handler for SIGINT and SIGTERM (``signal.signal(signal.SIGINT, handler)``).

    Raises
    ------
    KeyboardInterrupt
        For the first interrupt outside :func:`held`, unless :func:`finish` was called.
    """
    if _State.ignoring:
        return
    if _State.depth:
        _State.pending = True
        return
    _State.ignoring = True
    raise KeyboardInterrupt


def _in_main_thread() -> bool:
    return threading.current_thread() is threading.main_thread()


@contextlib.contextmanager
def held() -> Iterator[None]:
    """Hold an interrupt until the block ends (blocks nest; main thread only).

    Raises
    ------
    KeyboardInterrupt
        When the outermost block ends after an interrupt arrived inside it (and
        :func:`finish` was not called meanwhile).
    """
    if not _in_main_thread():  # signal handlers run in the main thread only
        yield
        return
    _State.depth += 1
    try:
        yield
    finally:
        _State.depth -= 1
        if not _State.depth and _State.pending:
            _State.pending = False
            if not _State.ignoring:
                _State.ignoring = True
                raise KeyboardInterrupt


def finish() -> None:
    """Ignore interrupts from now on: the outputs are committed (the run ends with exit 0)."""
    if _in_main_thread():
        _State.ignoring = True


__all__ = ['finish', 'handler', 'held']
