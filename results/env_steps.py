"""A checkpoint's env steps, read from its manifest.json, for the results scripts (train.sh, td7.sh, atari.sh,
snapshot.sh, robust_snapshots.sh).

  results/env_steps.py CHECKPOINT
      prints its env_steps; exits 1 (a line on stderr) when it has no readable manifest or no env_steps
  results/env_steps.py --newest-resumable CHECKPOINT [CHECKPOINT ...]
      prints the resumable one with the most env steps (the first of equals), or nothing when none is

Plain json rather than policies.checkpoint.load_manifest: that module imports torch, seconds per call in the
scripts' polling loops.
"""
import argparse
import json
import os
import sys


def env_steps(checkpoint, resumable_only=False):
    """env_steps of the checkpoint directory's manifest, or None where it is absent, unreadable or (with
    resumable_only) not resumable."""
    try:
        with open(os.path.join(checkpoint, 'manifest.json')) as f:
            manifest = json.load(f)
    except (OSError, ValueError):
        return None
    if not isinstance(manifest, dict) or (resumable_only and not manifest.get('resumable')):
        return None
    steps = manifest.get('env_steps')
    return int(steps) if isinstance(steps, (int, float)) and not isinstance(steps, bool) else None


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('checkpoints', nargs='+')
    ap.add_argument('--newest-resumable', action='store_true')
    args = ap.parse_args(argv)
    if args.newest_resumable:
        found = [(s, c) for c in args.checkpoints if (s := env_steps(c, resumable_only=True)) is not None]
        if found:
            print(max(found, key=lambda sc: sc[0])[1])
        return 0
    if len(args.checkpoints) != 1:
        ap.error('one CHECKPOINT (or --newest-resumable with several)')
    steps = env_steps(args.checkpoints[0])
    if steps is None:
        print('%s: no manifest.json with env_steps' % args.checkpoints[0], file=sys.stderr)
        return 1
    print(steps)
    return 0


if __name__ == '__main__':
    sys.exit(main())
