"""A fleet across simulated hosts (network namespaces joined by a bridge device, test/netns.py), faults on purpose.

Host a runs lockstep bridges /env0 and /env1 with their explorers, host b /env2 and /env3, host c the trainer
and the test's probe (test/fleet_probe.py, which records every transition and /diagnostics to files). All
of it is real processes over DDS on the virtual link; the test itself, in the root namespace, has no DDS.

Faults: host a's cable pulled for 5 s; kill -9 of a bridge mid-episode and its restart; kill -9 of the
trainer and its restart from its run directory. After each, the trainer's persisted replay is compared
row by row with what the probe heard the bridges publish ("exactly once"); what a fault loses is what the
trainer reports as missing, and the test checks that count against the probe's record too. Last, an
episode driven across hosts in lockstep returns exactly `detctl eval`'s.

DETCTL_FLEET_RESULTS=<file.json> writes each fault's figures (lost, time to recover) there.
"""
import collections
import json
import os
import re
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

import netns
from fleet_probe import Watched
from node_process import wait_until as until
from trainer_harness import SMALL, Proc, bridge, bridge_status, explorer, trainer, trainer_status

HERE = os.path.dirname(os.path.abspath(__file__))
PROBE = [sys.executable, os.path.join(HERE, 'fleet_probe.py')]
LAYOUT = {'/env0': 'a', '/env1': 'a', '/env2': 'b', '/env3': 'b'}
SOURCES = tuple(LAYOUT)
OBS, ACT = 4, 1                       # InvertedPendulum
WIDTH = 2 * OBS + ACT + 1 + 7         # a transition message: obs action reward next_obs + 7 scalars
INDEX, SESSION = WIDTH - 3, WIDTH - 1
ACK_TIMEOUT = 60.0                    # how long the bridges wait for a trainer that vanished
# how far a bridge runs ahead of the trainer's acknowledgements: small enough that a 5 s cut reaches it even
# on a loaded machine (a bridge steps 50+/s here), far below the 1000 samples DDS keeps to repair with
WINDOW = 100
SETS = [s for s in SMALL if not s.startswith('learning_starts')] + ['learning_starts=300']
FIGURES = {}


def row_keys(obs, act, rew, next_obs):
    """One bytes key per transition, as replay stores it (float32)."""
    parts = [np.asarray(a, dtype=np.float32).reshape(len(obs), -1) for a in (obs, act, rew, next_obs)]
    return [r.tobytes() for r in np.concatenate(parts, axis=1)]


def probe_keys(rows):
    return row_keys(rows[:, :OBS], rows[:, OBS:OBS + ACT], rows[:, OBS + ACT], rows[:, OBS + ACT + 1:2 * OBS + ACT + 1])


def read_learner(run):
    """(online_state, replay row keys) of one persist (re-read if a persist replaced it meanwhile)."""
    d = os.path.join(run, 'learner')
    for _ in range(50):
        try:
            with open(os.path.join(d, 'manifest.json')) as f:
                before = f.read()
            with open(os.path.join(d, 'online_state.json')) as f:
                state = json.load(f)
            with np.load(os.path.join(d, 'replay.npz'), allow_pickle=False) as z:
                keys = row_keys(z['obs'], z['act'], z['rew'], z['next_obs'])
            with open(os.path.join(d, 'manifest.json')) as f:
                if f.read() == before:
                    return state, keys
        except (OSError, ValueError, KeyError):
            pass
        time.sleep(0.2)
    raise AssertionError('no consistent learner state in %s' % d)


class Fleet:
    def __init__(self, hosts, tmp):
        self.hosts, self.tmp = hosts, str(tmp)
        self.run = os.path.join(self.tmp, 'run')
        self.latest = os.path.join(self.run, 'checkpoints', 'latest')
        self.watch = Watched(os.path.join(self.tmp, 'watch'))
        self.probe = hosts.start('c', PROBE + ['watch', '--out', self.watch.out, '--sources', *SOURCES, '/eval'],
                                 self.tmp, 'probe')
        self.trainer = self.start_trainer()
        assert until(lambda: os.path.exists(os.path.join(self.latest, 'manifest.json')), 120, [self.trainer])
        self.bridges = {src: self.start_bridge(src, i) for i, src in enumerate(SOURCES)}
        self.explorers = {src: self.on(LAYOUT[src], explorer, self.tmp, self.latest, ns=src, seed=i)
                          for i, src in enumerate(SOURCES)}

    def on(self, host, factory, *args, **kw):
        return self.hosts.track(factory(*args, prefix=self.hosts.prefix(host), **kw))

    def start_trainer(self):
        return self.on('c', trainer, self.tmp, self.run, sources=list(SOURCES), sets=SETS, checkpoint_every=25,
                       keep_checkpoints=0, persist_period=3.0, seed=0)

    def start_bridge(self, src, seed):
        return self.on(LAYOUT[src], bridge, self.tmp, ns=src, seed=seed, wait_for_consumers=1,
                       ack_timeout=ACK_TIMEOUT, transitions_window=WINDOW, diagnostics_period=0.5)

    def procs(self):
        return [self.probe, self.trainer, *self.bridges.values(), *self.explorers.values()]

    def tr(self, key, src=None, default=-1):
        return self.watch.value(trainer_status(src), key, default=default)

    def br(self, src, key, default=-1):
        return self.watch.value(bridge_status(src), key, default=default)

    def next_persist(self, timeout=60):
        n = self.tr('persists')
        assert until(lambda: self.tr('persists') > n, timeout, self.procs()), self.dump()
        return read_learner(self.run)

    def rows(self, src, session=None):
        r = self.watch.rows(src, WIDTH)
        return r if session is None else r[r[:, SESSION] == session]

    def dump(self):
        return json.dumps({k: v for k, v in self.watch.diag().items() if 'trainer' in k or 'sim_bridge' in k},
                          indent=0)[-6000:]


