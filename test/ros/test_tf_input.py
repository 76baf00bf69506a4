"""/tf and /tf_static into the TF buffer over loopback DDS: taken, latched, refused by name."""

from __future__ import annotations

import math
from typing import Any

import pytest

from stable_vf_ros.runtime.tf_buffer import TfBuffer

pytestmark = pytest.mark.ros

TIMEOUT = 20.0


def _transform(parent: str, child: str, stamp_ns: int, z: float,
               rotation: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 1.0)) -> Any:
    from geometry_msgs.msg import TransformStamped

    transform = TransformStamped()
    transform.header.stamp.sec, transform.header.stamp.nanosec = divmod(stamp_ns, 10**9)
    transform.header.frame_id, transform.child_frame_id = parent, child
    transform.transform.translation.z = z
    r = transform.transform.rotation
    r.x, r.y, r.z, r.w = rotation
    return transform


def test_listener_feeds_the_buffer_and_names_what_it_refuses(ros: Any) -> None:
    from tf2_msgs.msg import TFMessage

    from stable_vf_ros.ros.tf_input import TfListener
    from stable_vf_ros.ros.topics import TF_STATIC_TOPIC, TF_TOPIC, tf_qos, tf_static_qos

    publisher_node = ros.create_node('tf_input_publisher')
    stamp = 1_766_000_000 * 10**9 + 123
    # Latched before the listener exists: it still gets the fixed link.
    publisher_node.create_publisher(TFMessage, TF_STATIC_TOPIC, tf_static_qos()).publish(
        TFMessage(transforms=[_transform('world', 'base', stamp, 1.0)]))
    buffer = TfBuffer(history=1.0)
    refused: list[str] = []
    seen: list[bool] = []
    TfListener(ros.create_node('tf_input_listener'), buffer, refused.append,
               lambda message, static: seen.append(static))
    assert ros.spin_until(lambda: True in seen, TIMEOUT), '/tf_static not delivered'
    publisher = publisher_node.create_publisher(TFMessage, TF_TOPIC, tf_qos())
    assert ros.spin_until(lambda: publisher.get_subscription_count() > 0, TIMEOUT)
    half = math.sqrt(0.5)
    message = TFMessage(transforms=[
        _transform('base', 'ee', stamp, 0.5, (0.0, 0.0, half, half)),
        _transform('base', 'tool', stamp, 0.5, (0.0, 0.0, 0.0, 0.5)),  # not a unit quaternion
    ])

    def published_until(predicate: Any, message: Any) -> bool:
        # volatile: a message sent before the reader's side of discovery is done is lost
        if predicate():
            return True
        publisher.publish(message)
        return False

    assert ros.spin_until(lambda: published_until(lambda: False in seen, message), TIMEOUT)
    pose = buffer.lookup('world', 'ee', now_ns=stamp, timeout=0.1)
    assert pose.stamp_ns == stamp  # the exact stamp, ns
    assert pose.position.tolist() == [0.0, 0.0, 1.5]
    assert set(refused) == {"TF transform 'base'->'tool': rotation [0.0, 0.0, 0.0, 0.5] is not "
                            'a unit quaternion'}
    # Older than the link's one second of history: refused, named.
    old = TFMessage(transforms=[_transform('base', 'ee', stamp - 2 * 10**9, 0.5)])
    too_old = "TF transform 'base'->'ee': older than the link's history, not used"
    assert ros.spin_until(lambda: published_until(lambda: too_old in refused, old), TIMEOUT)
    assert buffer.transforms_held('base', 'ee') == 1
