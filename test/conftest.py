"""Test-session DDS isolation: loopback-only discovery and a ROS_DOMAIN_ID no other run on this machine holds.

The domain is reserved with an fcntl lock on a file in /tmp for the whole session, so parallel test runs
(CI, developers, benchmarks) never cross-talk. Subprocesses started by tests inherit these variables.
"""
import fcntl
import os
import sys

import pytest

_LOCK_DIR = '/tmp/detctl_ros_domains'
_held = None


def _reserve_domain():
    global _held
    os.makedirs(_LOCK_DIR, exist_ok=True)
    # 1..101 keeps every participant's ports in the safe range with LOCALHOST discovery.
    start = os.getpid() % 100 + 1
    for k in range(101):
        dom = (start + k) % 101 + 1
        f = open(os.path.join(_LOCK_DIR, f'{dom}.lock'), 'w')
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            f.close()
            continue
        _held = f
        return dom
    raise RuntimeError('no free ROS_DOMAIN_ID in 1..101 (all locked under %s)' % _LOCK_DIR)


os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.pop('ROS_STATIC_PEERS', None)
os.environ['ROS_DOMAIN_ID'] = str(_reserve_domain())
os.environ.setdefault('AMENT_PREFIX_PATH', sys.prefix)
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
