"""trainer_node's parameters: the one table the node declares, reads and documents (detctl_ros.params).

All are read-only: the node reads them once, at start."""
from detctl_ros.params import Param, ParamTable

NON_NEGATIVE = (0, None)
RO = dict(read_only=True)

TRAINER_NODE_PARAMS = ParamTable('trainer_node', [
    Param('env', '', 'Gymnasium env id the bridges simulate (networks, manifest)', **RO),
    Param('env_kwargs', '{}', 'JSON object of gym.make keyword arguments', **RO),
    Param('algo', 'td3', "'td3' or 'ddpg' (every trick flag via `set`)", choices=('td3', 'ddpg'), **RO),
    Param('config', '', 'YAML file or packaged profile name (as detctl train --config)', **RO),
    Param('set', [''], "config overrides, e.g. ['hidden=[64,64]', 'batch_size=128']", **RO),
    Param('seed', 0, 'seed of the networks and replay sampling', **RO),
    Param('sources', [''], "bridge namespaces, e.g. ['/env0', '/env1']", **RO),
    Param('run_dir', '', 'output folder (default runs/<env>/trainer-<algo>-s<seed>)', **RO),
    Param('utd', -1.0, 'updates per received transition (<0: gradient_steps/train_every)', **RO),
    Param('learning_starts', -1, 'transitions before the first update (<0: config)', **RO),
    Param('checkpoint_every', 1000, 'updates between announced actor checkpoints', **RO),
    Param('keep_checkpoints', 5, 'actor checkpoints kept on disk (0 = all)', range=NON_NEGATIVE, **RO),
    Param('persist_period', 30.0, 's between learner-state persists (0 = only on exit)', range=NON_NEGATIVE, **RO),
    Param('bags', [''], 'MCAP bags (detctl record) whose transitions fill replay first (fresh start only; sources '
          'named bag:<namespace>)', **RO),
    Param('resume', True, 'resume from run_dir/learner when it exists', **RO),
    Param('max_updates', 0, 'stop after this many updates: final checkpoint, exit (0=never)', range=NON_NEGATIVE,
          **RO),
    Param('max_update_lag', 0, 'simulated sources: pause the bridges (their pause service) while more updates than '
          'this are owed (transitions received but still queued count as inserted), resume at half, so the '
          'update-to-data ratio holds on a busy CPU (0 = never pause: live robots)', range=NON_NEGATIVE, **RO),
    Param('queue_depth', 10000, 'keep-last depth of the transitions subscriptions', range=(1, None), **RO),
    Param('diagnostics_period', 1.0, 's between /diagnostics messages', **RO),
    Param('log_throttle', 1.0, 's between repeated log lines of one rejection reason', range=NON_NEGATIVE, **RO),
])
