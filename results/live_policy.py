"""The policy a TD7 run acts with, out of one of its resumable checkpoints, as a policy-only checkpoint that
`detctl eval`, `detctl robustness` and policy_node serve (policies.td7.save_live_policy). A run with policy
checkpoints serves its checkpoint policy; results/robust_snapshots.sh (LIVE=1) measures this one beside it.

  results/live_policy.py SRC DST     e.g. RUN/stopped-130000 RUN/live-130000; prints DST
"""
import argparse
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from policies import checkpoint as ckpt  # noqa: E402
from policies.td7 import save_live_policy  # noqa: E402


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument('src', help="a resumable TD7 checkpoint (checkpoints/latest, final, a stopped-* copy)")
    p.add_argument('dst', help='the folder to write (replaced if present)')
    args = p.parse_args(argv)
    try:
        print(save_live_policy(args.src, args.dst))
    except (ckpt.CheckpointError, OSError) as e:
        print('live_policy: %s' % e, file=sys.stderr)
        return 1
    return 0


if __name__ == '__main__':
    sys.exit(main())
