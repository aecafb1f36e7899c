"""trainer_node: learn DDPG/TD3 online from the transition streams of one or more sim bridges.

    trainer_node --ros-args -p env:=InvertedPendulum-v5 -p sources:="['/env0', '/env1']" -p run_dir:=runs/online

Subscribes `<source>/transitions` for every namespace in `sources` and fills one replay buffer (and says
what it took on `<source>/transitions_ack`, so a lockstep bridge waits for it when it falls behind); learns in
a thread of its own so the subscriptions never wait for an update; every `checkpoint_every` updates writes
an actor checkpoint (`run_dir`/checkpoints/actor-<updates>, the offline format) and announces its path on
`~/new_policy` (std_msgs/String, latched), which a policy_node in explore mode follows
(`-p follow_topic:=/trainer/new_policy`; start it with `-p checkpoint:=<run_dir>/checkpoints/latest`,
which the trainer writes before it has learnt anything, or with no checkpoint: it then serves the first
announcement). The learner state (networks, optimisers, counters, replay) is
persisted to `run_dir`/learner every `persist_period` seconds and on SIGINT/SIGTERM; a restart with the
same parameters resumes from it. /diagnostics: per-source rates and counts, replay size, updates/s,
recent returns, losses, rejections. All learning logic is in policies/online.py (no ROS there).
"""
import collections
import json
import os
import sys
import threading
import time

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64MultiArray, String

from detctl_ros import transition_msg
from detctl_ros.spin import init_with_stop_flag, wall_timer
from detctl_ros.trainer_node_params import TRAINER_NODE_PARAMS
from detctl_ros.policy_logic import RateMeter, RejectCounters

# Latched like policy_node's ANNOUNCE_QOS, so an explorer started later still gets the newest actor.
ANNOUNCE_QOS = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST, depth=1,
                          durability=DurabilityPolicy.TRANSIENT_LOCAL)


def transitions_topic(source):
    """'' -> 'transitions' (relative to the trainer's namespace); '/env0' -> '/env0/transitions'."""
    return service_name(source, 'transitions')


def ack_key_suffix(run_dir):
    """The run directory's short hash: what tells two trainers of one node name apart on transitions_ack."""
    import hashlib
    return hashlib.sha256(os.path.abspath(run_dir).encode()).hexdigest()[:12]


def service_name(source, name):
    return source.rstrip('/') + '/' + name if source.strip('/') else name


