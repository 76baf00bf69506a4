"""DDS really runs, across processes, and only on loopback."""

from __future__ import annotations

import subprocess
import sys
import textwrap

import pytest
from conftest import LOOPBACK_PROFILE, ros_env, wait_for
from udp_sockets import bound_udp_addresses

PUBLISHER_SCRIPT = textwrap.dedent('''
    import sys, rclpy
    from rclpy.executors import ExternalShutdownException
    from geometry_msgs.msg import PoseStamped
    rclpy.init()
    node = rclpy.create_node('loopback_test_publisher')
    publisher = node.create_publisher(PoseStamped, 'loopback_pose', 10)
    count = 0
    def tick():
        global count
        msg = PoseStamped()
        msg.header.stamp = node.get_clock().now().to_msg()
        msg.header.frame_id = 'base_link'
        msg.pose.position.x = 0.25
        msg.pose.position.y = float(count)
        msg.pose.orientation.w = 1.0
        publisher.publish(msg)
        count += 1
    node.create_timer(0.02, tick)
    print('ready', flush=True)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
''')


def test_shipped_profile_keeps_to_loopback() -> None:
    profile = LOOPBACK_PROFILE.read_text()
    assert '<useBuiltinTransports>false</useBuiltinTransports>' in profile
    assert '<address>127.0.0.1</address>' in profile


@pytest.fixture
def publisher_process():
    process = subprocess.Popen(
        [sys.executable, '-c', PUBLISHER_SCRIPT], env=ros_env(), stdout=subprocess.PIPE,
        stderr=subprocess.PIPE, text=True)
    try:
        yield process
    finally:
        process.terminate()
        try:
            process.wait(timeout=10)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()


def test_pose_crosses_processes_over_loopback_only(ros, publisher_process) -> None:
    from geometry_msgs.msg import PoseStamped

    received: list[PoseStamped] = []
    node = ros.create_node('loopback_test_subscriber')
    node.create_subscription(PoseStamped, 'loopback_pose', received.append, 10)

    assert ros.spin_until(lambda: len(received) >= 3, timeout=20.0), (
        'no PoseStamped from the other process within 20 s')
    assert received[-1].header.frame_id == 'base_link'
    assert received[-1].pose.position.x == pytest.approx(0.25)
    assert received[-1].pose.position.y > received[0].pose.position.y

    for pid in ('self', publisher_process.pid):
        addresses = bound_udp_addresses(pid)
        assert addresses, f'process {pid} has no UDP socket although DDS is running'
        outside = [(a, p) for a, p in addresses if a != '127.0.0.1']
        assert not outside, f'process {pid} bound UDP beyond loopback: {outside}'


def test_socket_reader_sees_a_wildcard_bind() -> None:
    # The check above is only worth something if it can fail: a wildcard bind must show up.
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(('0.0.0.0', 0))
        port = sock.getsockname()[1]
        assert wait_for(lambda: ('0.0.0.0', port) in bound_udp_addresses(), timeout=2.0)
