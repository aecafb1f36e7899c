"""`detctl`: offline train / eval / plot (and more subcommands registered in COMMANDS)."""
import argparse
import json
import os
import sys
import time


def _add_train(sub):
    p = sub.add_parser('train', help='train an agent offline')
    from policies.registry import ALGOS
    p.add_argument('--algo', required=True, choices=sorted(ALGOS), metavar='ALGO', help=', '.join(ALGOS))
    p.add_argument('--env', help='Gymnasium env id, e.g. Hopper-v5 (taken from the checkpoint with --resume)')
    p.add_argument('--config', help='YAML file, or a packaged profile name (e.g. "seed")')
    p.add_argument('--set', action='append', default=[], metavar='KEY=VALUE', help='override a config value')
    p.add_argument('--resume', metavar='DIR', help='continue from a checkpoint directory')
    p.add_argument('--run-dir', help='output directory (default runs/<env>/<algo>-s<seed>-<time>)')
    p.add_argument('--seed', type=int)
    p.add_argument('--total-steps', type=int)
    p.add_argument('--no-progress', action='store_true')
    p.add_argument('--from-bag', nargs='+', metavar='BAG', help='ddpg/td3: fill replay from the transition '
                   'streams recorded in these MCAP bags (detctl record) and train offline, no env interaction')
    p.add_argument('--updates', type=int, help='with --from-bag: gradient updates (default: one per transition)')
    return p


def _train_from_bag(args):
    """detctl train --from-bag: replay filled from recorded transitions, `updates` updates, a normal checkpoint."""
    from detctl_ros import bag
    from policies.config import load_config
    from policies.online import train_offline
    if args.algo not in ('ddpg', 'td3'):
        raise SystemExit('detctl train --from-bag: only ddpg and td3 learn from transition streams')
    try:
        env, env_kwargs = (args.env, None) if args.env else bag.env_of(args.from_bag)
        if not env:
            raise SystemExit('detctl train --from-bag: no env_spec topic in %s; give --env' % args.from_bag)
        cfg = load_config(args.algo, env, args.config, args.set)
        if env_kwargs:
            cfg['env_kwargs'] = env_kwargs
        if args.seed is not None:
            cfg['seed'] = args.seed
        transitions = list(bag.read_transitions(args.from_bag, log=print))
        run_dir = args.run_dir or os.path.join('runs', env, '%s-bag-s%d-%s' % (
            args.algo, cfg['seed'], time.strftime('%Y%m%d-%H%M%S')))
        cfg.update(run_dir=run_dir, command=' '.join(sys.argv), from_bag=[os.path.abspath(b) for b in args.from_bag])
        final = train_offline(cfg, transitions, args.updates or len(transitions), run_dir)
    except (bag.BagError, ValueError) as e:
        raise SystemExit('detctl train --from-bag: error: %s' % e)
    print(final)
    return 0


def cmd_train(args):
    if args.from_bag:
        return _train_from_bag(args)
    from policies.checkpoint import load_manifest
    from policies.config import apply_sets, load_config, merge
    from policies.registry import algo_module
    if args.resume:
        manifest = load_manifest(args.resume)
        if manifest['algo'] != args.algo:
            raise SystemExit('--resume %s holds a %s checkpoint, not %s' % (args.resume, manifest['algo'], args.algo))
        env = manifest['env_id']
        # The checkpoint's own settings win; keys added to detctl since it was written take today's defaults.
        cfg = apply_sets(merge(load_config(args.algo, env), manifest['config']), args.set)
        if args.env and args.env != env:
            raise SystemExit('--resume %s was trained on %s, not %s' % (args.resume, env, args.env))
    else:
        if not args.env:
            raise SystemExit('detctl train: --env is required')
        env = args.env
        cfg = load_config(args.algo, env, args.config, args.set)
    if args.seed is not None:
        cfg['seed'] = args.seed
    if args.total_steps is not None:
        cfg['total_steps'] = args.total_steps
    run_dir = args.run_dir
    if not run_dir and args.resume:
        # runs/<x>/checkpoints/latest -> runs/<x>;  runs/<x>/final -> runs/<x>
        d = os.path.dirname(os.path.abspath(args.resume))
        run_dir = os.path.dirname(d) if os.path.basename(d) == 'checkpoints' else d
    if not run_dir:
        run_dir = os.path.join('runs', env, '%s-s%d-%s' % (args.algo, cfg['seed'], time.strftime('%Y%m%d-%H%M%S')))
    cfg = merge(cfg, {'run_dir': run_dir, 'resume': args.resume, 'command': ' '.join(sys.argv),
                      'progress': not args.no_progress})
    from policies import stop_signal
    with stop_signal.stop_at_episode_end_on_signals() as stopped_by:
        final = algo_module(args.algo).train(cfg)
    print(final)
    if stopped_by and os.path.basename(final) == 'latest':
        return 128 + stopped_by[0]   # stopped early, resumable: 128 + signal, as a shell reports it
    return 0


