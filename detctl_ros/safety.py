"""Safety supervisor of policy_node: what may reach the actuators, decided without ROS.

Between the actor's effort (policy_logic.PolicyCore) and the command publisher, `Supervisor` applies, in
this order (each event counted in `counts` and described once in `events` for the node to log):

- joint guard: a joint beyond its range by more than a margin (`JointGuard`) stops the robot (below);
- soft start: after activation the effort is scaled from 0 to 1 over `ramp_s` of state time (the stamps:
  sim time in a simulator, the robot's clock on a robot), so a policy never slams a robot from rest;
- per-joint effort limits (default the actor's action spec; tighter by parameter);
- an optional slew-rate limit per joint (N·m/s: the effort may change by at most rate x the stamp step).

Stopping (`begin_stop`, on deactivate, watchdog, e-stop, guard, shutdown) is `zero` (one zero command) or
`damping`: effort = -kd * qdot per joint from each state for `damping_s` (measured in state time, and in
wall time for when states stop coming), then zero: rl_sar's "passive" state. Bad input (a state the actor
cannot be given) gets the same per state, damping from its velocities where they are finite, while a run
of bad states lasts. When nothing applies (nominal lockstep: in-box actions, no ramp) the effort passes
through as the very same array, so lockstep episodes stay bit-identical to `detctl eval`.
"""
import math

import numpy as np

STOP_BEHAVIOURS = ('zero', 'damping')
SOFT_START = ('realtime', 'always', 'never')
# why the robot was stopped; each is counted as stops_<cause>
STOP_CAUSES = ('deactivate', 'watchdog', 'guard', 'estop', 'shutdown')  # watchdog: zero, never damping


def per_joint(values, n, what, default=None):
    """A parameter given as one value for every joint or one per joint -> float array of n (or default)."""
    vals = [float(v) for v in (values or [])]
    if not vals:
        return default
    if len(vals) == 1:
        vals = vals * n
    if len(vals) != n:
        raise ValueError('%s has %d values, want 1 or %d (one per command joint)' % (what, len(vals), n))
    if not all(math.isfinite(v) and v >= 0 for v in vals):
        raise ValueError('%s must be finite and >= 0, got %s' % (what, vals))
    return np.array(vals, dtype=np.float64)


def effort_bounds(action_spec, command_joints, limits=None):
    """(lo, hi) per command joint: the actor's effort_range, tightened to +-limits where given."""
    rng = dict(zip(action_spec['joints'], action_spec['effort_range']))
    lo = np.array([rng[j][0] for j in command_joints], dtype=np.float64)
    hi = np.array([rng[j][1] for j in command_joints], dtype=np.float64)
    if limits is not None:
        lo, hi = np.maximum(lo, -limits), np.minimum(hi, limits)
    return lo, hi


def joint_limits_from_model(model):
    """{joint name: [lo, hi]} of a MuJoCo model's limited hinge and slide joints (rad / m)."""
    import mujoco
    out = {}
    for j in range(model.njnt):
        if model.jnt_limited[j] and int(model.jnt_type[j]) in (int(mujoco.mjtJoint.mjJNT_HINGE),
                                                               int(mujoco.mjtJoint.mjJNT_SLIDE)):
            name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j)
            out[name] = [float(model.jnt_range[j][0]), float(model.jnt_range[j][1])]
    return out


def env_facts(env_id, env_kwargs=None):
    """(control period s, joint limits) of the Gymnasium env an actor was trained on (its manifest's env id and
    kwargs): what the actor expects of the robot when the manifest does not carry it."""
    import gymnasium as gym
    env = gym.make(env_id, **(env_kwargs or {}))
    try:
        u = env.unwrapped
        return float(u.dt), joint_limits_from_model(u.model)
    finally:
        env.close()


class JointGuard:
    """A joint past its range by more than `margin` (in the joint's unit) is a fault."""

    def __init__(self, limits, margin):
        self.joints = sorted(limits)
        self.lo = np.array([limits[j][0] for j in self.joints], dtype=np.float64) - margin
        self.hi = np.array([limits[j][1] for j in self.joints], dtype=np.float64) + margin
        self.margin = float(margin)
        self._index = {}  # tuple of joint_states names -> (positions of guarded joints present, their slots)

    def check(self, names, position):
        """None, or (joint, position, lo, hi) of the first joint out of its guarded range. Joints absent from
        the message are not judged (the observation check reports missing ones)."""
        key = tuple(names)
        idx = self._index.get(key)
        if idx is None:
            where = {n: i for i, n in enumerate(names)}
            have = [k for k, j in enumerate(self.joints) if j in where]
            idx = self._index[key] = (np.array([where[self.joints[k]] for k in have], dtype=np.intp),
                                      np.array(have, dtype=np.intp))
            if len(self._index) > 8:  # a robot sends one layout; keep the cache small whatever comes
                self._index = {key: idx}
        msg_i, guard_i = idx
        if not msg_i.size:
            return None
        q = np.asarray(position, dtype=np.float64)[msg_i]
        bad = (q < self.lo[guard_i]) | (q > self.hi[guard_i])  # NaN is judged by the input checks instead
        if not bad.any():
            return None
        k = int(np.argmax(bad))
        g = guard_i[k]
        return self.joints[g], float(q[k]), float(self.lo[g] + self.margin), float(self.hi[g] - self.margin)


