"""Pure logic behind policy_node: input gating, watchdog, statistics, effort mapping, exploration noise.

Nothing here imports rclpy or message types; the node converts messages to numpy at the edge and calls
`PolicyCore`, so every safety rule is unit-testable without DDS. The observation itself is rebuilt by
sim_bridge.spec.ObservationBuilder, the same code that describes the env in the checkpoint manifest.
"""
import collections
import math

import numpy as np

from policies.action_history import history_steps, observation_steps, remembered_values
from policies.schedules import linear_schedule   # the trainer's exploration-noise schedule
from sim_bridge.spec import ActionMap, ObservationBuilder

# Why a state message produced no actor command. Each is counted and logged (throttled) by the node.
REJECT_REASONS = (
    'missing_joint',        # a joint the observation needs is not in the message
    'duplicate_name',       # the same joint name twice in one message
    'length_mismatch',      # position/velocity arrays not as long as name
    'non_finite',           # NaN or +-Inf in a value the observation uses
    'out_of_order',         # stamp older than the last answered one
    'stale',                # stamp older than max_state_age against the node clock
    'missing_odom',         # floating-base model, no odometry with this stamp
    'bad_odom',             # odometry with NaN/Inf or a zero quaternion
    'missing_extras',       # the actor needs observation_extras and none came with this stamp
    'bad_extras',           # observation_extras malformed, of the wrong length or with NaN/Inf
    'actor_non_finite',     # the actor produced NaN/Inf (never published)
    'spec_mismatch',        # the simulator/robot announced command joints or gears this actor cannot drive
    'no_checkpoint',        # explore mode started without a checkpoint: no command until one is announced
)


class RejectCounters:
    """Counts per reason, and decides when a reason may be logged again (one line per reason per period)."""

    def __init__(self, throttle_s=1.0):
        self.throttle_s = float(throttle_s)
        self.counts = {r: 0 for r in REJECT_REASONS}
        self._last_log = {}
        self._suppressed = {}

    def count(self, reason, now):
        """Record one rejection; returns how many repeats were suppressed since the last line, or None
        when this one must stay quiet (throttled)."""
        self.counts[reason] = self.counts.get(reason, 0) + 1
        last = self._last_log.get(reason)
        if last is None or now - last >= self.throttle_s:
            self._last_log[reason] = now
            return self._suppressed.pop(reason, 0)
        self._suppressed[reason] = self._suppressed.get(reason, 0) + 1
        return None

    @property
    def total(self):
        return sum(self.counts.values())


class StampGate:
    """Exactly one command per state stamp: a new (later) stamp passes, a republished stamp is answered
    only once, an earlier stamp is out of order. Stamps are integer nanoseconds (exact compare)."""

    def __init__(self):
        self.last = None

    def classify(self, stamp_ns):
        if self.last is None or stamp_ns > self.last:
            return 'new'
        return 'duplicate' if stamp_ns == self.last else 'out_of_order'

    def accept(self, stamp_ns):
        self.last = stamp_ns

    def reset(self):
        self.last = None


class Watchdog:
    """Fires once when no input has been fed for `timeout` seconds, then stays quiet until input returns."""

    def __init__(self, timeout):
        self.timeout = float(timeout)
        self.last_feed = None
        self.fired = False

    def feed(self, now):
        self.last_feed = now
        self.fired = False

    def check(self, now):
        """True exactly once per silence longer than the timeout (never before the first input)."""
        if self.timeout <= 0 or self.last_feed is None or self.fired:
            return False
        if now - self.last_feed >= self.timeout:
            self.fired = True
            return True
        return False

    def reset(self):
        self.last_feed = None
        self.fired = False


class LatencyStats:
    """Last `capacity` samples in a preallocated ring; percentiles on demand (diagnostics rate, not per step)."""

    def __init__(self, capacity=4096):
        self.buf = np.zeros(int(capacity), dtype=np.float64)
        self.n = 0

    def add(self, seconds):
        self.buf[self.n % self.buf.size] = seconds
        self.n += 1

    def samples(self):
        return self.buf[:min(self.n, self.buf.size)]

    def percentile(self, q):
        s = self.samples()
        return float(np.percentile(s, q)) if s.size else math.nan


