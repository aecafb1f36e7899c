#!/usr/bin/env python3
"""Wall-clock from a run's start to its first training-time evaluation at or above a score, from its CSV logs.

The step is the first row of evals.csv whose mean reaches the score; the seconds are the run's training
seconds up to that step over all the processes it was resumed in (results/wallclock.py). Prints a markdown
table with one row per (run, score); "not reached" with the run's best evaluation where it never got there.

Usage: .venv/bin/python results/time_to_score.py RUN_DIR:SCORE[,SCORE...] ...
  e.g. .venv/bin/python results/time_to_score.py results/curves/data/HalfCheetah-v5/td3-s0:9000,12000
"""
import argparse
import csv
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from wallclock import read_rows, seconds_to  # noqa: E402  (a sibling script, not a package)


def first_reaching(run, score):
    """(step, mean) of the first evaluation with mean >= score, or None; and the best (step, mean) seen."""
    with open(os.path.join(run, 'evals.csv'), newline='') as f:
        rows = [(float(r['step']), float(r['mean'])) for r in csv.DictReader(f) if r.get('step')]
    if not rows:
        raise SystemExit('%s: evals.csv has no evaluations' % run)
    best = max(rows, key=lambda r: r[1])
    return next((r for r in rows if r[1] >= score), None), best


def parse_target(text):
    run, sep, scores = text.rpartition(':')
    if not sep or not run:
        raise argparse.ArgumentTypeError('expected RUN_DIR:SCORE[,SCORE...], got %r' % text)
    try:
        return run, [float(s) for s in scores.split(',')]
    except ValueError:
        raise argparse.ArgumentTypeError('scores must be numbers, got %r' % scores) from None


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('targets', nargs='+', type=parse_target, metavar='RUN_DIR:SCORE[,SCORE...]')
    a = ap.parse_args()
    print('| run | score | first evaluation at or above | env steps | wall-clock |')
    print('|---|---|---|---|---|')
    for run, scores in a.targets:
        name = os.path.join(os.path.basename(os.path.dirname(os.path.normpath(run))), os.path.basename(run))
        for score in scores:
            hit, best = first_reaching(run, score)
            if hit is None:
                print('| %s | %.0f | not reached (best %.0f at %.0fk) | - | - |'
                      % (name, score, best[1], best[0] / 1e3))
                continue
            s = seconds_to(read_rows(run), hit[0])
            wall = 'no episode log' if s is None else '%.2f h' % (s / 3600)
            print('| %s | %.0f | %.0f | %.0fk | %s |' % (name, score, hit[1], hit[0] / 1e3, wall))


if __name__ == '__main__':
    main()