def check_exactly_once(fleet, state, keys, sources):
    """Every transition the probe heard from `sources` up to the persist (in the session the trainer was on)
    is in replay exactly once, the trainer reports nothing missing, and replay holds nothing twice."""
    count = collections.Counter(keys)
    assert len(keys) == state['inserted'] and max(count.values()) == 1, 'a transition is in replay twice'
    for src in sources:
        st = state['sources'][src]
        assert st['missing'] == 0 and st['gaps'] == 0 and st['before_join'] == 0, (src, st)
        assert until(lambda: fleet.rows(src, st['session'])[:, INDEX].max(initial=-1) >= st['next_index'] - 1, 10)
        rows = fleet.rows(src, st['session'])
        idx = rows[:, INDEX]
        # the probe's own record is whole (else this check would not be one)
        assert np.array_equal(idx, np.arange(idx[0], idx[0] + len(idx))), (src, 'the probe lost transitions')
        want = probe_keys(rows[idx < st['next_index']])
        absent = sum(1 for k in want if count[k] != 1)
        assert absent == 0, '%s: %d of %d published transitions not in replay' % (src, absent, len(want))


@pytest.fixture(scope='module')
def hosts():
    reason = netns.unavailable_reason()
    if reason:
        pytest.skip(reason)
    h = netns.Hosts(('a', 'b', 'c'), label='f')
    yield h
    h.close()
    assert not h.remaining(), h.remaining()
    out = os.environ.get('DETCTL_FLEET_RESULTS')
    if out and FIGURES:
        with open(out, 'w') as f:
            json.dump(FIGURES, f, indent=2)


@pytest.fixture(scope='module')
def fleet(hosts, tmp_path_factory):
    f = Fleet(hosts, tmp_path_factory.mktemp('fleet'))
    # steady: every source flowing into the trainer, which is learning and announcing actors
    assert until(lambda: f.tr('updates') >= 300 and all(f.tr('received', s) > 300 for s in SOURCES), 240,
                 f.procs()), f.dump()
    return f


@pytest.mark.parametrize('static_peers', [False, True], ids=['multicast', 'static_peers'])
def test_hosts_are_isolated_and_a_pulled_cable_stops_dds(tmp_path, static_peers):
    """The harness itself: addresses only on the hosts' links, no way out, teardown complete; a pub/sub pair
    on two hosts really talks over the link (its cable pulled: nothing arrives; plugged: it goes on), found by
    multicast discovery or, with no multicast route at all, through ROS_STATIC_PEERS."""
    reason = netns.unavailable_reason()
    if reason:
        pytest.skip(reason)
    h = netns.Hosts(('x', 'y'), label='t', static_peers=static_peers)
    try:
        for host in ('x', 'y'):
            routes = h.routes(host)
            assert 'default' not in routes and ('224.0.0.0/4 dev eth0' in routes) != static_peers, routes
            addrs = h.run(host, ['ip', '-o', '-4', 'addr']).stdout
            assert sorted(re.findall(r'inet (\S+)', addrs)) == sorted(['127.0.0.1/8', h.addr[host] + '/24']), addrs
        assert h.port('x') not in subprocess.run(['ip', 'link'], capture_output=True, text=True).stdout
        heard = str(tmp_path / 'heard.txt')
        procs = [h.start('y', PROBE + ['listen', '--out', heard], tmp_path),
                 h.start('x', PROBE + ['talk', '--rate', '20'], tmp_path)]

        def lines():
            try:
                with open(heard) as f:
                    return [(float(t), int(v)) for t, v in (ln.split() for ln in f if ln.endswith('\n'))]
            except OSError:
                return []
        assert until(lambda: len(lines()) >= 10, 60, procs), [p.text()[-2000:] for p in procs]
        h.link('x', up=False)
        down = time.monotonic()
        time.sleep(4.0)
        during = [t for t, _ in lines() if t > down + 0.5]
        h.link('x', up=True)
        up = time.monotonic()
        assert until(lambda: any(t > up for t, _ in lines()), 15, procs), 'no message after the cable came back'
        assert during == [], 'messages crossed a pulled cable: the link does not carry the traffic'
        values = [v for _, v in lines()]
        assert len(values) == len(set(values)) and values == sorted(values)
    finally:
        h.close()
    assert h.remaining() == []


