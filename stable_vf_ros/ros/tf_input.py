"""``/tf`` and ``/tf_static`` into a :class:`~stable_vf_ros.runtime.tf_buffer.TfBuffer`.

The thin ROS side of the TF input: message fields to the buffer's arguments, and a listener
that subscribes both topics with tf2's QoS. The chain logic is the buffer's (no rclpy there).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from tf2_msgs.msg import TFMessage

from stable_vf_ros.ros.topics import TF_STATIC_TOPIC, TF_TOPIC, tf_qos, tf_static_qos
from stable_vf_ros.runtime.tf_buffer import InvalidTransformError, TfBuffer


def stamp_ns(stamp: Any) -> int:
    """Return a builtin_interfaces/Time as integer nanoseconds."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def add_tf_message(buffer: TfBuffer, message: TFMessage, *, static: bool) -> list[str]:
    """Add every transform of a TFMessage to ``buffer``.

    Parameters
    ----------
    buffer : TfBuffer
        Where the transforms go.
    message : tf2_msgs/TFMessage
        From ``/tf`` (``static=False``) or ``/tf_static`` (``static=True``).
    static : bool
        Which topic it came from.

    Returns
    -------
    list of str
        One line per transform not taken (invalid, or older than its link's history), naming
        the link: the caller logs them (nothing is dropped silently).
    """
    refused: list[str] = []
    for transform in message.transforms:
        t, q = transform.transform.translation, transform.transform.rotation
        parent, child = transform.header.frame_id, transform.child_frame_id
        try:
            taken = buffer.add(parent, child, stamp_ns(transform.header.stamp),
                               (t.x, t.y, t.z), (q.x, q.y, q.z, q.w), static=static)
        except InvalidTransformError as error:
            refused.append(str(error))
            continue
        if not taken:
            refused.append(f'TF transform {parent!r}->{child!r}: older than the link\'s '
                           'history, not used')
    return refused


class TfListener:
    """Subscribes ``/tf`` and ``/tf_static`` on ``node`` and feeds ``buffer``.

    Parameters
    ----------
    node : rclpy.node.Node
        Owns the two subscriptions.
    buffer : TfBuffer
        Fed with every transform.
    on_refused : callable
        ``on_refused(line)`` for each transform not taken (see :func:`add_tf_message`).
    on_message : callable, optional
        ``on_message(message, static)`` after each message has been added (e.g. to look the
        chain up when it may have moved).
    """

    def __init__(self, node: Any, buffer: TfBuffer, on_refused: Callable[[str], None],
                 on_message: Callable[[TFMessage, bool], None] | None = None) -> None:
        self.buffer = buffer
        self._on_refused = on_refused
        self._on_message = on_message
        self.subscriptions = (
            node.create_subscription(TFMessage, TF_TOPIC, self._dynamic, tf_qos()),
            node.create_subscription(TFMessage, TF_STATIC_TOPIC, self._static, tf_static_qos()),
        )

    def _take(self, message: TFMessage, static: bool) -> None:
        for line in add_tf_message(self.buffer, message, static=static):
            self._on_refused(line)
        if self._on_message is not None:
            self._on_message(message, static)

    def _dynamic(self, message: TFMessage) -> None:
        self._take(message, False)

    def _static(self, message: TFMessage) -> None:
        self._take(message, True)


__all__ = ['TfListener', 'add_tf_message', 'stamp_ns']