class Supervisor:
    """states: 'inactive' (no commands), 'running' (serving, maybe ramping), 'stopping' (damping),
    'stopped' (the final zero went out; back to running only through activate)."""

    def __init__(self, command_joints, effort_lo, effort_hi, slew_rate=None, ramp_s=0.0, stop='zero', kd=None,
                 damping_s=1.0, guard=None):
        if stop not in STOP_BEHAVIOURS:
            raise ValueError("stop_behaviour must be 'zero' or 'damping', got %r" % stop)
        if ramp_s < 0 or damping_s < 0:
            raise ValueError('ramp_s and damping_s must be >= 0')
        self.command_joints = list(command_joints)
        n = len(self.command_joints)
        self.lo, self.hi = np.asarray(effort_lo, dtype=np.float64), np.asarray(effort_hi, dtype=np.float64)
        self.slew = slew_rate if slew_rate is not None and np.any(slew_rate > 0) else None
        self.ramp_s = float(ramp_s)
        self.stop = stop
        self.kd = np.zeros(n) if kd is None else np.asarray(kd, dtype=np.float64)
        self.damping_s = float(damping_s)
        self.guard = guard
        self.zero = np.zeros(n)
        self.state = 'inactive'
        self.cause = None
        self.ramp_wanted = False     # soft start applies to this activation
        self.ramp_armed = False      # the next served state starts the ramp
        self.ramp_t0 = None          # its stamp (s)
        self.stop_t0 = self.stop_wall0 = None
        self.fault_t0 = None         # stamp of the first bad state of the current run of them
        self.last = None             # (stamp s, effort) last sent, for the slew limit
        self.counts = {k: 0 for k in ('effort_limited', 'slew_limited', 'ramps', 'guard_trips', 'bad_input_damped',
                                      *('stops_' + c for c in STOP_CAUSES))}
        self.events = []             # (kind, line): what the node logs (once per event, not per state)
        self._said = set()           # kinds of per-state events already described
        self._vel_index = {}

    # ----------------------------------------------------------------------------------- transitions
    def activate(self, ramp):
        self.state, self.cause = 'running', None
        self.ramp_wanted = bool(ramp) and self.ramp_s > 0
        self.ramp_armed = self.ramp_wanted
        self.ramp_t0 = None
        self.fault_t0 = None
        self.last = None
        self._said.discard('effort_limited')
        self._said.discard('slew_limited')

    def cancel_ramp(self):
        """No soft start after all (the sim turned out to be lockstep)."""
        self.ramp_wanted = self.ramp_armed = False
        self.ramp_t0 = None

    def watchdog(self, ramp):
        """No states for the watchdog timeout: the node sends zero at once (nothing to damp with); the next
        state soft-starts again. Not a latched stop: serving resumes when data returns."""
        self.counts['stops_watchdog'] += 1
        self.ramp_armed = bool(ramp) and self.ramp_s > 0 and self.state == 'running'
        self.ramp_t0 = None
        self.last = None

    def adopt(self, old):
        """Carry the state of a supervisor built for another command order (efforts restart from zero)."""
        for k in ('state', 'cause', 'ramp_wanted', 'ramp_armed', 'ramp_t0', 'stop_t0', 'stop_wall0', 'counts',
                  '_said'):
            setattr(self, k, getattr(old, k))

    @property
    def stopping(self):
        return self.state == 'stopping'

    def begin_stop(self, cause, wall_now):
        """-> the effort to publish at once (zero), or None when damping will answer the next states."""
        if self.state == 'inactive':  # never activated: nothing to supervise, zero as asked
            return self.zero.copy()
        if self.state in ('stopping', 'stopped') and cause != 'shutdown':
            return None  # stopping already
        self.counts['stops_' + cause] += 1
        self.cause = cause
        if self.stop == 'damping' and self.damping_s > 0 and cause != 'shutdown':
            # shutdown: the process is going, it cannot damp for damping_s: zero at once
            self.state = 'stopping'
            self.stop_t0, self.stop_wall0 = None, wall_now
            self.events.append(('stop', 'stopping (%s): damping -kd*qdot for %.3g s, then zero' % (cause,
                                                                                                  self.damping_s)))
            return None
        self.state = 'stopped'
        self.events.append(('stop', 'stopped (%s): zero effort' % cause))
        return self.zero.copy()

    # ----------------------------------------------------------------------------------- per state
    def _velocity(self, names, velocity):
        key = tuple(names)
        idx = self._vel_index.get(key)
        if idx is None:
            where = {n: i for i, n in enumerate(names)}
            idx = np.array([where.get(j, -1) for j in self.command_joints], dtype=np.intp)
            self._vel_index = {key: idx}
        v = np.zeros(len(self.command_joints))
        have = idx >= 0
        if have.any():
            v[have] = np.asarray(velocity, dtype=np.float64)[idx[have]]
        v[~np.isfinite(v)] = 0.0  # a joint whose velocity is unusable gets no damping (zero)
        return v

    def _damping(self, names, velocity):
        if names is None:
            return self.zero.copy()
        return np.minimum(np.maximum(-self.kd * self._velocity(names, velocity), self.lo), self.hi)

    def stop_command(self, t, wall_now, names, velocity):
        """While stopping: the damping effort for this state, or the final zero once damping_s is over
        (the state becomes 'stopped'). t: the state's stamp (s)."""
        if self.stop_t0 is None:
            self.stop_t0 = t
        if t - self.stop_t0 >= self.damping_s or wall_now - self.stop_wall0 >= self.damping_s:
            return self._finish()
        return self._damping(names, velocity)

    def expire(self, wall_now):
        """Wall-clock end of damping when states stopped coming: the final zero, or None."""
        if self.state == 'stopping' and wall_now - self.stop_wall0 >= self.damping_s:
            return self._finish()
        return None

    def _finish(self):
        self.state = 'stopped'
        self.events.append(('stop', 'stopped (%s): damping over, zero effort' % self.cause))
        return self.zero.copy()

    def bad_input(self, t, names, velocity, fallback):
        """A state the actor could not be given: with stop_behaviour damping and a zero fallback, damping from
        its velocities for damping_s of a run of bad states, then zero; otherwise the core's fallback."""
        if self.stop != 'damping' or fallback is None or fallback.any() or names is None:
            return fallback
        if self.fault_t0 is None:
            self.fault_t0 = t
        if t - self.fault_t0 >= self.damping_s:
            return fallback
        self.counts['bad_input_damped'] += 1
        self._once('bad_input_damped', 'bad input: damping -kd*qdot instead of zero while it lasts (up to %.3g s)'
                   % self.damping_s)
        return self._damping(names, velocity)

    def command(self, effort, t, names=None, position=None):
        """The actor's effort for a state at stamp t (s) -> what may be sent, or None when the joint guard
        tripped (the node then stops: begin_stop('guard'))."""
        self.fault_t0 = None
        if self.guard is not None and names is not None and position is not None:
            hit = self.guard.check(names, position)
            if hit is not None:
                self.counts['guard_trips'] += 1
                self.events.append(('guard', 'joint guard: %s at %.4g is beyond its range [%.4g, %.4g] by more than '
                                    '%.3g' % (hit[0], hit[1], hit[2], hit[3], self.guard.margin)))
                return None
        out = effort
        if self.ramp_armed:
            self.ramp_armed, self.ramp_t0 = False, t
            self.counts['ramps'] += 1
            self.events.append(('ramp', 'soft start: effort ramps from zero over %.3g s' % self.ramp_s))
        if self.ramp_t0 is not None:
            f = (t - self.ramp_t0) / self.ramp_s
            if f >= 1.0:
                self.ramp_t0 = None
            else:
                out = out * max(f, 0.0)
        if (out < self.lo).any() or (out > self.hi).any():
            out = np.minimum(np.maximum(out, self.lo), self.hi)
            self.counts['effort_limited'] += 1
            self._once('effort_limited', 'effort limited to [%s, %s]' % (self.lo.tolist(), self.hi.tolist()))
        if self.slew is not None:
            prev_t, prev = self.last if self.last is not None else (t, self.zero)
            step = self.slew * max(t - prev_t, 0.0)
            lo, hi = prev - step, prev + step
            if (out < lo).any() or (out > hi).any():
                out = np.minimum(np.maximum(out, lo), hi)
                self.counts['slew_limited'] += 1
                self._once('slew_limited', 'effort slew-rate limited to %s per s' % self.slew.tolist())
        self.last = (t, out)
        return out

    def _once(self, kind, line):
        if kind not in self._said:
            self._said.add(kind)
            self.events.append((kind, line + ' (logged once; counted on /diagnostics)'))