class RateMeter:
    """Events per second over the window since the last `rate()` call."""

    def __init__(self, now=0.0):
        self.count = 0
        self.t0 = now

    def tick(self):
        self.count += 1

    def rate(self, now):
        dt = now - self.t0
        r = self.count / dt if dt > 0 else 0.0
        self.count, self.t0 = 0, now
        return r


def stamp_to_ns(sec, nanosec):
    return int(sec) * 1_000_000_000 + int(nanosec)


class EffortMapper:
    """Actor action (env action units = MuJoCo ctrl) -> efforts in the command joint order, clamped.

    The gear is applied by sim_bridge.spec.ActionMap (the one effort<->ctrl conversion in the project); the
    clamp to effort_range means a drifting actor can never command more than the actuator allows. For
    actions inside the action box (every actor output) the clamp is a no-op, so the bridge's ctrl is
    bit-identical to offline evaluation's.
    """

    def __init__(self, action_spec, command_joints=None):
        self.amap = ActionMap(action_spec)
        joints = self.amap.joints
        command_joints = list(command_joints) if command_joints else joints
        if sorted(command_joints) != sorted(joints) or len(set(command_joints)) != len(command_joints):
            raise ValueError('command joints %s do not match the checkpoint actuated joints %s'
                             % (command_joints, joints))
        self.command_joints = command_joints
        self.perm = np.array([joints.index(j) for j in command_joints], dtype=np.intp)
        self.zero = np.zeros(len(joints), dtype=np.float64)

    def __call__(self, action):
        # minimum/maximum == np.clip here, without np.clip's Python-level wrapper cost
        effort = np.minimum(np.maximum(self.amap.ctrl_to_effort(action), self.amap.effort_lo), self.amap.effort_hi)
        return effort[self.perm]


class ExplorationNoise:
    """Exploration for data collection, the offline trainer's convention (policies/ddpg.py): the first
    `warmup_steps` actions are uniform in the action box (TD3's random warm-up before learning starts), then
    a + N(0, sigma) * (high-low)/2, clipped to the box, with sigma annealed linearly from sigma_start to
    sigma_end over anneal_steps (counted from the first action, warm-up included). One seeded stream."""

    def __init__(self, low, high, sigma_start, sigma_end=None, anneal_steps=0, seed=0, warmup_steps=0):
        self.low = np.asarray(low, dtype=np.float64)
        self.high = np.asarray(high, dtype=np.float64)
        self.half = (self.high - self.low) / 2
        self.sigma_start = float(sigma_start)
        self.sigma_end = float(sigma_start if sigma_end is None else sigma_end)
        self.anneal_steps = int(anneal_steps)
        self.warmup_steps = int(warmup_steps)
        self.rng = np.random.default_rng(int(seed))
        self.steps = 0

    def warming_up(self):
        return self.steps < self.warmup_steps

    def sigma(self):
        return linear_schedule(self.sigma_start, self.sigma_end, self.anneal_steps, self.steps)

    def __call__(self, action):
        if self.warming_up():
            self.steps += 1
            return self.rng.uniform(self.low, self.high)
        s = self.sigma()
        self.steps += 1
        return np.clip(action + self.rng.normal(0.0, s, action.shape) * self.half, self.low, self.high)


def extra_names(obs_spec):
    """Names of the observation elements no joint_states/odom field carries, in observation order."""
    return [e.get('name') for e in obs_spec['elements'] if e.get('source') not in ('joint_states', 'odom')]


