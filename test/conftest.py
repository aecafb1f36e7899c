"""Test-session DDS isolation: loopback-only discovery and a ROS_DOMAIN_ID no other run on this machine holds.

The domain is reserved with an fcntl lock on a file in /tmp for the whole session, so parallel test runs
(CI, developers, benchmarks) never cross-talk. Subprocesses started by tests inherit these variables.
"""
import ctypes.util
import os
import sys

import pytest

from detctl_ros.ros_env import isolate_dds

isolate_dds()  # LOCALHOST discovery + a domain reserved (fcntl lock) for this whole session
# The venv's ament index first (package://detctl_ros/... resolves to this checkout's install), then whatever a
# sourced ROS install put there (AMENT_PREFIX_PATH=/opt/ros/jazzy).
_prefixes = [p for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p and p != sys.prefix]
os.environ['AMENT_PREFIX_PATH'] = os.pathsep.join([sys.prefix] + _prefixes)
# Offscreen rendering (video tests) through OSMesa, but only where libosmesa6 is present: with MUJOCO_GL=osmesa
# and no library, `import mujoco` itself fails.
if ctypes.util.find_library('OSMesa'):
    os.environ.setdefault('MUJOCO_GL', 'osmesa')
os.environ.setdefault('PYTHONUNBUFFERED', '1')


def pytest_configure(config):
    config.addinivalue_line('markers', 'slow: long-running (real training) test')


def pytest_report_header(config):
    return 'ROS_DOMAIN_ID=%s ROS_AUTOMATIC_DISCOVERY_RANGE=%s' % (
        os.environ['ROS_DOMAIN_ID'], os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'])


@pytest.fixture(scope='session')
def ros_env():
    """Environment for subprocesses that must join this test session's DDS domain."""
    return dict(os.environ)
