#!/usr/bin/env python3
"""Run every side-by-side benchmark once, each printing ours, the peer and the ratio (`make bench`).

Each script is its own process and isolates DDS (loopback only, a free ROS_DOMAIN_ID). Pass --quick for
shorter runs. Numbers are only comparable within one invocation: these machines are noisy.
"""
import os
import subprocess
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
BENCHES = [
    ('bench_td3_hopper.py', ['--threads', '1', '2'], ['--threads', '1', '--steps', '1000', '--warmup', '200']),
    ('bench_dqn_pong.py', [], ['--steps', '2000']),
    ('bench_malloc_reuse.py', [], ['--updates', '50']),
    ('bench_a3c.py', ['--workers', '1', '2', '4'], ['--steps', '10000']),
    ('bench_control_loop.py', [], []),
    ('bench_actor_forward.py', [], ['--calls', '500']),
    ('bench_bridge_lockstep.py', [], []),
    ('bench_trainer_ingest.py', [], []),
]


def main():
    quick = '--quick' in sys.argv
    failed = []
    for script, args, quick_args in BENCHES:
        path = os.path.join(HERE, script)
        if not os.path.exists(path):
            print('== %s: missing, skipped' % script, flush=True)
            continue
        cmd = [sys.executable, path] + (quick_args if quick else args)
        print('\n== %s' % ' '.join(cmd[1:]), flush=True)
        if subprocess.run(cmd).returncode != 0:
            failed.append(script)
    if failed:
        print('\nFAILED: %s' % ', '.join(failed))
        return 1
    return 0


if __name__ == '__main__':
    sys.exit(main())
