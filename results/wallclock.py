#!/usr/bin/env python3
"""Training wall-clock of results runs, from their CSV logs, over all the processes a run was resumed in.

A run's episodes.csv holds one row per training episode with `wall_s`. Runs logged before 6a291a3 restart
`wall_s` at 0 in every process (and keep the interrupted process's rows past the checkpoint): there `wall_s`
goes down where a process began. Later processes continue from the checkpoint's stored seconds, so a chain of
them reads as one series. Either way each series's last `wall_s` is its training seconds, and the run's are
their sum (an old-style interrupted process's steps past its checkpoint were paid for, so they count).
`wall_s` is wall-clock: time a process sat stopped (SIGSTOP while CI had the core) counts too.

Usage: .venv/bin/python results/wallclock.py RUN_DIR... [--to STEP]
  e.g. .venv/bin/python results/wallclock.py results/curves/data/Hopper-v5/td3-s0 --to 300000
"""
import argparse
import csv
import os


def processes(rows, to_step=None):
    """[(first_step, last_step, seconds)] for each series of a run (see above), in order; with `to_step`, up to
    the first row at or past it."""
    out, first, prev = [], None, None
    for r in rows:
        step, wall = float(r['step']), float(r['wall_s'])
        if prev is not None and wall < prev[1]:
            out.append((first, prev[0], prev[1]))
            first = None
        if first is None:
            first = step
        prev = (step, wall)
        if to_step is not None and step >= to_step:
            break
    if prev is not None:
        out.append((first, prev[0], prev[1]))
    return out


def seconds_to(rows, step):
    """Training seconds until the first row at or past `step` (None when the run never got there)."""
    if not any(float(r['step']) >= step for r in rows):
        return None
    return sum(s for _, _, s in processes(rows, step))


def read_rows(run):
    with open(os.path.join(run, 'episodes.csv'), newline='') as f:
        return [r for r in csv.DictReader(f) if r.get('step') and r.get('wall_s')]


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('runs', nargs='+')
    ap.add_argument('--to', type=float, help='also print the seconds to reach this env step')
    a = ap.parse_args()
    for run in a.runs:
        rows = read_rows(run)
        procs = processes(rows)
        total = sum(s for _, _, s in procs)
        print('%s: %d series, %.0f s = %.2f h' % (run, len(procs), total, total / 3600))
        for first, last, s in procs:
            print('  steps %9.0f .. %9.0f  %8.0f s' % (first, last, s))
        if a.to:
            s = seconds_to(rows, a.to)
            print('  to step %.0f: %s' % (a.to, 'not reached' if s is None else '%.0f s = %.2f h' % (s, s / 3600)))


if __name__ == '__main__':
    main()
