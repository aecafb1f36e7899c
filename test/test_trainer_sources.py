"""One trainer fed by two bridges in two namespaces (real processes over DDS): nothing lost, every
transition accounted per source; then kill -9 the trainer mid-run and restart it with the same parameters:
replay and update count continue from the last persist and learning goes on."""
import json
import os
import re
import signal

from trainer_harness import (SMALL, Probe, bridge, bridge_status, explorer, trainer, trainer_status,
                             wait_file)

NS = ('/env0', '/env1')


def test_two_bridges_one_trainer_then_kill9_and_resume(tmp_path):
    run = str(tmp_path / 'run')
    probe = Probe()
    sets = [s for s in SMALL if not s.startswith('learning_starts')] + ['learning_starts=300']
    params = dict(sources=list(NS), algo='td3', sets=sets, checkpoint_every=200, persist_period=2.0, seed=3)
    t = trainer(tmp_path, run, **params)
    procs = [t]
    latest = os.path.join(run, 'checkpoints', 'latest')
    tr = lambda key, src=None: probe.value(trainer_status(src), key, int, -1)
    try:
        assert wait_file(os.path.join(latest, 'manifest.json'), 90, t)
        # each bridge starts once the trainer can receive from it (wait_for_consumers): its stream from index 0
        bridges = [bridge(tmp_path, ns=ns, seed=i, wait_for_consumers=1) for i, ns in enumerate(NS)]
        explorers = [explorer(tmp_path, latest, ns=ns, seed=i) for i, ns in enumerate(NS)]
        procs += bridges + explorers
        assert probe.spin_until(lambda: tr('updates') >= 300 and tr('persists') >= 1 and all(
            tr('received', ns) > 500 for ns in NS), 180, procs), probe.dump()

        # Stop acting: the lockstep bridges stop stepping; then count. received == published for both.
        for e in explorers:
            e.stop()
            procs.remove(e)
        probe.spin_for(2.0)
        for ns in NS:
            published = probe.value(bridge_status(ns), 'index', int)  # the bridge's own transition count
            assert published and published > 500
            assert probe.spin_until(lambda: tr('received', ns) == published, 5), \
                '%s published %s %s' % (ns, published, probe.dump())
            assert tr('published', ns) == published and tr('missing', ns) == 0 and tr('gaps', ns) == 0
        assert tr('replay_size') == sum(tr('received', ns) for ns in NS)

        # Act again on /env0 only, let a persist happen, then SIGKILL the trainer with data still flowing.
        procs.append(explorer(tmp_path, latest, ns=NS[0], seed=7))
        received0 = tr('received', NS[0])
        assert probe.spin_until(lambda: tr('received', NS[0]) > received0 + 200, 60, procs), probe.dump()
        persists = tr('persists')
        assert probe.spin_until(lambda: tr('persists') >= persists + 2, 60, procs), probe.dump()
        probe.spin_for(0.5)
        t.p.send_signal(signal.SIGKILL)
        t.p.wait(10)
        procs.remove(t)
        probe.diag.clear()  # only the restarted trainer's numbers from here on
        state_dir = os.path.join(run, 'learner')
        with open(os.path.join(state_dir, 'manifest.json')) as f:
            saved_updates = json.load(f)['updates']
        with open(os.path.join(state_dir, 'online_state.json')) as f:
            saved = json.load(f)
        assert saved_updates >= 300 and saved['inserted'] > 1000

        t2 = trainer(tmp_path, run, **params)
        procs.append(t2)
        assert probe.spin_until(lambda: 'resumed from' in t2.text(), 90, [t2]), t2.text()[-3000:]
        m = re.search(r'resumed from \S+: (\d+) transitions in replay, (\d+) updates, (\d+) received', t2.text())
        assert m and [int(x) for x in m.groups()] == [saved['inserted'], saved_updates, saved['inserted']], m
        # learning and ingest continue past the persisted counts
        assert probe.spin_until(lambda: probe.fresh(trainer_status()) is not None and tr('updates') > saved_updates
                                + 100 and tr('replay_size') > saved['inserted'] + 100, 90, procs), probe.dump()

        # What the kill lost is reported, not hidden: on /env0 received + missing == published exactly,
        # and missing is at most what was published between the last persist and the restart.
        procs[-2].stop()
        procs.pop(-2)
        probe.spin_for(2.0)
        pub0 = probe.value(bridge_status(NS[0]), 'index', int)
        assert probe.spin_until(lambda: tr('published', NS[0]) == pub0, 10), 'published %s %s' % (pub0, probe.dump())
        assert tr('received', NS[0]) + tr('missing', NS[0]) == pub0
        assert 0 < tr('missing', NS[0]) < pub0 - saved['sources'][NS[0]]['received']
        assert tr('missing', NS[1]) == 0  # the idle source lost nothing

        # Restart the /env1 bridge (a new process, so a new session id; its index starts again): the trainer
        # counts a restart, takes the new session's transitions from whatever index reaches it first (none
        # refused as duplicates of the old session's indices) and adds them to what /env1 published.
        old_published, old_received = tr('published', NS[1]), tr('received', NS[1])
        assert bridges[1].stop(signal.SIGTERM) == 0
        procs.remove(bridges[1])
        procs += [bridge(tmp_path, ns=NS[1], seed=11, wait_for_consumers=1),
                  explorer(tmp_path, latest, ns=NS[1], seed=11)]
        assert probe.spin_until(lambda: tr('restarts', NS[1]) == 1 and tr('received', NS[1]) > old_received + 200,
                                60, procs), probe.dump()
        assert tr('rejected_duplicate') == 0 and tr('missing', NS[1]) == 0, probe.dump()
        procs[-1].stop()
        procs.pop()
        probe.spin_for(2.0)
        pub1 = probe.value(bridge_status(NS[1]), 'index', int)  # the new session's own count
        assert probe.spin_until(lambda: tr('published', NS[1]) == old_published + pub1, 10), \
            'published %s %s' % (pub1, probe.dump())
        assert tr('received', NS[1]) == tr('published', NS[1]) and tr('before_join', NS[1]) == 0

        # SIGTERM persists first and exits cleanly
        assert t2.stop(signal.SIGTERM) == 0
        assert 'persisted learner state (signal 15)' in t2.text()
        with open(os.path.join(state_dir, 'online_state.json')) as f:
            final = json.load(f)
        assert final['sources'][NS[0]]['received'] == tr('received', NS[0])
    finally:
        for p in reversed(procs):
            p.stop()
        probe.close()
