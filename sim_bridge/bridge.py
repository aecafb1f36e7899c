"""The simulator side of the sim_bridge node: stepping, episodes, seeds, command validation. No ROS here.

`Sim` wraps either a Gymnasium MuJoCo env (so reward, termination and truncation are exactly Gymnasium's)
or a plain MJCF model (no reward; episodes end only at `max_episode_steps`). `Bridge` adds what the node
needs on top: episode/step/transition counters, a monotonic sim clock, per-episode seeds and the checks a
command goes through before it may touch the physics. The rclpy node (detctl_ros/sim_bridge_node.py)
only moves numbers between these objects and messages.
"""
from __future__ import annotations

import math
import time

import numpy as np

from sim_bridge import spec as S


def episode_seed(seed: int, episode: int) -> int:
    """Seed for episode k: `seed` itself for episode 0 (so `env.reset(seed=seed)` reproduces the first
    episode), then a SeedSequence mix of (seed, k) so that bridges started with seeds s and s+1 never share
    episodes (a plain `seed + k` would)."""
    if episode == 0:
        return int(seed)
    return int(np.random.SeedSequence([int(seed) & 0xFFFFFFFF, int(episode)]).generate_state(1)[0] >> 1)


class Sim:
    """One MuJoCo simulation behind a Gymnasium-like reset/step interface plus joint/base readers."""

    def __init__(self, env_id: str = '', model_path: str = '', env_kwargs: dict | None = None,
                 control_period: float = 0.0, max_episode_steps: int = 0):
        import mujoco
        self._mujoco = mujoco
        if bool(env_id) == bool(model_path):
            raise S.SpecError('give exactly one of env (a Gymnasium id) or model (an MJCF file)')
        self.env = None
        if env_id:
            import gymnasium as gym
            kwargs = dict(env_kwargs or {})
            if max_episode_steps > 0:
                kwargs['max_episode_steps'] = int(max_episode_steps)
            try:
                self.env = gym.make(env_id, **kwargs)
            except Exception as e:  # unknown id, bad kwargs, missing asset
                raise S.SpecError(f'cannot make Gymnasium env {env_id!r} with {env_kwargs}: {e}') from e
            u = self.env.unwrapped
            if not hasattr(u, 'model') or not hasattr(u, 'data'):
                raise S.SpecError(f'{env_id!r} is not a MuJoCo env')
            self.model, self.data = u.model, u.data
            self.spec = S.env_spec_from_env(self.env)
            self.dt = float(u.dt)
            self.name = env_id
            self.max_episode_steps = self.env.spec.max_episode_steps if self.env.spec else None
        else:
            self.model = S.load_model_file(model_path)
            self.data = mujoco.MjData(self.model)
            self.spec = S.model_spec(self.model)
            ts = float(self.model.opt.timestep)
            self.n_substeps = max(1, int(round((control_period or ts) / ts)))
            self.dt = self.n_substeps * ts
            self.name = model_path
            self.max_episode_steps = int(max_episode_steps) or None
            self._t = 0
        m = self.model
        self.action_map = S.ActionMap(self.spec['action_spec'])
        self.observation_spec = self.spec['observation_spec']
        self.joints = S.one_dof_joints(m)
        self.joint_names = [S.joint_name(m, j) for j in self.joints]
        self._qadr = np.array([m.jnt_qposadr[j] for j in self.joints], dtype=np.int64)
        self._vadr = np.array([m.jnt_dofadr[j] for j in self.joints], dtype=np.int64)
        fj = S.free_joint(m)
        self.has_base = fj is not None
        if self.has_base:
            self._base_q = slice(int(m.jnt_qposadr[fj]), int(m.jnt_qposadr[fj]) + 7)
            self._base_v = slice(int(m.jnt_dofadr[fj]), int(m.jnt_dofadr[fj]) + 6)
        self.nu = int(m.nu)

    def _model_obs(self):
        return np.concatenate([self.data.qpos, self.data.qvel])

    def reset(self, seed: int) -> np.ndarray:
        if self.env is not None:
            obs, _ = self.env.reset(seed=int(seed))
            return np.asarray(obs, dtype=np.float64)
        self._mujoco.mj_resetData(self.model, self.data)
        if self.model.nkey > 0:
            self._mujoco.mj_resetDataKeyframe(self.model, self.data, 0)
        self._mujoco.mj_forward(self.model, self.data)
        self._t = 0
        return self._model_obs()

    def step(self, ctrl: np.ndarray):
        """Apply ctrl for one control period -> (next_obs, reward, terminated, truncated)."""
        if self.env is not None:
            obs, reward, terminated, truncated, _ = self.env.step(ctrl)
            return np.asarray(obs, dtype=np.float64), float(reward), bool(terminated), bool(truncated)
        self.data.ctrl[:] = ctrl
        self._mujoco.mj_step(self.model, self.data, nstep=self.n_substeps)
        self._t += 1
        truncated = self.max_episode_steps is not None and self._t >= self.max_episode_steps
        return self._model_obs(), 0.0, False, bool(truncated)

    def read_joints(self):
        """(position, velocity, effort) of the 1-DoF joints in model order; effort = actuator force on it."""
        d = self.data
        return d.qpos[self._qadr], d.qvel[self._vadr], d.qfrc_actuator[self._vadr]

    def read_base(self):
        """Free-joint odom fields (see spec.odom_from_free_joint), or None without a floating base."""
        if not self.has_base:
            return None
        return S.odom_from_free_joint(self.data.qpos[self._base_q], self.data.qvel[self._base_v])

    def close(self):
        if self.env is not None:
            self.env.close()