def checkpoint_problems(manifest, command_joints=None, seen_joints=None, allow_extras=False):
    """Why a checkpoint cannot drive these joints (empty list = servable). Pure: manifest dicts only.

    allow_extras: elements outside joint_states/odom are fine (a simulator publishes them on
    observation_extras); otherwise they make the checkpoint unservable (a robot has no such topic)."""
    probs = []
    obs_spec, act_spec = manifest.get('observation_spec'), manifest.get('action_spec')
    if not isinstance(obs_spec, dict) or 'elements' not in obs_spec:
        return ['manifest has no observation_spec with elements']
    if not isinstance(act_spec, dict) or not act_spec.get('joints') or act_spec.get('gear') is None:
        return ['manifest action_spec names no actuated joints with gear (not a MuJoCo-joint policy)']
    extra = extra_names(obs_spec)
    if extra and not allow_extras:
        probs.append('observation elements %s (%d in all) are not observable on joint_states/odom, only on a '
                     "simulator's observation_extras" % (extra[:6], len(extra)))
    actor = (manifest.get('networks') or {}).get('actor') or {}
    dim = obs_spec.get('dim')
    try:   # the actor reads its last actions and observations too
        remembered = remembered_values(manifest, len(act_spec['joints']), dim or 0)
    except ValueError as e:
        return [str(e)]
    if actor.get('obs_dim') not in (None, dim if dim is None else dim + remembered):
        more = ' + %d remembered values' % remembered if remembered else ''
        probs.append('actor obs_dim %s != observation_spec dim %s%s' % (actor.get('obs_dim'), dim, more))
    if actor.get('act_dim') not in (None, len(act_spec['joints'])):
        probs.append('actor act_dim %s != %d actuated joints' % (actor.get('act_dim'), len(act_spec['joints'])))
    if command_joints and sorted(command_joints) != sorted(act_spec['joints']):
        probs.append('command joints %s != checkpoint actuated joints %s' % (list(command_joints),
                                                                           act_spec['joints']))
    if seen_joints is not None:
        need = {e['joint'] for e in obs_spec['elements'] if e.get('source') == 'joint_states'}
        missing = sorted(need - set(seen_joints))
        if missing:
            probs.append('joints %s needed by the observation are not in joint_states %s'
                         % (missing, sorted(seen_joints)))
    return probs


def bridge_spec_problems(env_spec_doc, manifest):
    """Compare a simulator's announced spec (sim_bridge's latched `env_spec`) with the checkpoint's:
    -> (command_joints the sim expects or None, [problems]). Gear/range differences mean another robot."""
    probs = []
    act = manifest['action_spec']
    need = extra_names(manifest['observation_spec'])
    if need:
        sim_obs = env_spec_doc.get('observation_spec') or {}
        have = extra_names(sim_obs) if sim_obs.get('elements') else []
        if not env_spec_doc.get('observation_extras'):
            probs.append('the actor needs %d observation_extras values (%s...) and the simulator does not '
                         'publish observation_extras' % (len(need), need[:3]))
        elif have != need:
            probs.append('simulator observation_extras %s != the actor\'s %s' % (have[:6], need[:6]))
    sim_act = env_spec_doc.get('action_spec') or {}
    cj = env_spec_doc.get('command_joints')
    if cj is not None and sorted(cj) != sorted(act['joints']):
        probs.append('simulator commands joints %s, checkpoint actuates %s' % (list(cj), act['joints']))
    if sim_act.get('joints'):
        gear = dict(zip(sim_act['joints'], sim_act.get('gear') or []))
        rng = dict(zip(sim_act['joints'], sim_act.get('ctrl_range') or []))
        for j, g, r in zip(act['joints'], act['gear'], act['ctrl_range']):
            if j in gear and (gear[j] != g or list(rng.get(j, r)) != list(r)):
                probs.append('joint %s: simulator gear %s / ctrl range %s, checkpoint %s / %s'
                             % (j, gear[j], rng.get(j), g, r))
    return (list(cj) if cj else None), probs


class RateMatch:
    """Realtime: states faster than the actor's trained control period are decimated to it (the latest state
    when one is due, one command per period); a slower stream is flagged. Stamps in integer ns.

    A state is due at most `tolerance` of a period early (jitter of a robot's broadcaster), and the schedule
    advances by whole periods, so the commands keep the trained rate on average."""

    SLOW_FACTOR = 1.5  # input period above this x the trained one: flagged

    def __init__(self, period_s, tolerance=0.25):
        self.period_ns = int(round(period_s * 1e9))
        self.early_ns = int(self.period_ns * tolerance)
        self.due = None
        self.prev = None           # stamp of the previous state seen (answered or not)
        self.input_period_s = math.nan  # smoothed interval between states
        self.decimated = 0

    def admit(self, stamp_ns):
        """True: answer this state; False: skipped (counted), a later one is due."""
        if self.prev is not None and stamp_ns > self.prev:
            gap = (stamp_ns - self.prev) * 1e-9
            ip = self.input_period_s
            self.input_period_s = gap if ip != ip else 0.9 * ip + 0.1 * gap
        if self.prev is not None and stamp_ns < self.prev:  # a restarted source: stamps start again
            self.due = None
        self.prev = stamp_ns
        if self.period_ns <= 0 or self.due is None or stamp_ns >= self.due - self.early_ns:
            if self.due is None or stamp_ns - self.due > self.period_ns:
                self.due = stamp_ns  # first state, or a gap longer than a period: the schedule restarts here
            self.due += self.period_ns
            return True
        self.decimated += 1
        return False

    def slow(self):
        """The input comes slower than the trained control rate."""
        return self.period_ns > 0 and self.input_period_s > self.SLOW_FACTOR * self.period_ns * 1e-9

    def reset(self):
        self.due = self.prev = None
        self.input_period_s = math.nan


