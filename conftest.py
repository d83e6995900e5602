"""Test isolation shared by every test folder: each test session gets DDS domains of its own
and discovery limited to this host, so runs side by side never hear each other."""
import itertools
import os

import pytest

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
# Domains 1..100 are drawn per session from the process id; each request takes the next one.
_BASE = 1 + (os.getpid() * 7) % 90
_COUNTER = itertools.count()


def next_domain_id() -> int:
    return 1 + (_BASE + next(_COUNTER)) % 100


@pytest.fixture
def domain_id():
    return next_domain_id()


@pytest.fixture
def ros_context(domain_id):
    """An rclpy Context of its own on a fresh domain (ros2/rclpy test_executor.py style)."""
    rclpy = pytest.importorskip('rclpy')
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx, domain_id=domain_id)
    yield ctx
    rclpy.try_shutdown(context=ctx)