class Throttle:
    """Per-key log throttle: `ready(key)` is true at most once per `period` seconds (wall clock)."""

    def __init__(self, period: float = 1.0):
        self.period = period
        self._last = {}
        self.suppressed = {}

    def ready(self, key) -> bool:
        now = time.monotonic()
        if now - self._last.get(key, -math.inf) >= self.period:
            self._last[key] = now
            return True
        self.suppressed[key] = self.suppressed.get(key, 0) + 1
        return False

    def take_suppressed(self, key) -> int:
        return self.suppressed.pop(key, 0)


# every reason a command can be refused (the names are the counter names on /diagnostics)
REJECT_REASONS = ('empty', 'wrong_length', 'non_finite', 'absurd_magnitude', 'before_first_state',
                  'burst', 'while_paused_extra', 'episode_over', 'stale_resend')

# A lockstep answer sent again (policy_node: the bridge kept republishing the state, so the first copy was
# lost) names the state it answers: layout.dim[0].label = 'answers_stamp_ns:<stamp in ns>'. A first answer
# carries no label (any forward_command_controller-style publisher works); a resend that arrives after the
# bridge moved on must not be taken as the answer to the next state.
ANSWERS_LABEL = 'answers_stamp_ns:'
# A policy's last command as it stops (deactivated, shutting down): zero effort, labelled so. In lockstep it
# usually comes after the policy already answered the current state; it is then noted, not refused as a burst
# (the lockstep sim holds where it is either way).
STOP_LABEL = 'stop'


def answered_stamp(label: str):
    """The state stamp (ns) a resent command names, or None for a plain command."""
    if not label.startswith(ANSWERS_LABEL):
        return None
    try:
        return int(label[len(ANSWERS_LABEL):])
    except ValueError:
        return -1  # malformed: answers no state