class Served:
    """One loaded checkpoint ready to serve: actor, observation builder, effort mapper (swapped as a unit)."""

    def __init__(self, actor, checkpoint_id, command_joints=None, explore=None):
        self.actor = actor
        self.manifest = actor.manifest
        self.checkpoint_id = checkpoint_id
        self.obs = ObservationBuilder(self.manifest['observation_spec'])
        self.efforts = EffortMapper(self.manifest['action_spec'], command_joints)
        self.required_joints = set(self.obs.required_joints)
        self.explore = explore  # ExplorationNoise or None (deterministic)
        # its last actions and observations, read with the state
        self.remembers = history_steps(self.manifest) + observation_steps(self.manifest)
        if self.remembers and explore is not None:
            raise ValueError("an actor that reads its last %d actions and %d observations serves deterministically "
                             "only: the simulator's transitions carry no history to learn from"
                             % (history_steps(self.manifest), observation_steps(self.manifest)))

    def reset_memory(self):
        """A new episode (or activation): an actor that reads its last actions or observations starts from none."""
        if self.remembers:
            self.actor.reset()

    def remember_sent(self, effort):
        """A command the actor did not produce (a fallback) went out: it is one of the last commands too."""
        if self.remembers:
            self.actor.history.push_fallback(self.efforts.amap.effort_to_ctrl(effort))

    def continue_memory(self, previous):
        """Hot reload: the commands `previous` sent (and the states it saw, where both read the same
        observation layout) are still the last ones."""
        if self.remembers and previous.remembers:
            same_layout = previous.manifest.get('observation_spec') == self.manifest.get('observation_spec')
            self.actor.history.continue_from(previous.actor.history, observations=same_layout)

    def action(self, obs):
        if self.explore is not None and self.explore.warming_up():
            return self.explore(None)  # uniform in the box: the actor is not consulted
        a = np.asarray(self.actor.act(obs), dtype=np.float64)
        return self.explore(a) if self.explore is not None else a


class Decision:
    """What the node does with one input: publish `effort` (or nothing when None), and why."""
    __slots__ = ('effort', 'reason', 'detail', 'obs', 'action', 'republished', 'state')

    def __init__(self, effort, reason=None, detail='', obs=None, action=None, republished=False):
        self.effort, self.reason, self.detail, self.obs, self.action = effort, reason, detail, obs, action
        self.republished = republished  # the stamp was answered already (see PolicyCore.resend)
        self.state = None  # (stamp_ns, names, position, velocity) of the joint state answered, for the supervisor


class Bad:
    """A companion message that arrived malformed: its state gets the safe fallback (already counted)."""
    __slots__ = ('reason', 'detail')

    def __init__(self, reason, detail):
        self.reason, self.detail = reason, detail


class StampedInputs:
    """The last few messages of one companion topic (odometry, observation_extras) by stamp, so a state pairs
    with its own even when the topics interleave (a newer one may land while a state still waits)."""

    def __init__(self, keep=8):
        self.by_stamp = collections.OrderedDict()
        self.newest = None
        self.keep = keep

    def put(self, stamp_ns, value):
        self.by_stamp[stamp_ns] = value
        self.by_stamp.move_to_end(stamp_ns)
        while len(self.by_stamp) > self.keep:
            self.by_stamp.popitem(last=False)
        self.newest = stamp_ns if self.newest is None else max(self.newest, stamp_ns)

    def get(self, stamp_ns, skew_ns=0):
        """The message of this stamp, else (skew_ns > 0) the nearest within skew_ns, else None."""
        v = self.by_stamp.get(stamp_ns)
        if v is not None or not skew_ns:
            return v
        near = [(abs(t - stamp_ns), t) for t in self.by_stamp if abs(t - stamp_ns) <= skew_ns]
        return self.by_stamp[min(near)[1]] if near else None

    def lost(self, stamp_ns):
        """This stamp's message can no longer come: the topic (in order) has delivered a newer one."""
        return self.newest is not None and self.newest > stamp_ns and stamp_ns not in self.by_stamp

    def clear(self):
        self.by_stamp.clear()
        self.newest = None


