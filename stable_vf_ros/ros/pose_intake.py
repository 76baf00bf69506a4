"""Opt-in ``thread`` timer mode: the command loop takes the poses itself, before each tick.

At 1 kHz an executor round trip per pose costs more than the tick. In this mode the pose
subscription is kept out of the executor and its queue is drained by the loop thread with
rclpy's subscription handle (``handle.take_message``). That handle is not public rclpy API: a
start-up self-check (:func:`take_supported`) tries it once and the node falls back to the
``executor`` mode, with a warning, when it does not work on this rclpy.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from typing import Any

from rclpy.callback_groups import CallbackGroup
from rclpy.subscription import Subscription


class LoopOwnedCallbackGroup(CallbackGroup):
    """Entities the executor must leave alone: the loop thread takes their messages itself."""

    def can_execute(self, entity: Any) -> bool:
        """Never: keeps the entity out of the executor's wait set."""
        return False

    def beginning_execution(self, entity: Any) -> bool:
        """Never."""
        return False

    def ending_execution(self, entity: Any) -> None:
        """Nothing to release."""


def take_supported(subscription: Subscription) -> str:
    """Return '' when :func:`take_all` works on this rclpy, else why it does not."""
    try:
        handle = subscription.handle
        with handle:
            handle.take_message(subscription.msg_type, False)
    except Exception as error:  # any failure means: use the public executor path
        return f'{type(error).__name__}: {error}'
    return ''


def take_all(subscription: Subscription,
             monotonic: Callable[[], float] = time.monotonic) -> Iterator[tuple[Any, float | None]]:
    """Yield every queued message with its receive time in the ``monotonic`` clock (or None).

    Parameters
    ----------
    subscription : rclpy.subscription.Subscription
        A subscription in a :class:`LoopOwnedCallbackGroup`.
    monotonic : callable
        The clock the receive time is converted to.

    Yields
    ------
    (message, received_at)
        In arrival order.
    """
    handle = subscription.handle
    with handle:
        while True:
            taken = handle.take_message(subscription.msg_type, False)
            if taken is None:
                return
            message, info = taken
            received = info.get('received_timestamp') if isinstance(info, dict) else None
            # DDS stamps the receive time in the system clock: convert it to ours.
            received_at = (monotonic() - (time.time_ns() - int(received)) * 1e-9
                           if received else None)
            yield message, received_at


__all__ = ['LoopOwnedCallbackGroup', 'take_all', 'take_supported']