class Bridge:
    """Episode bookkeeping + command checks around a Sim. The node publishes what this returns."""

    def __init__(self, sim: Sim, seed: int = 0, command_joints=None, max_effort_factor: float = 10.0,
                 absurd_effort: float = 1e6):
        self.sim = sim
        self.seed = int(seed)
        self.dt_ns = int(round(sim.dt * 1e9))
        amap = sim.action_map
        joints = list(command_joints) if command_joints else list(amap.joints)
        if sorted(joints) != sorted(amap.joints):
            raise S.SpecError(f'joints parameter {joints} is not a permutation of the actuated joints '
                              f'{amap.joints}')
        self.command_joints = joints
        # command index i -> actuator index
        self._perm = np.array([joints.index(j) for j in amap.joints], dtype=np.int64)
        self._identity = bool(np.all(self._perm == np.arange(len(joints))))
        lim = np.maximum(np.abs(amap.effort_lo), np.abs(amap.effort_hi))
        # beyond this a command is not "a bit over the limit, clamp it" but garbage: refuse it
        self.absurd_limit = np.where(np.isfinite(lim), lim * max_effort_factor, absurd_effort)[self._perm.argsort()]
        self.zero_ctrl = amap.effort_to_ctrl(np.zeros(len(joints)))
        self.counters = {r: 0 for r in REJECT_REASONS}
        self.counters.update(commands_received=0, commands_applied=0, commands_clamped=0, steps=0,
                             episodes=0, resets_during_episode=0, lockstep_timeouts=0, command_timeouts=0,
                             stop_commands=0, republished=0, period_overruns=0, steps_dropped=0)
        self.episode = -1
        self.stamp_ns = 0
        self.index = 0  # transitions published so far (all episodes): gap detection for consumers
        self.step_in_episode = 0
        self.episode_return = 0.0
        self.episode_first_index = 0
        self.episode_start_wall = None   # the first command of the episode (not its reset: a policy may start late)
        self.current_seed = None
        self.obs = None
        self.done = False  # current episode ended (terminal state published, not yet reset)

    # ------------------------------------------------------------------------- commands
    def check_command(self, data):
        """Effort list in command-joint order -> (ctrl array in actuator order, None) or (None, reason)."""
        n = len(data)
        if n == 0:
            return None, 'empty'
        if n != len(self.command_joints):
            return None, 'wrong_length'
        eff = np.asarray(data, dtype=np.float64)
        if not (np.abs(eff) <= self.absurd_limit).all():  # one test for the common path: NaN fails <= too
            return None, ('non_finite' if not np.isfinite(eff).all() else 'absurd_magnitude')
        if not self._identity:
            eff = eff[self._perm]
        amap = self.sim.action_map
        ctrl = amap.effort_to_ctrl(eff)
        if ((ctrl == amap.ctrl_lo) | (ctrl == amap.ctrl_hi)).any():
            self.counters['commands_clamped'] += 1  # at a bound: clamped (or exactly on it)
        return ctrl, None

    def describe_reject(self, reason, data):
        n = len(data)
        want = len(self.command_joints)
        return {
            'empty': f'empty effort command (want {want} efforts for {self.command_joints})',
            'wrong_length': f'effort command has {n} values, want {want} for {self.command_joints}',
            'non_finite': 'effort command contains NaN or Inf',
            'absurd_magnitude': (f'effort command magnitude beyond {self.absurd_limit.tolist()} '
                                 '(max_effort_factor x effort limit)'),
            'before_first_state': 'effort command before the first state was published',
            'burst': 'more than one effort command for one lockstep state; only the first is applied',
            'while_paused_extra': 'extra effort command while paused; the first one waits for resume',
            'episode_over': 'effort command after the episode ended (auto_reset is off; call reset)',
            'stale_resend': 'a resent answer to an earlier state (its answers_stamp_ns is not the current state)',
        }[reason]

    # ------------------------------------------------------------------------- episodes
    def start_episode(self):
        """Reset into the next episode (reseeded from seed + episode count). Returns its first obs."""
        self.episode += 1
        self.current_seed = episode_seed(self.seed, self.episode)
        self.obs = self.sim.reset(self.current_seed)
        if self.episode > 0:
            self.stamp_ns += self.dt_ns  # the reset state gets its own, later stamp (consumers key on it)
        self.step_in_episode = 0
        self.episode_return = 0.0
        self.episode_first_index = self.index
        self.episode_start_wall = None
        self.done = False
        self.counters['episodes'] += 1
        return self.obs

    def step(self, ctrl):
        """Advance one control period with ctrl -> transition dict (obs, action, reward, next_obs, ...)."""
        obs = self.obs
        if self.episode_start_wall is None:
            self.episode_start_wall = time.monotonic()
        next_obs, reward, terminated, truncated = self.sim.step(ctrl)
        self.stamp_ns += self.dt_ns
        tr = {'obs': obs, 'action': ctrl, 'reward': reward, 'next_obs': next_obs,
              'terminated': terminated, 'truncated': truncated, 'episode': self.episode,
              'step': self.step_in_episode, 'index': self.index, 'stamp_ns': self.stamp_ns}
        self.obs = next_obs
        self.step_in_episode += 1
        self.index += 1
        self.episode_return += reward
        self.counters['steps'] += 1
        self.counters['commands_applied'] += 1
        self.done = terminated or truncated
        return tr

    def episode_summary(self, reason, terminated=False, truncated=False):
        return {'episode': self.episode, 'return': self.episode_return, 'length': self.step_in_episode,
                'terminated': bool(terminated), 'truncated': bool(truncated), 'reason': reason,
                'seed': self.current_seed, 'first_index': self.episode_first_index,
                'end_index': self.index, 'stamp_ns': self.stamp_ns,
                # wall-clock seconds from the episode's first command to now: the loop rate as the simulator saw it
                'wall_s': round(time.monotonic() - self.episode_start_wall, 6) if self.episode_start_wall else 0.0}

    @property
    def stamp(self):
        """(sec, nanosec) of the current state's sim time."""
        return divmod(self.stamp_ns, 1_000_000_000)