def test_link_down_5s_loses_nothing_and_explorers_follow_the_newest_actor(fleet):
    a_sources = [s for s in SOURCES if LAYOUT[s] == 'a']
    held0 = {s: fleet.watch.value(bridge_status(s), 'ack_hold_s', float) for s in a_sources}
    ckpt0 = fleet.tr('updates')
    fleet.hosts.link('a', up=False)
    down = time.monotonic()
    time.sleep(1.0)
    # what crossed the link, as the probe on host c hears it (the trainer's own count still grows a while:
    # it takes in what had queued before the cut)
    heard = lambda: {s: len(fleet.rows(s)) for s in a_sources}  # noqa: E731
    frozen = heard()
    time.sleep(4.0)
    during = heard()
    announced = fleet.watch.value(trainer_status(), 'last_checkpoint', str)
    fleet.hosts.link('a', up=True)
    up = time.monotonic()
    assert during == frozen, ('transitions crossed a pulled cable', frozen, during)
    # recovered: the trainer has everything published before the cut, and new transitions on top
    assert until(lambda: all(fleet.tr('received', s) > during[s] for s in a_sources), 30, fleet.procs()), fleet.dump()
    recover = time.monotonic() - up
    # host b went on feeding the trainer, which went on learning: a newer actor was announced while a was cut off
    newest = int(re.search(r'actor-(\d+)', announced).group(1))
    assert newest > ckpt0, (announced, ckpt0)
    # the bridges held (flow control) most of the cut, rather than run on past what could still be sent
    held = lambda: {s: fleet.watch.value(bridge_status(s), 'ack_hold_s', float) - held0[s] for s in a_sources}  # noqa
    assert until(lambda: all(v >= 1.0 for v in held().values()), 10), (held(), fleet.dump())

    # explorers of host a resume with an actor at least as new as the one announced while they were cut off
    def followed(src):
        got = [int(n) for n in re.findall(r'hot reload: \S+ -> actor-(\d+)', fleet.explorers[src].text())]
        return got and max(got) >= newest
    assert until(lambda: all(followed(s) for s in a_sources), 30, fleet.procs()), \
        [fleet.explorers[s].text()[-1500:] for s in a_sources]

    state, keys = fleet.next_persist()
    check_exactly_once(fleet, state, keys, SOURCES)
    assert fleet.tr('rejected_duplicate') == 0
    FIGURES['link_down_5s'] = {'lost': sum(state['sources'][s]['missing'] for s in SOURCES),
                               'recover_s': round(recover, 2), 'outage_s': round(up - down, 2),
                               'held_s': {s: round(v, 2) for s, v in held().items()}}


def test_kill9_of_a_bridge_is_a_restart_and_the_others_lose_nothing(fleet):
    victim = '/env2'
    old = fleet.bridges[victim]
    restarts0 = fleet.tr('restarts', victim)
    old.p.send_signal(signal.SIGKILL)
    old.p.wait(10)
    time.sleep(1.0)
    received_at_kill = fleet.tr('received', victim)
    t0 = time.monotonic()
    fleet.bridges[victim] = fleet.start_bridge(victim, 40)
    # counted as a restart, and the new session's transitions flow (the explorer followed the new sim)
    assert until(lambda: fleet.tr('restarts', victim) == restarts0 + 1 and fleet.tr('received', victim)
                 > received_at_kill, 90, fleet.procs()), fleet.dump()
    recover = time.monotonic() - t0
    state, keys = fleet.next_persist()
    others = [s for s in SOURCES if s != victim]
    check_exactly_once(fleet, state, keys, others)
    st = state['sources'][victim]
    assert st['restarts'] == restarts0 + 1 and st['missing'] == 0 and st['before_join'] == 0, st
    # the killed session: what the probe heard of it and the trainer did not (sent as the process died)
    count = collections.Counter(keys)
    sessions = [x for x in np.unique(fleet.rows(victim)[:, SESSION]) if x != st['session']]
    dead = fleet.rows(victim, sessions[-1])
    lost = sum(1 for k in probe_keys(dead) if count[k] == 0)
    assert lost <= 1, lost  # at most the one in flight at the kill
    FIGURES['kill9_bridge'] = {'lost_killed_bridge': lost, 'lost_others': 0, 'recover_s': round(recover, 2)}


