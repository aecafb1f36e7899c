"""A node executable run as a real subprocess by the topic-level tests, its output in a log file."""
import os
import signal
import subprocess
import sys
import time

BIN = os.path.dirname(sys.executable)


def ros_params(params):
    """{'a': 1, 'b': True, 'c': ['x', 2]} -> ['-p', 'a:=1', '-p', 'b:=true', '-p', "c:=['x',2]"]."""
    out = []
    for k, v in (params or {}).items():
        if isinstance(v, bool):
            v = 'true' if v else 'false'
        elif isinstance(v, (list, tuple)):
            v = '[' + ','.join("'%s'" % x if isinstance(x, str) else str(x) for x in v) + ']'
        out += ['-p', '%s:=%s' % (k, v)]
    return out


def wait_until(pred, timeout, procs=(), idle=lambda: time.sleep(0.2)):
    """True once pred() is; False after `timeout` s. Fails at once, with its log, if one of `procs` exited.
    `idle` runs between two looks (a sleep, or an executor turn of the caller's node)."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        for p in procs:
            if not p.alive():
                raise AssertionError('%s exited (%s):\n%s' % (p.name, p.p.returncode, p.text()[-3000:]))
        idle()
    return pred()


class NodeProcess:
    def __init__(self, cmd, log_dir='/tmp', name='node', prefix=()):
        """prefix: arguments run before `cmd` (test/netns.py's `ip netns exec <host> env ...`)."""
        self.name = name
        self.cmd = cmd = [*prefix, *cmd]
        self.log_path = os.path.join(str(log_dir), '%s-%d.log' % (name, time.monotonic_ns()))
        self.log = open(self.log_path, 'w')
        self.p = subprocess.Popen(cmd, stdout=self.log, stderr=subprocess.STDOUT, env=dict(os.environ))

    def text(self):
        if not self.log.closed:
            self.log.flush()
        with open(self.log_path) as f:
            return f.read()

    def alive(self):
        return self.p.poll() is None

    def stop(self, sig=signal.SIGINT, timeout=20):
        if self.p.poll() is None:
            self.p.send_signal(sig)
            try:
                self.p.wait(timeout)
            except subprocess.TimeoutExpired:
                self.p.kill()
                self.p.wait(5)
        if not self.log.closed:
            self.log.close()
        return self.p.returncode
