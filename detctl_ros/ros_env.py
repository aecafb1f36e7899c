"""DDS isolation for scripts (benchmarks, demos): loopback-only discovery and a ROS_DOMAIN_ID of our own.

Same scheme as test/conftest.py: a domain in 1..101 is reserved by holding an fcntl lock on
/tmp/detctl_ros_domains/<id>.lock for the life of the process, so concurrent runs never cross-talk.
Call `isolate_dds()` before rclpy.init() and before starting child processes (they inherit os.environ).
"""
import fcntl
import os

LOCK_DIR = '/tmp/detctl_ros_domains'
_held = None


def reserve_domain() -> int:
    global _held
    os.makedirs(LOCK_DIR, exist_ok=True)
    start = os.getpid() % 100 + 1
    for k in range(101):
        dom = (start + k) % 101 + 1
        f = open(os.path.join(LOCK_DIR, f'{dom}.lock'), 'w')
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            f.close()
            continue
        _held = f  # keep the file (and the lock) open for the life of the process
        return dom
    raise RuntimeError(f'no free ROS_DOMAIN_ID in 1..101 (all locked under {LOCK_DIR})')


def isolate_dds(keep_domain: bool = False) -> int:
    """Set loopback-only discovery and reserve a free ROS_DOMAIN_ID (unless keep_domain and one is set)."""
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    os.environ.pop('ROS_STATIC_PEERS', None)
    if not (keep_domain and os.environ.get('ROS_DOMAIN_ID')):
        os.environ['ROS_DOMAIN_ID'] = str(reserve_domain())
    return int(os.environ['ROS_DOMAIN_ID'])


def stop_process_group(proc, timeout=5.0):
    """SIGINT a child started with start_new_session=True (its whole group), SIGKILL if it does not exit."""
    import signal
    import subprocess
    os.killpg(proc.pid, signal.SIGINT)
    try:
        proc.wait(timeout)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