class PolicyCore:
    """Per-message serving logic: stamp gate, validation, observation, actor, effort, safe fallbacks.

    on_bad_input: 'zero' publishes zero effort, 'hold' republishes the last actor command (zero if none).
    max_state_age: seconds; a state older than that against `now_ns` is stale (0 disables).
    odom_max_skew: seconds; 0 pairs joint_states with odometry of exactly the same stamp (lockstep sim),
    otherwise the latest odometry within the skew is used (robots with separate odometry sources).
    """

    def __init__(self, served, on_bad_input='zero', max_state_age=0.0, odom_max_skew=0.0):
        if on_bad_input not in ('zero', 'hold'):
            raise ValueError("on_bad_input must be 'zero' or 'hold', got %r" % on_bad_input)
        self.served = served
        self.on_bad_input = on_bad_input
        self.max_age_ns = int(max_state_age * 1e9)
        self.odom_skew_ns = int(odom_max_skew * 1e9)
        self.gate = StampGate()
        self.sent = None          # (stamp_ns, effort) of the newest answered stamp: what a resend repeats
        self.last_effort = None
        self.odom = StampedInputs()    # recent odometry dicts (or Bad) by stamp
        self.extras = StampedInputs()  # recent observation_extras arrays (or Bad) by stamp
        self.pending = None       # joint_states waiting for odometry / extras of the same stamp
        self.answered = 0
        self.republished = 0      # same-stamp states not answered twice (the lockstep handshake)
        self.blocked = None       # reason string: every state gets the safe fallback (spec mismatch)
        self.episode_ended_at = None   # stamp of a simulator's last episode state, until a later one is answered

    def swap(self, served):
        """Atomically serve another checkpoint from the next message on (command joints must match)."""
        if served.efforts.command_joints != self.served.efforts.command_joints:
            raise ValueError('new checkpoint commands %s, node commands %s' % (
                served.efforts.command_joints, self.served.efforts.command_joints))
        served.continue_memory(self.served)
        self.served = served
        self.pending = None

    def zero(self):
        return self.served.efforts.zero.copy()

    def _fallback(self, reason, detail):
        eff = self.last_effort if (self.on_bad_input == 'hold' and self.last_effort is not None) else self.zero()
        return Decision(eff, reason, detail)

    def on_odom(self, stamp_ns, odom):
        """Odometry in: {'position', 'orientation' (w,x,y,z), 'linear', 'angular'}. May complete a pending
        joint state; returns its Decision or None."""
        vals = np.concatenate([odom['position'], odom['orientation'], odom['linear'], odom['angular']])
        if not np.isfinite(vals).all() or not np.any(odom['orientation']):
            return self._bad_companion(self.odom, stamp_ns, 'bad_odom', 'odometry has NaN/Inf or a zero quaternion')
        self.odom.put(stamp_ns, odom)
        return self._complete_pending()

    def on_extras(self, stamp_ns, values):
        """observation_extras in (the simulator-only observation elements, in order). May complete a pending
        joint state; returns its Decision or None. Kept whatever the served actor needs (a hot reload to one
        that needs them may come between a state's extras and the state); the length is checked on use."""
        values = np.asarray(values, dtype=np.float64)
        if not np.isfinite(values).all():
            if not self.served.obs.needs_extras:
                return None  # not ours to judge: this actor does not read them
            return self._bad_companion(self.extras, stamp_ns, 'bad_extras', 'observation_extras has NaN/Inf')
        self.extras.put(stamp_ns, values)
        return self._complete_pending()

    def _bad_companion(self, store, stamp_ns, reason, detail):
        p = self.pending
        if p is not None and p[0] == stamp_ns:  # the state waiting for this message is answered safely
            self.pending = None
            return self._answered(stamp_ns, self._fallback(reason, detail))
        # its state comes next (the bridge publishes companions first): it gets the fallback at once, quietly,
        # as this message is counted and logged now
        store.put(stamp_ns, Bad(reason, detail))
        return Decision(None, reason, detail)

    def _pair(self, stamp_ns):
        """What a state at stamp_ns gets of the messages it needs besides joint_states:
        ('ready', kwargs for _answer), ('wait', None), ('bad', fallback Decision already counted) or
        ('lost', fallback Decision: the message of this stamp can no longer come)."""
        got = {}
        obs = self.served.obs
        if obs.needs_odom:
            o = self.odom.get(stamp_ns, self.odom_skew_ns)
            if o is None:
                if self.odom_skew_ns or not self.odom.lost(stamp_ns):
                    return 'wait', None
                return 'lost', self._fallback('missing_odom', 'odometry for stamp %d ns never came (odom is at '
                                              '%d ns)' % (stamp_ns, self.odom.newest))
            if isinstance(o, Bad):
                return 'bad', Decision(self._fallback(o.reason, o.detail).effort)
            got['odom'] = o
        if obs.needs_extras:  # from a simulator, with exactly the state's stamp
            e = self.extras.get(stamp_ns)
            if e is None:
                if not self.extras.lost(stamp_ns):
                    return 'wait', None
                return 'lost', self._fallback('missing_extras', 'observation_extras for stamp %d ns never came '
                                              '(they are at %d ns)' % (stamp_ns, self.extras.newest))
            if isinstance(e, Bad):
                return 'bad', Decision(self._fallback(e.reason, e.detail).effort)
            if len(e) != len(obs.extra_index):
                return 'ready', {'bad': self._fallback('bad_extras', 'observation_extras has %d values, the '
                                                       'actor needs %d' % (len(e), len(obs.extra_index)))}
            got['extra'] = e
        return 'ready', got

    def _complete_pending(self):
        p = self.pending
        if p is None or self.gate.classify(p[0]) != 'new':
            return None
        status, got = self._pair(p[0])
        if status == 'wait':
            return None
        self.pending = None
        if status == 'lost':
            # a newer companion means the sim moved past this state (its next state is on the way): an answer
            # now would land on the next state, so none is sent; counted and logged
            return Decision(None, got.reason, got.detail + '; the state was superseded, not answered')
        if status == 'bad':
            return self._answered(p[0], got)
        return self._answer(*p, **got)

    def expire_pending(self):
        """The waiting state's companions never came (watchdog_timeout): answer it safely rather than leave
        the robot on its last command. -> Decision or None."""
        p = self.pending
        if p is None:
            return None
        self.pending = None
        need = [n for n, store, on in (('odometry', self.odom, self.served.obs.needs_odom),
                                       ('observation_extras', self.extras, self.served.obs.needs_extras))
                if on and store.get(p[0], self.odom_skew_ns if n == 'odometry' else 0) is None]
        reason = 'missing_extras' if 'observation_extras' in need else 'missing_odom'
        return self._answered(p[0], self._fallback(reason, 'no %s for stamp %d ns arrived in time' % (
            ' or '.join(need) or 'companion', p[0])))

    def on_joint_state(self, stamp_ns, names, position, velocity, effort=None, now_ns=None):
        kind = self.gate.classify(stamp_ns)
        if kind == 'duplicate':
            self.republished += 1
            return Decision(None, republished=True)
        if kind == 'out_of_order':
            return self._fallback('out_of_order', 'stamp %d ns is older than the last answered %d ns'
                                  % (stamp_ns, self.gate.last))
        if self.blocked:  # answered at once (safe fallback), not after companions that may never come
            return self._answer(stamp_ns, names, position, velocity, effort, now_ns)
        status, got = self._pair(stamp_ns)
        if status == 'wait':
            self.pending = (stamp_ns, names, position, velocity, effort, now_ns)  # answered when they land
            return Decision(None)
        if status in ('lost', 'bad'):
            return self._answered(stamp_ns, got)
        return self._answer(stamp_ns, names, position, velocity, effort, now_ns, **got)

    def _answered(self, stamp_ns, d):
        # One command per stamp, whatever it is: a rejected state republished with the same stamp (the
        # lockstep handshake) must not inject a second, different command into the same simulation step.
        self.gate.accept(stamp_ns)
        self.sent = (stamp_ns, d.effort)
        if d.effort is not None and d.action is None:
            self._begin(stamp_ns)
            # a fallback: what the actor will read as its last command
            self.served.remember_sent(d.effort)
        return d

    def _answer(self, stamp_ns, names, position, velocity, effort, now_ns, odom=None, extra=None, bad=None):
        d = self._decide(stamp_ns, names, position, velocity, effort, now_ns, odom, extra, bad)
        d.state = (stamp_ns, names, position, velocity)
        return d

    def _decide(self, stamp_ns, names, position, velocity, effort, now_ns, odom, extra, bad):
        self._begin(stamp_ns)
        if bad is not None:
            return self._answered(stamp_ns, bad)
        if self.blocked:
            return self._answered(stamp_ns, self._fallback('spec_mismatch', self.blocked))
        if self.max_age_ns and now_ns is not None and now_ns - stamp_ns > self.max_age_ns:
            return self._answered(stamp_ns, self._fallback('stale', 'state is %.3f s old (max_state_age %.3f s)'
                                                           % ((now_ns - stamp_ns) / 1e9, self.max_age_ns / 1e9)))
        return self._answered(stamp_ns, self._serve(stamp_ns, names, position, velocity, effort, odom=odom,
                                                    extra=extra))

    def resend(self):
        """(stamp_ns, effort): the command already sent for the newest answered stamp, the same values
        again, or None. For a lockstep bridge that keeps republishing that state: it never got the answer
        (written before the bridge's subscription matched our publisher, say). No new actor call or noise
        draw, so a resend changes nothing but the delivery."""
        if self.sent is None or self.sent[1] is None:
            return None
        return self.sent[0], self.sent[1].copy()

    def _serve(self, stamp_ns, names, position, velocity, effort=None, odom=None, extra=None):
        s = self.served
        n = len(names)
        if len(position) != n or len(velocity) != n:
            return self._fallback('length_mismatch', 'joint_states has %d names, %d positions, %d velocities'
                                  % (n, len(position), len(velocity)))
        position = np.asarray(position, dtype=np.float64)
        velocity = np.asarray(velocity, dtype=np.float64)
        if not (np.isfinite(position).all() and np.isfinite(velocity).all()):
            bad = sorted(nm for nm, p, v in zip(names, position, velocity)
                         if not (math.isfinite(p) and math.isfinite(v)) and nm in s.required_joints)
            if bad:  # NaN in a joint the observation does not use is ignored, like any extra joint
                return self._fallback('non_finite', 'NaN/Inf in joint_states for %s' % bad)
        try:
            obs = s.obs.build(names, position, velocity, effort, odom=odom, extra=extra)
        except KeyError as e:
            if len(set(names)) != n:
                dup = sorted({x for x in names if list(names).count(x) > 1})
                return self._fallback('duplicate_name', 'joint names %s appear more than once' % dup)
            missing = sorted(s.required_joints - set(names))
            return self._fallback('missing_joint', 'joint_states lacks %s (%s)' % (missing, e))
        except ValueError as e:
            return self._fallback('length_mismatch', str(e))
        if not np.isfinite(obs).all():
            return self._fallback('non_finite', 'observation has NaN/Inf (effort field?)')
        action = s.action(obs)
        if action.shape != s.efforts.zero.shape or not np.isfinite(action).all():
            return self._fallback('actor_non_finite', 'actor output %s is not finite' % action)
        eff = s.efforts(action)
        self.last_effort = eff
        self.answered += 1
        return Decision(eff, obs=obs, action=action)

    def episode_start(self, last_stamp_ns=None):
        """A simulator's episode ended at the state stamped `last_stamp_ns` (its `episodes` summary): the first
        state after it begins a new one. The summary may come before that last state is answered (both
        taken in one pass), so the record is cleared then, not now; None: clear it now."""
        if last_stamp_ns is None:
            self.served.reset_memory()
        else:
            self.episode_ended_at = int(last_stamp_ns)

    def _begin(self, stamp_ns):
        """Clear the record before the first answer after a simulator's episode end."""
        if self.episode_ended_at is not None and stamp_ns > self.episode_ended_at:
            self.episode_ended_at = None
            self.served.reset_memory()

    def reset_inputs(self):
        """Forget stamps/odometry (on deactivate/cleanup: a restarted sim may begin at time 0 again) and the
        actor's record of its last actions and observations."""
        self.served.reset_memory()
        self.episode_ended_at = None
        self.gate.reset()
        self.sent = None
        self.odom.clear()
        self.extras.clear()
        self.pending = None
        self.last_effort = None