class TrainerNode(Node):

    def __init__(self):
        super().__init__('trainer')
        TRAINER_NODE_PARAMS.declare(self)  # all read-only: read once, here
        prm = self.params = TRAINER_NODE_PARAMS.read(self)

        from policies.config import load_config
        from policies.online import OnlineLearner
        env = prm.env
        if not env:
            raise ValueError('no env: run with --ros-args -p env:=<Gymnasium id the bridges run>')
        cfg = load_config(prm.algo, env, prm.config or None, [s for s in prm.set if s])
        cfg['seed'] = int(prm.seed)
        cfg['env_kwargs'] = json.loads(prm.env_kwargs or '{}')
        if prm.learning_starts >= 0:
            cfg['learning_starts'] = int(prm.learning_starts)
        self.run_dir = os.path.abspath(prm.run_dir or os.path.join('runs', env, 'trainer-%s-s%d' % (
            prm.algo, cfg['seed'])))
        cfg.update(run_dir=self.run_dir, command=' '.join(sys.argv), mode='online')
        self.learner = OnlineLearner(cfg, utd=prm.utd if prm.utd >= 0 else None)
        self.state_dir = os.path.join(self.run_dir, 'learner')
        self.ckpt_dir = os.path.join(self.run_dir, 'checkpoints')
        self.checkpoint_every = max(1, int(prm.checkpoint_every))
        self.keep_checkpoints = int(prm.keep_checkpoints)
        self.persist_period = float(prm.persist_period)
        self.max_updates = int(prm.max_updates)
        if prm.resume and os.path.exists(os.path.join(self.state_dir, 'manifest.json')):
            self.learner.restore(self.state_dir)
            self.get_logger().info('resumed from %s: %d transitions in replay, %d updates, %d received' % (
                self.state_dir, len(self.learner.buffer), self.learner.updates, self.learner.inserted))
        elif [b for b in prm.bags if b]:
            self.prefill([b for b in prm.bags if b])

        # Callbacks only unpack + check and queue; the learner thread owns replay and agent, so an update
        # never delays a callback and the DDS reader queue never fills while we learn.
        self.queue = collections.deque()
        self.throttle = RejectCounters(prm.log_throttle)
        self.rates = {}
        self.update_rate = RateMeter(time.monotonic())
        self.last_checkpoint = ''
        self.persists = 0
        self.finished = threading.Event()
        self.failed = False
        self.stop = threading.Event()
        self.announce_pub = self.create_publisher(String, '~/new_policy', ANNOUNCE_QOS)
        self.diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        qos = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST,
                         depth=int(prm.queue_depth))
        self.sources = [s for s in prm.sources] or ['']
        subs = {}
        for src in self.sources:
            topic = transitions_topic(src)
            self.rates[src] = RateMeter(time.monotonic())
            subs[src] = self.create_subscription(Float64MultiArray, topic,
                                                 lambda m, s=src: self.on_transition(s, m), qos)
        # flow control: the bridges hold their next step while we are far behind (what we took, on
        # <source>/transitions_ack), so a starved trainer loses nothing; the beat says we are alive
        self.acks = transition_msg.Acknowledger(self, {s: service_name(s, 'transitions_ack') for s in self.sources},
                                                subscriptions=subs)
        # one identity per run directory, not per process: a trainer restarted after a crash (kill -9) replaces
        # its predecessor's last acknowledgement at once, instead of being held back by it until ack_timeout
        self.acks.key = '%s#%s' % (self.get_fully_qualified_name(), ack_key_suffix(self.run_dir))
        wall_timer(self, 0.1, self.acks.beat)
        wall_timer(self, prm.diagnostics_period, self.publish_diagnostics)
        self.max_update_lag = int(prm.max_update_lag)
        self.paced, self.pauses = False, 0
        if self.max_update_lag > 0:
            from std_srvs.srv import Trigger
            self.pace_clients = [(self.create_client(Trigger, service_name(s, 'pause')),
                                  self.create_client(Trigger, service_name(s, 'resume'))) for s in self.sources]
            self.call_sources(1, quiet=True)  # a predecessor killed while pausing them left them waiting
            wall_timer(self, 0.05, self.pace)
        self.publish_actor()  # the explorer can start at once (random-initialised actor before learning)
        self.get_logger().info('%s on %s from %s: utd %.2f, learning_starts %d, checkpoint every %d updates -> %s' % (
            cfg['algo'], env, [transitions_topic(s) for s in self.sources], self.learner.utd,
            self.learner.learning_starts, self.checkpoint_every, self.run_dir))
        self.thread = threading.Thread(target=self.learn_loop, name='learner', daemon=True)
        self.thread.start()

    # ------------------------------------------------------------------------------------ data in
    def prefill(self, bags):
        from detctl_ros.bag import read_transitions
        L = self.learner
        before, rejected = L.inserted, collections.Counter()
        for src, tr in read_transitions(bags, rejected, log=self.get_logger().warning):
            L.offer('bag:' + src, tr)
        for reason, n in rejected.items():
            L.rejected[reason] += n
        self.get_logger().info('replay prefilled with %d transitions from %s (rejected: %s)' % (
            L.inserted - before, bags, {k: v for k, v in L.rejected.items() if v} or 'none'))

    def on_transition(self, source, msg):
        self.rates[source].tick()
        try:
            tr = transition_msg.unpack_transition(msg)
        except transition_msg.TransitionError as e:
            reason = 'non_finite' if 'NaN' in str(e) else 'malformed'
            return self.reject(source, reason, str(e))
        self.queue.append((source, tr))
        self.acks.took(source, tr['index'])

    def reject(self, source, reason, detail):
        self.learner.reject(reason)
        suppressed = self.throttle.count(reason, time.monotonic())
        if suppressed is not None:
            more = ' (+%d similar suppressed)' % suppressed if suppressed else ''
            self.get_logger().warning('rejected transition from %s [%s]: %s; not inserted [%d so far]%s' % (
                transitions_topic(source), reason, detail, self.learner.rejected[reason], more))

    # ------------------------------------------------------------------------------------ learner thread
    def drain(self):
        """Move queued transitions into replay (learner thread only). Checked here, where the per-source
        index state lives, so duplicates are caught in arrival order."""
        moved = 0
        while self.queue:
            source, tr = self.queue.popleft()
            reason, detail = self.learner.check(source, tr)
            if reason:
                self.reject(source, reason, detail)
                continue
            self.learner.insert(source, tr)
            moved += 1
        return moved

    def learn_loop(self):
        L = self.learner
        last_persist = time.monotonic()
        try:
            while not self.stop.is_set():
                moved = self.drain()
                n = min(L.updates_due(), 25)  # small chunks: drains and checkpoints stay timely
                for _ in range(n):
                    L.update()
                    self.update_rate.tick()
                    if L.updates % self.checkpoint_every == 0:
                        self.publish_actor()
                    if self.max_updates and L.updates >= self.max_updates:
                        self.finish()
                        return
                if self.persist_period > 0 and time.monotonic() - last_persist >= self.persist_period:
                    self.persist('periodic')
                    last_persist = time.monotonic()
                if not moved and not n:
                    time.sleep(0.002)
        except Exception as e:  # noqa: BLE001 - report and stop; the last persisted state stays valid
            self.get_logger().error('learner thread failed: %r' % e)
            self.failed = True
            self.finished.set()
            raise

    def publish_actor(self, name=None):
        from policies.online import keep_newest
        L = self.learner
        path = os.path.join(self.ckpt_dir, name or 'actor-%08d' % L.updates)
        L.save_actor(path)
        if name is None:
            keep_newest(self.ckpt_dir, 'actor-', self.keep_checkpoints)
            # a stable path to start an explorer with (-p checkpoint:=<run_dir>/checkpoints/latest)
            L.save_actor(os.path.join(self.ckpt_dir, 'latest'))
        self.last_checkpoint = path
        self.announce_pub.publish(String(data=path))
        return path

    def persist(self, why):
        t0 = time.monotonic()
        self.learner.persist(self.state_dir)
        self.persists += 1
        self.get_logger().info('persisted learner state (%s): %d in replay, %d updates, %.2f s -> %s' % (
            why, len(self.learner.buffer), self.learner.updates, time.monotonic() - t0, self.state_dir))

    def finish(self):
        path = self.publish_actor('final')
        self.drain()
        self.persist('max_updates')
        self.get_logger().info('max_updates %d reached: final actor %s' % (self.max_updates, path))
        self.finished.set()

    def shutdown(self, why):
        """Stop learning, take in what is queued, persist (SIGINT/SIGTERM path)."""
        self.stop.set()
        self.thread.join()
        if not self.finished.is_set():
            self.drain()
            self.persist(why)

    # ------------------------------------------------------------------------------------ pacing
    def pace(self):
        """Hold the simulated sources while the learner is behind (lockstep bridges simply wait). What is queued
        counts: the learner thread inserts it only between bursts of updates and checkpoints."""
        lag = self.learner.updates_due(pending=self.queue.__len__)
        if not self.paced and lag > self.max_update_lag:
            self.paced = True
            self.pauses += 1
            self.call_sources(0)
        elif self.paced and (lag <= self.max_update_lag // 2 or self.finished.is_set()):
            self.paced = False
            self.call_sources(1)

    def call_sources(self, which, quiet=False):
        from std_srvs.srv import Trigger
        for clients in self.pace_clients:
            c = clients[which]
            if c.service_is_ready() or c.wait_for_service(timeout_sec=1.0 if quiet else 0.0):
                c.call_async(Trigger.Request())
            elif not quiet:
                self.get_logger().warning('%s is not available: cannot pace that source' % c.srv_name,
                                          throttle_duration_sec=10.0)

    # ------------------------------------------------------------------------------------ diagnostics
    def publish_diagnostics(self):
        now = time.monotonic()
        L = self.learner
        arr = DiagnosticArray()
        arr.header.stamp = self.get_clock().now().to_msg()
        fqn = self.get_fully_qualified_name()
        rets = [r for s in L.sources.values() for r in s.returns]
        vals = {'replay_size': len(L.buffer), 'received_total': L.inserted, 'updates': L.updates,
                'updates_per_s': '%.1f' % self.update_rate.rate(now),
                'updates_due': L.updates_due(pending=self.queue.__len__),
                'queued': len(self.queue), 'utd': L.utd, 'episodes': L.episodes(),
                'recent_return_mean': '%.2f' % (sum(rets) / len(rets)) if rets else 'nan',
                'last_checkpoint': self.last_checkpoint, 'persists': self.persists,
                'sources_paused': int(self.paced), 'pauses': self.pauses}
        vals.update({k: '%.5g' % v for k, v in L.losses().items()})
        vals.update({'rejected_' + k: v for k, v in L.rejected.items()})
        st = DiagnosticStatus(name='%s: trainer' % fqn, hardware_id='detctl_ros', values=[
            KeyValue(key=k, value=str(v)) for k, v in vals.items()])
        bad = sum(L.rejected.values())
        st.level = DiagnosticStatus.WARN if bad else DiagnosticStatus.OK
        st.message = ('learning' if L.updates else 'warming up') + (' (%d rejected)' % bad if bad else '')
        arr.status.append(st)
        for src in self.sources:
            s = L.sources[src] if src in L.sources else None
            r = list(s.returns) if s else []
            sv = {'topic': transitions_topic(src), 'transitions_per_s': '%.1f' % self.rates[src].rate(now),
                  'received': s.received if s else 0, 'published': s.published if s else 0,
                  'missing': s.missing if s else 0, 'before_join': s.before_join if s else 0,
                  'gaps': s.gaps if s else 0,
                  'restarts': s.restarts if s else 0, 'episodes': s.episodes if s else 0,
                  'recent_return_mean': '%.2f' % (sum(r) / len(r)) if r else 'nan'}
            ss = DiagnosticStatus(name='%s: source %s' % (fqn, src or '/'), hardware_id='detctl_ros', values=[
                KeyValue(key=k, value=str(v)) for k, v in sv.items()])
            ss.level = DiagnosticStatus.WARN if sv['missing'] else DiagnosticStatus.OK
            ss.message = '%d missing' % sv['missing'] if sv['missing'] else 'no gaps'
            arr.status.append(ss)
        self.diag_pub.publish(arr)


def main(args=None):
    # Our own SIGINT/SIGTERM handling: persist the learner before the context goes away.
    stop = init_with_stop_flag(args)
    try:
        node = TrainerNode()
    except Exception as e:  # noqa: BLE001 - bad parameters / config / resume state: clear error, exit 2
        print('trainer_node: error: %s' % e, file=sys.stderr, flush=True)
        rclpy.try_shutdown()
        return 2
    executor = rclpy.executors.SingleThreadedExecutor()
    executor.add_node(node)
    try:
        while rclpy.ok() and not stop and not node.finished.is_set():
            executor.spin_once(timeout_sec=0.1)
    finally:
        node.shutdown('signal %s' % stop[0] if stop else 'exit')
        if node.max_update_lag > 0:  # never leave the bridges paused behind us
            node.call_sources(1)
            executor.spin_once(timeout_sec=0.2)
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
    return 1 if node.failed else 0


if __name__ == '__main__':
    sys.exit(main())
