"""Algorithm names the CLI accepts -> (module, config folder, config overrides).

Modules are imported lazily so `detctl train --algo td3` never imports the Atari stack and vice versa.
"""
import importlib

ALGOS = {
    'ddpg': ('policies.ddpg', 'ddpg', {}),
    'td3': ('policies.ddpg', 'td3', {}),
    'dqn': ('policies.dqn', 'dqn', {'double': False, 'dueling': False}),
    'ddqn': ('policies.dqn', 'dqn', {'double': True, 'dueling': False}),
    'dueling': ('policies.dqn', 'dqn', {'double': False, 'dueling': True}),
    'dddqn': ('policies.dqn', 'dqn', {'double': True, 'dueling': True}),
    'a3c': ('policies.a3c', 'a3c', {}),
    'td7': ('policies.td7', 'td7', {}),
}


def epsilon_greedy(algo):
    """Whether `algo`'s evaluation policy takes an exploration epsilon (the DQN family)."""
    return ALGOS[algo][1] == 'dqn'


def algo_module(algo):
    """The module implementing `algo` (train / load_policy / make_eval_env)."""
    if algo not in ALGOS:
        raise KeyError('unknown algorithm %r; choose one of %s' % (algo, ', '.join(sorted(ALGOS))))
    return importlib.import_module(ALGOS[algo][0])
