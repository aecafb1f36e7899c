"""Hosts simulated with network namespaces: DDS over a real (virtual) link, on this machine only.

    hosts = Hosts(('a', 'b', 'c'))     # three namespaces on one private /24, joined by a bridge device
    p = hosts.start('a', ['talker'])   # a process on host a (`ip netns exec`), DDS environment set
    hosts.link('a', up=False)          # pull host a's cable at the switch; traffic to/from it stops
    hosts.close()                      # kills what it started, removes every namespace (bounded in time)

Topology: a switch namespace holds a Linux bridge; each host namespace gets one veth pair, `eth0` on the
host side, a port of the bridge on the other. Addresses exist only on those eth0s (10.213.<domain>.0/24,
a private test range), every namespace has no default route and no route out, and the root namespace
gets nothing at all, so discovery cannot leave the namespaces. In them DDS is told:
- ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET: multicast SPDP discovery on the host's interfaces, which is why
  each host has a multicast route (224.0.0.0/4 dev eth0);
- FASTDDS_BUILTIN_TRANSPORTS=UDPv4: no shared-memory path around the link (/dev/shm is common to the
  namespaces). Fast DDS did not take one here anyway (hosts differ by address, and a pulled cable stops the
  data with its default transports too), but the harness should not depend on that heuristic;
- ROS_DOMAIN_ID: the one the test run reserved (detctl_ros/ros_env.py), also in the namespaces' names,
  so concurrent runs neither cross-talk nor collide.
`static_peers=True` replaces multicast discovery with ROS_STATIC_PEERS (every host's address) and
ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, the setting for networks without multicast: the hosts then get no
multicast route at all, so whatever is discovered was discovered through the peers list. (With
ROS_AUTOMATIC_DISCOVERY_RANGE=OFF the static peers are not contacted either: nothing is discovered.)

Teardown (close) runs from the fixture's finalizer and from atexit: SIGKILL of every process it started
(and any other left in its namespaces), then `ip netns delete`; every `ip` call has a timeout.
"""
import atexit
import os
import shutil
import signal
import subprocess
import time

from node_process import NodeProcess

IP_TIMEOUT = 10.0
SUBNET = '10.213.%d.%d'


def ip(*args, check=True, timeout=IP_TIMEOUT):
    r = subprocess.run(['ip', *args], capture_output=True, text=True, timeout=timeout)
    if check and r.returncode:
        raise RuntimeError('ip %s: %s' % (' '.join(args), (r.stderr or r.stdout).strip()))
    return r


def unavailable_reason():
    """Why namespaces cannot be made here (a pytest skip reason), or None."""
    if shutil.which('ip') is None:
        return 'iproute2 (`ip`) is not installed'
    if os.geteuid() != 0:
        return 'network namespaces need root (ip netns add); run as root or in a privileged container'
    probe = 'detctl-probe-%d' % os.getpid()
    try:
        r = ip('netns', 'add', probe, check=False)
        if r.returncode:
            return 'ip netns add failed: %s' % r.stderr.strip()
        r = ip('-n', probe, 'link', 'add', 'v0', 'type', 'veth', 'peer', 'name', 'v1', check=False)
        if r.returncode:
            return 'veth pairs cannot be made: %s' % r.stderr.strip()
    finally:
        ip('netns', 'delete', probe, check=False)
    return None