def _add_eval(sub):
    p = sub.add_parser('eval', help='evaluate a checkpoint with deterministic actions')
    p.add_argument('checkpoint', help='an actor checkpoint (a run\'s best / final, or a shipped actor folder)')
    p.add_argument('--episodes', type=int, default=10)
    p.add_argument('--seed', type=int, default=0, help='episode i is reset with seed + i')
    p.add_argument('--max-steps', type=int, help='end each episode after this many steps (default: the env\'s limit)')
    p.add_argument('--video', metavar='OUT.mp4',
                   help='write the episodes as a video (offscreen: MUJOCO_GL=osmesa unless set)')
    p.add_argument('--json', action='store_true', help='print one JSON line with the returns')
    p.add_argument('--epsilon', type=float, help="DQN family: epsilon-greedy with this epsilon instead of the "
                   "checkpoint's eval_epsilon (0.05 on Atari; 0 = greedy)")
    return p


def cmd_eval(args):
    import numpy as np
    from policies.checkpoint import load_manifest
    from policies.evaluate import evaluate, write_video
    from policies.registry import algo_module, epsilon_greedy
    import torch
    # One thread, like policy_node: torch's batch-1 matmul rounds differently with more threads, and a
    # chaotic env (Ant) then diverges, so eval would depend on the machine's core count.
    torch.set_num_threads(1)
    manifest = load_manifest(args.checkpoint)
    module = algo_module(manifest['algo'])
    if args.epsilon is None:
        policy = module.load_policy(args.checkpoint)
    elif not 0.0 <= args.epsilon <= 1.0:
        print('detctl eval: error: --epsilon must be in [0, 1], not %g' % args.epsilon, file=sys.stderr)
        return 2
    elif not epsilon_greedy(manifest['algo']):
        print('detctl eval: error: --epsilon is for the DQN family; %s acts deterministically'
              % manifest['algo'], file=sys.stderr)
        return 2
    else:
        policy = module.load_policy(args.checkpoint, epsilon=args.epsilon)
    if args.video:
        os.environ.setdefault('MUJOCO_GL', 'osmesa')
    env = module.make_eval_env(manifest, render_mode='rgb_array' if args.video else None)
    frames = [] if args.video else None
    lengths = []
    rets = evaluate(policy, env, args.episodes, seed=args.seed, max_steps=args.max_steps, frames=frames,
                    lengths=lengths)
    if args.video:
        fps = int(round(1.0 / env.unwrapped.dt)) if hasattr(env.unwrapped, 'dt') else 30
        write_video(frames, args.video, fps=min(fps, 60))
    env.close()
    mean, std = float(np.mean(rets)), float(np.std(rets))
    if args.json:
        print(json.dumps({'checkpoint': args.checkpoint, 'env_id': manifest['env_id'], 'seed': args.seed,
                          'returns': rets, 'lengths': lengths, 'mean': mean, 'std': std,
                          'epsilon': getattr(policy, 'epsilon', None),
                          'human_scores': manifest.get('human_scores')}))
    else:
        for i, (r, n) in enumerate(zip(rets, lengths)):
            print('episode %d (seed %d): return %.2f, %d steps' % (i, args.seed + i, r, n))
        print('%s on %s: %.2f +- %.2f over %d episodes' % (manifest['algo'], manifest['env_id'], mean, std, len(rets)))
        human = manifest.get('human_scores')  # Atari: the seed's own human score and the Nature paper's
        if human:
            print('human reference: seed report %.1f, Mnih et al. 2015 %.1f (random %.1f) -> agent/human(seed) %s'
                  % (human['seed_human'], human['nature_human'], human['random'],
                     '%.0f%%' % (100 * mean / human['seed_human']) if human['seed_human'] > 0 else 'n/a'))
    return 0


