"""The online learning loop over topics, all real processes: sim_bridge (lockstep) -> transitions ->
trainer_node -> announced actor checkpoints -> policy_node (explore) -> effort commands -> sim_bridge.

The final actor is evaluated deterministically in a local env afterwards (the same eval as `detctl eval`).
"""
import os
import re

import numpy as np

from trainer_harness import SMALL, Probe, bridge, explorer, trainer, trainer_status, wait_file

UPDATES = int(os.environ.get('DETCTL_TEST_UPDATES', 10000))


def evaluate(path, episodes=5):
    from policies.actor import load_actor
    from policies.envs import make_env
    from policies.evaluate import evaluate as run
    env = make_env('InvertedPendulum-v5')
    try:
        return float(np.mean(run(load_actor(path), env, episodes, seed=100)))
    finally:
        env.close()


def test_bridge_explorer_trainer_loop_learns_inverted_pendulum(tmp_path):
    run = str(tmp_path / 'run')
    probe = Probe()
    procs = []
    try:
        t = trainer(tmp_path, run, algo=os.environ.get('DETCTL_TEST_ALGO', 'td3'), sets=SMALL, checkpoint_every=250,
                    keep_checkpoints=0,
                    max_updates=UPDATES, persist_period=0.0, seed=0,
                    max_update_lag=100)
        procs.append(t)
        latest = os.path.join(run, 'checkpoints', 'latest')
        assert wait_file(os.path.join(latest, 'manifest.json'), 90, t), 'trainer wrote no initial actor'
        procs += [bridge(tmp_path, seed=0, wait_for_consumers=1),
                  explorer(tmp_path, latest, seed=0, sigma=0.5, sigma_end=0.1, anneal=8000)]
        seen = {}

        def progress():
            d = probe.fresh(trainer_status())
            if d:
                seen.update(d)
                seen['source'] = dict(probe.diag.get(trainer_status(''), {}))
            return not t.alive()
        assert probe.spin_until(progress, 300, procs[1:]), 'trainer did not reach %d updates in time' % UPDATES
        assert t.p.returncode == 0, t.text()[-3000:]

        # learning ran while ingesting, and the trainer reported it on /diagnostics
        assert int(seen['updates']) > 0 and int(seen['replay_size']) > 1000, seen
        assert seen['recent_return_mean'] != 'nan', seen
        assert 'critic_loss' in seen and seen['source']['missing'] == '0', seen
        # the trainer held the lockstep bridge while it was behind, so the update-to-data ratio held near 1: the
        # lag is max_update_lag (100) plus what the bridge steps while a pause request is on its way, for which
        # the bound allows 1500 on a loaded machine; unpaced, the bridge outruns the learner (replay ~80000)
        print('replay %s, updates %s, pauses %s' % (seen['replay_size'], seen['updates'], seen['pauses']))
        assert int(seen['pauses']) > 0 and int(seen['replay_size']) <= UPDATES + 1000 + 1500, seen
        # the explorer followed the announcements: it hot-reloaded several of the trainer's checkpoints
        reloads = re.findall(r'hot reload: \S+ -> (actor-\d+|final)', procs[2].text())
        assert len(reloads) >= 3, (reloads, procs[2].text()[-3000:])

        ckpt = lambda name: os.path.join(run, 'checkpoints', name)
        before, after = evaluate(ckpt('actor-00000000')), evaluate(ckpt('final'))
        # The loop clearly improves the task: the final actor, evaluated deterministically, holds the pole many
        # times longer than the untrained one (which falls within ~7 steps, as random actions do). Whether an
        # announced actor also reaches 1000 (solved) varies from run to run with scheduling on a loaded
        # machine (TD3 on this task oscillates between solved and not), so it is reported, not required.
        solved = None
        for u in range(UPDATES, UPDATES // 2 - 1, -500):
            if evaluate(ckpt('actor-%08d' % u), episodes=2) >= 900:
                solved = u
                break
        print('deterministic return: initial actor %.1f, final actor (%d updates) %.1f, solved at %s updates'
              % (before, UPDATES, after, solved))
        assert after >= 60 and after >= 8 * before, (before, after, solved)
    finally:
        for p in reversed(procs):
            p.stop()
        probe.close()
