#!/usr/bin/env python3
"""Training wall-clock of results runs, from their CSV logs, over all the processes a run was resumed in.

A run's episodes.csv holds one row per training episode with `wall_s`. Runs logged before 6a291a3 restart
`wall_s` at 0 in every process; later ones continue from the checkpoint's stored seconds. Either way a new
process shows as `wall_s` going down, so a process's time is its last row's `wall_s` minus its first's (this
leaves out the seconds to each process's first episode end) and the run's time is the sum over processes (the
steps an interrupted process did past its checkpoint were paid for, so they count).

Usage: .venv/bin/python results/wallclock.py RUN_DIR... [--to STEP]
  e.g. .venv/bin/python results/wallclock.py results/curves/data/Hopper-v5/td3-s0 --to 300000
"""
import argparse
import csv
import os


def processes(rows):
    """[(first_step, last_step, seconds)] for each process of a run, in order."""
    out, start, prev = [], None, None
    for r in rows:
        step, wall = float(r['step']), float(r['wall_s'])
        if prev is not None and wall < prev[1]:
            out.append((start[0], prev[0], prev[1] - start[1]))
            start = None
        if start is None:
            start = (step, wall)
        prev = (step, wall)
    if prev is not None:
        out.append((start[0], prev[0], prev[1] - start[1]))
    return out


def seconds_to(rows, step):
    """Training seconds until the first row at or past `step` (None when the run never got there)."""
    kept = []
    for r in rows:
        kept.append(r)
        if float(r['step']) >= step:
            return sum(s for _, _, s in processes(kept))
    return None


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('runs', nargs='+')
    ap.add_argument('--to', type=float, help='also print the seconds to reach this env step')
    a = ap.parse_args()
    for run in a.runs:
        path = os.path.join(run, 'episodes.csv')
        with open(path, newline='') as f:
            rows = [r for r in csv.DictReader(f) if r.get('wall_s')]
        procs = processes(rows)
        total = sum(s for _, _, s in procs)
        print('%s: %d processes, %.0f s = %.2f h' % (run, len(procs), total, total / 3600))
        for first, last, s in procs:
            print('  steps %9.0f .. %9.0f  %8.0f s' % (first, last, s))
        if a.to:
            s = seconds_to(rows, a.to)
            print('  to step %.0f: %s' % (a.to, 'not reached' if s is None else '%.0f s = %.2f h' % (s, s / 3600)))


if __name__ == '__main__':
    main()