def _add_plot(sub):
    p = sub.add_parser('plot', help='learning curves (return and losses vs env steps) of one or more runs')
    p.add_argument('run_dirs', nargs='+')
    p.add_argument('--out', default='curves.png')
    p.add_argument('--smooth', type=int, default=10, help='moving-average window over episodes')
    p.add_argument('--title')
    return p


def cmd_plot(args):
    from policies.plot import plot_runs
    print(plot_runs(args.run_dirs, args.out, smooth=args.smooth, title=args.title))
    return 0


def _add_robustness(sub):
    from detctl_ros.robustness import add_parser
    return add_parser(sub)


def cmd_robustness(args):
    from detctl_ros.robustness import run
    return run(args)


# Every subcommand, in one place: name -> (add_parser, handler), or the module that exposes add_parser(sub)
# and run(args). A module that fails to import is an error naming it, not a subcommand that goes missing.
COMMANDS = {
    'train': (_add_train, cmd_train),
    'eval': (_add_eval, cmd_eval),
    'plot': (_add_plot, cmd_plot),
    'robustness': (_add_robustness, cmd_robustness),
    'export': 'policies.export',
    'compare': 'policies.compare',
    'record': 'detctl_ros.record',
    'ship': 'policies.ship',
    'config': 'policies.config',
}


class SubcommandError(RuntimeError):
    """A subcommand's module does not load or lacks add_parser / run."""


def subcommands(table=None):
    """The table with each module entry resolved to its (add_parser, run); raises SubcommandError naming the
    subcommand and module that failed."""
    import importlib
    resolved = {}
    for name, entry in (COMMANDS if table is None else table).items():
        if isinstance(entry, str):
            try:
                module = importlib.import_module(entry)
            except Exception as e:  # whatever a broken module raises (ImportError, SyntaxError, ...) is reported
                raise SubcommandError('subcommand %r: module %s failed to import: %s: %s'
                                      % (name, entry, type(e).__name__, e)) from e
            if not (callable(getattr(module, 'add_parser', None)) and callable(getattr(module, 'run', None))):
                raise SubcommandError('subcommand %r: module %s has no add_parser(sub) and run(args)' % (name, entry))
            entry = (module.add_parser, module.run)
        resolved[name] = entry
    return resolved


def main(argv=None):
    try:
        commands = subcommands()
    except SubcommandError as e:
        print('detctl: error: %s' % e, file=sys.stderr)
        return 2
    parser = argparse.ArgumentParser(prog='detctl', description='detctl_ros offline tools')
    sub = parser.add_subparsers(dest='command', required=True)
    for add, _ in commands.values():
        add(sub)
    args = parser.parse_args(argv)
    from policies.checkpoint import CheckpointError
    from policies.config import ConfigError
    from detctl_ros import package_uri
    if isinstance(getattr(args, 'checkpoint', None), str):  # eval/export/ship read package:// names too
        try:
            args.checkpoint = package_uri.resolve(args.checkpoint)
        except ValueError as e:
            print('detctl %s: error: %s' % (args.command, e), file=sys.stderr)
            return 2
    try:
        return commands[args.command][1](args)
    except (CheckpointError, ConfigError, KeyError, OSError) as e:
        # Bad input (a wrong path, a corrupt file) is the user's to fix: one line, not a traceback.
        print('detctl %s: error: %s' % (args.command, e), file=sys.stderr)
        return 2


if __name__ == '__main__':
    sys.exit(main())
