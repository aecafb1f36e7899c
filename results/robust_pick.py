"""Rank candidate robust actors by their robustness matrices (results/robust_snapshots.sh writes them).

A candidate holds a row when its mean there is at least --pct % of its own nominal mean; it is shippable
when it holds every --hold row and its nominal mean is at least --min-nominal. Candidates are ranked by the
fraction of the requirements met at their worst point, min(nominal / min-nominal, row % / pct for each
held row) (>= 1: shippable), then by the nominal mean.

    .venv/bin/python results/robust_pick.py ~/detctl-runs/matrices/Hopper-v5-td3-drhist-s0-*.csv \
        --hold 'action delay 2' 'friction x1.3' 'mass x0.8' --min-nominal 3484
"""
import argparse
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from policies.robustness import read_csv  # noqa: E402


def score(rows, hold, pct, min_nominal):
    by_name = {r['perturbation']: r for r in rows}
    missing = [h for h in ['nominal'] + list(hold) if h not in by_name]
    if missing:
        raise SystemExit('no row %s in the matrix (rows: %s)' % (', '.join(missing), ', '.join(by_name)))
    nominal = by_name['nominal']['mean']
    held = [by_name[h]['pct_of_nominal'] for h in hold]
    worst = min([h / pct for h in held] + ([nominal / min_nominal] if min_nominal > 0 else []))
    return worst, nominal, held


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    p.add_argument('matrices', nargs='+', help='robustness CSVs, one per candidate (the file stem names it)')
    p.add_argument('--hold', nargs='+', required=True, help='perturbation rows the actor must hold')
    p.add_argument('--pct', type=float, default=80.0, help='%% of its nominal mean a held row needs')
    p.add_argument('--min-nominal', type=float, default=0.0, help='nominal mean it needs (> 0)')
    p.add_argument('--top', type=int, default=10)
    args = p.parse_args(argv)
    absent = [path for path in args.matrices if not os.path.isfile(path)]
    if absent:
        raise SystemExit('no such matrix: %s' % ', '.join(absent))
    ranked = sorted(((*score(read_csv(path), args.hold, args.pct, args.min_nominal),
                      os.path.splitext(os.path.basename(path))[0]) for path in args.matrices), reverse=True)
    print('| candidate | nominal | %s | worst / required | shippable |' % ' | '.join(args.hold))
    print('|---|---|%s---|---|' % ('---|' * len(args.hold)))
    for worst, nominal, held, name in ranked[:args.top]:
        print('| %s | %.0f | %s | %.2f | %s |' % (name, nominal, ' | '.join('%.0f %%' % h for h in held), worst,
                                                'yes' if worst >= 1.0 else 'no'))
    return 0 if ranked and ranked[0][0] >= 1.0 else 1


if __name__ == '__main__':
    sys.exit(main())