def test_kill9_of_the_trainer_fleet_waits_restart_resumes_nothing_twice(fleet):
    state0, keys0 = fleet.next_persist()
    time.sleep(1.0)
    fleet.trainer.p.send_signal(signal.SIGKILL)
    fleet.trainer.p.wait(10)
    killed = time.monotonic()
    # the fleet waits: each bridge stops within its window of what the dead trainer acknowledged last
    assert until(lambda: all(fleet.br(s, 'held_for_consumer') == 1 for s in SOURCES), 10), fleet.dump()
    time.sleep(1.0)
    idx0 = {s: fleet.br(s, 'index') for s in SOURCES}
    time.sleep(2.0)
    assert {s: fleet.br(s, 'index') for s in SOURCES} == idx0, fleet.dump()
    fleet.trainer = fleet.start_trainer()
    restart = time.monotonic()
    assert until(lambda: 'resumed from' in fleet.trainer.text(), 120, [fleet.trainer]), fleet.trainer.text()[-3000:]
    m = re.search(r'resumed from \S+: (\d+) transitions in replay', fleet.trainer.text())
    persisted = int(m.group(1))
    # continues: every source flows into the restarted trainer
    base = {s: fleet.tr('received', s) for s in SOURCES}
    assert until(lambda: fleet.watch.value(trainer_status(), 'updates', fresh=2.0) is not None and all(
        fleet.tr('received', s) > max(base[s], state0['sources'][s]['received']) for s in SOURCES), 120,
        fleet.procs()), fleet.dump()
    recover = time.monotonic() - restart
    # long before the dead trainer's last acknowledgement expires (ACK_TIMEOUT): the restarted one, acknowledging
    # under the same identity (its run_dir), took its place at once
    assert time.monotonic() - killed < ACK_TIMEOUT - 5, (recover, fleet.dump())
    state, keys = fleet.next_persist()
    # replay = the persisted replay (the last persist before the kill), then what came after, nothing twice
    assert persisted == state0['inserted'] and keys[:persisted] == keys0, (persisted, state0['inserted'])
    count = collections.Counter(keys)
    assert max(count.values()) == 1 and len(keys) == state['inserted'], 'a transition is in replay twice'
    lost = published = 0
    for s in SOURCES:
        st = state['sources'][s]
        rows = fleet.rows(s, st['session'])
        heard = probe_keys(rows[rows[:, INDEX] < st['next_index']])
        absent = sum(1 for k in heard if count[k] == 0)
        # what is not in replay is exactly what the trainer says it missed: reported, not hidden
        assert absent == st['missing'], (s, absent, st)
        assert st['received'] + st['missing'] + st['before_join'] == st['published'], (s, st)
        lost += st['missing']
        published += st['published']
    FIGURES['kill9_trainer'] = {'lost': lost, 'published': published, 'persisted_replay': persisted,
                                'recover_s': round(recover, 2),
                                'killed_to_restart_s': round(restart - killed, 2)}


def test_lockstep_across_hosts_is_bit_exact_with_detctl_eval(fleet):
    """policy_node on host a serves the bridge on host b over the link: the episode's return is exactly
    `detctl eval`'s. The two hosts' clocks are not one clock in general, so the bridge is given the
    clock_skew_tolerance a user sets across hosts (here 0.05 s: NTP-synchronised machines on one LAN)."""
    import shutil
    from test_policy_node_lockstep import detctl_eval
    ckpt = os.path.join(fleet.tmp, 'eval-actor')
    shutil.copytree(fleet.latest, ckpt)  # the newest actor, kept still while it is served
    seed = 7
    want_ret, want_len = detctl_eval(ckpt, seed)
    policy = fleet.on('a', Proc, 'policy_node', params={'checkpoint': ckpt}, ns='/eval', log_dir=fleet.tmp,
                      name='eval-policy')
    t0 = time.monotonic()
    sim = fleet.on('b', bridge, fleet.tmp, ns='/eval', seed=seed, clock_skew_tolerance=0.05)
    assert until(lambda: fleet.watch.episodes('/eval'), 120, [policy, sim]), sim.text()[-2000:] + policy.text()[-2000:]
    ep = fleet.watch.episodes('/eval')[0]
    sim.stop()
    policy.stop()
    assert ep['episode'] == 0 and ep['seed'] == seed, ep
    assert (ep['length'], ep['return']) == (want_len, want_ret), (ep, want_ret, want_len)
    FIGURES['lockstep_across_hosts'] = {'return': ep['return'], 'detctl_eval': want_ret, 'length': ep['length'],
                                        'episode_wall_s': round(time.monotonic() - t0, 2)}