class Hosts:
    def __init__(self, names=('a', 'b', 'c'), domain=None, static_peers=False, label=''):
        """label: tells apart several harnesses of one test run (one domain)."""
        self.domain = int(domain if domain is not None else os.environ['ROS_DOMAIN_ID'])
        self.names = tuple(names)
        self.tag = 'detctl%d%s' % (self.domain, label)
        self.switch = self.tag + '-sw'
        self.ns = {h: '%s-%s' % (self.tag, h) for h in self.names}
        self.addr = {h: SUBNET % (self.domain, 10 + i) for i, h in enumerate(self.names)}
        self.static_peers = static_peers
        self.procs = []
        self.closed = False
        self._remove_stale()
        atexit.register(self.close)
        try:
            self._build()
        except BaseException:
            self.close()
            raise

    # ---------------------------------------------------------------- topology
    def _all_ns(self):
        return [self.switch, *self.ns.values()]

    def _remove_stale(self):
        """Namespaces of this domain left by a run that was killed (we hold the domain now: it is dead)."""
        listed = ip('netns', 'list', check=False).stdout.split()
        for name in self._all_ns():
            if name in listed:
                self._kill_inside(name)
                ip('netns', 'delete', name, check=False)

    def _build(self):
        ip('netns', 'add', self.switch)
        ip('-n', self.switch, 'link', 'add', 'br0', 'type', 'bridge')
        ip('-n', self.switch, 'link', 'set', 'br0', 'up')
        for h in self.names:
            ns = self.ns[h]
            ip('netns', 'add', ns)
            ip('-n', ns, 'link', 'set', 'lo', 'up')
            # created in place: the pair never exists in the root namespace
            ip('-n', ns, 'link', 'add', 'eth0', 'type', 'veth', 'peer', 'name', self.port(h), 'netns', self.switch)
            ip('-n', self.switch, 'link', 'set', self.port(h), 'master', 'br0')
            ip('-n', self.switch, 'link', 'set', self.port(h), 'up')
            ip('-n', ns, 'addr', 'add', self.addr[h] + '/24', 'dev', 'eth0')
            ip('-n', ns, 'link', 'set', 'eth0', 'up')
            if not self.static_peers:  # SPDP discovery is multicast; with static peers it is unicast only
                ip('-n', ns, 'route', 'add', '224.0.0.0/4', 'dev', 'eth0')

    def port(self, host):
        return 'port-' + host

    def routes(self, host):
        """The host's routing table (the test checks there is no default route)."""
        return ip('-n', self.ns[host], 'route', 'show', 'table', 'all').stdout

    def link(self, host, up):
        """Plug (up=True) or pull (up=False) host's cable at the switch."""
        ip('-n', self.switch, 'link', 'set', self.port(host), 'up' if up else 'down')

    # ---------------------------------------------------------------- processes
    def env_args(self):
        """`env` arguments that set the DDS environment of a process on one of the hosts."""
        args = ['FASTDDS_BUILTIN_TRANSPORTS=UDPv4', 'ROS_DOMAIN_ID=%d' % self.domain, 'PYTHONUNBUFFERED=1']
        if self.static_peers:
            return args + ['ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST',
                           'ROS_STATIC_PEERS=' + ';'.join(self.addr[h] for h in self.names)]
        return ['-u', 'ROS_STATIC_PEERS', *args, 'ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET']  # options first

    def prefix(self, host):
        """The command prefix that runs a program on `host` (exec all the way: the pid is the program's)."""
        return ['ip', 'netns', 'exec', self.ns[host], 'env', *self.env_args()]

    def start(self, host, cmd, log_dir='/tmp', name=None):
        p = NodeProcess(cmd, log_dir, name or '%s-%s' % (host, os.path.basename(cmd[0])), self.prefix(host))
        return self.track(p)

    def track(self, proc):
        """Have close() kill `proc` (one started with self.prefix by another helper)."""
        self.procs.append(proc)
        return proc

    def run(self, host, cmd, timeout=60):
        return subprocess.run([*self.prefix(host), *cmd], capture_output=True, text=True, timeout=timeout)

    def _kill_inside(self, ns):
        r = ip('netns', 'pids', ns, check=False)
        for pid in r.stdout.split():
            try:
                os.kill(int(pid), signal.SIGKILL)
            except (ProcessLookupError, ValueError):
                pass

    def close(self, grace=3.0):
        """Stop what was started (SIGINT, SIGKILL after `grace` s), remove every namespace. Idempotent."""
        if self.closed:
            return
        self.closed = True
        for p in self.procs:
            if p.alive():
                p.p.send_signal(signal.SIGINT)
        end = time.monotonic() + grace
        for p in self.procs:
            try:
                p.p.wait(max(0.0, end - time.monotonic()))
            except subprocess.TimeoutExpired:
                p.p.kill()
                p.p.wait(5)
            if not p.log.closed:
                p.log.close()
        for ns in self._all_ns():
            try:
                self._kill_inside(ns)
                ip('netns', 'delete', ns, check=False)
            except (OSError, subprocess.SubprocessError):
                pass  # keep removing the others; a leftover is removed by the next run of this domain
        atexit.unregister(self.close)

    def remaining(self):
        """Namespaces of this harness that still exist (empty after close)."""
        listed = ip('netns', 'list', check=False).stdout.split()
        return [n for n in self._all_ns() if n in listed]
