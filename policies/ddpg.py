"""DDPG with every trick as its own flag; TD3 is this file with twin + smoothing + delay + soft tau on.

Flags (DDPGConfig below; the target maths in policies/td_targets.py):
  target_sync: hard | soft      hard copies targets every `hard_sync_every` critic updates (the seed's C);
                                soft does Polyak averaging with `tau` each actor update (TD3 paper).
  critic_weight_decay           L2 on critic weights via Adam's weight_decay (the seed sweeps 2e-4..5e-3).
  target_smoothing              a' = clip(mu'(s') + clip(N(0, smoothing_noise), +-smoothing_clip), low, high).
  policy_delay                  actor (and soft target) updated every d critic updates.
  actor_anchor                  fine-tuning (init_from): actor loss -Q1 / mean|Q1| + beta mean((mu - mu0)^2 / scale^2),
                                mu0 the starting actor, frozen (TD3+BC's form, with the start in place of the data);
                                beta falls linearly to 0 over actor_anchor_updates actor updates where that is > 0.
  twin_critics                  clipped double-Q: y = r + gamma (1 - done) min(Q1', Q2').
  train_every / gradient_steps  the seed's "skip frame": train every k env steps, g updates each time.
"""
import copy
import dataclasses
import json
import os
import sys
import time
import typing

import numpy as np
import torch
import torch.nn.functional as F
from safetensors.torch import load_file, save_file

from policies import checkpoint as ckpt
from policies import stop_signal
from policies.actor import DeterministicActor
from policies.buffers import ReplayBuffer
from policies.config import ConfigError, option
from policies.cpu import cpu_has_fast_bf16, flush_denormals, set_training_threads, warn_slow_bf16
from policies.action_history import history_steps, observation_steps, widen_inputs, with_memory
from policies.envs import (ContinuousControlOptions, env_spec_for, make_env, make_eval_env,  # noqa: F401 -- make_eval_env: the module's interface
                           make_training_env)
from policies.evaluate import evaluate
from policies.logger import RunLogger
from policies.networks import Actor, Critic, actor_spec, critic_spec
from policies.schedules import linear_schedule
from policies.td_targets import hard_update, smoothed_action, soft_update, td_target  # the trick definitions


FAST_PATHS = ('auto', 'off', 'bf16', 'fp32')


@dataclasses.dataclass
class DDPGConfig(ContinuousControlOptions):
    """DDPG / TD3 settings. The defaults are TD3's (Fujimoto et al. 2018); configs/ddpg/default.yaml sets the
    seed report's DDPG (single critic, hard sync, no smoothing, no delay) over them."""
    learning_starts: int = option(25_000, 'uniform random actions before learning')
    buffer_size: int = option(1_000_000, 'replay capacity in transitions')
    batch_size: int = option(256, 'transitions per update')
    gamma: float = option(0.99, 'discount')
    hidden: list = option([400, 300], 'hidden layer widths of actor and critics')
    actor_lr: float = option(3e-4, 'Adam learning rate of the actor')
    critic_lr: float = option(3e-4, 'Adam learning rate of the critics')
    critic_weight_decay: float = option(0.0, 'L2 on critic weights (Adam weight_decay)')
    noise_start: float = option(0.1, 'Gaussian exploration sigma at the start, in half action ranges')
    noise_end: float = option(0.1, 'exploration sigma after the anneal')
    noise_anneal_steps: int = option(0, 'env steps of the linear anneal (0: noise_end throughout)')
    target_sync: str = option('soft', 'soft: Polyak averaging with tau; hard: copy every hard_sync_every',
                              choices=('soft', 'hard'))
    tau: float = option(0.005, 'Polyak rate of soft target updates')
    hard_sync_every: int = option(50, 'C: critic updates between hard target copies')
    twin_critics: bool = option(True, 'clipped double-Q: the target takes the min of two critics')
    target_smoothing: bool = option(True, 'clipped Gaussian noise on the target action')
    smoothing_noise: float = option(0.2, 'target smoothing sigma, in half action ranges')
    smoothing_clip: float = option(0.5, 'bound on the smoothing noise, in half action ranges')
    policy_delay: int = option(2, 'critic updates per actor (and soft target) update')
    critic_warmup: int = option(0, 'critic updates before the actor is first updated (its soft targets follow '
                                   'meanwhile): required > 0 to start from an actor-only init_from')
    actor_anchor: float = option(0.0, "beta: with init_from, pull the actor towards the starting one's actions "
                                      '(0: the plain TD3 actor loss)')
    actor_anchor_updates: int = option(0, 'actor updates over which actor_anchor falls linearly to 0 (0: it '
                                          'stays)')
    train_every: int = option(1, "the seed's skip frame: train every k env steps")
    gradient_steps: int = option(1, 'updates each time it trains')
    save_replay: bool = option(True, 'keep the replay in resumable checkpoints')
    keep_best: bool = option(True, 'run_dir/best: actor-only checkpoint of the best evaluation')
    fast_path: str = option('auto', 'update implementation (policies/fast_update.py): auto = bf16 on bf16 CPUs for '
                                    '>=128-unit nets, fp32-fused elsewhere; off = the plain autograd update',
                            choices=FAST_PATHS)
    pause_at: int = option(0, '>0: stop resumable at the first episode end at or after this env step')
    init_from: typing.Optional[str] = option(
        None, "checkpoint whose actor, critics and targets a new run starts from (fine-tuning, e.g. a nominal "
              "actor under randomize): fresh optimisers and replay, step 0, its first learning_starts steps "
              "acted by that actor with exploration noise; a source reading fewer past commands or observations "
              "(action_history, observation_history) gets zero weights on the new inputs; ignored on --resume")


CONFIG = DDPGConfig


def resolve_fast_path(mode, hidden):
    """`fast_path` config -> 'off' | 'fp32' | 'bf16'. auto: bf16 where the CPU multiplies bf16 in hardware and the
    layers are big enough for it to pay (>= 128 units), fp32-fused otherwise (small nets too: their update is
    per-op overhead, which the fused path removes)."""
    mode = {False: 'off', True: 'auto'}.get(mode, mode)  # YAML reads a bare `off` as false
    if mode not in FAST_PATHS:
        raise ValueError('fast_path must be one of %s, got %r' % ('|'.join(FAST_PATHS), mode))
    if mode == 'bf16':
        warn_slow_bf16('fast_path: bf16')
    if mode != 'auto':
        return mode
    return 'bf16' if min(int(h) for h in hidden) >= 128 and cpu_has_fast_bf16() else 'fp32'


def logged_losses(last):
    """An update's `last` tensors (DDPG, TD7) as logging scalars; .item() only here, so updates never sync.
    A snapshot first: trainer_node reads them from its executor while the learner thread's update may still be
    adding keys (its first actor step)."""
    out = {k: float(v.detach().mean()) for k, v in dict(last).items()}
    out['q_mean'] = out.pop('q1', float('nan'))
    return out


def print_update_path(algo, resolved, configured):
    """The line `detctl train` starts with: which update implementation `fast_path` resolved to."""
    what = {'off': 'plain fp32 autograd', 'fp32': 'fast fp32', 'bf16': 'fast bf16 matmuls, fp32 masters'}[resolved]
    print('[detctl] %s update: %s (fast_path=%s; off = plain autograd)' % (algo, what, configured), file=sys.stderr)


class DDPG:
    """Networks, optimisers and the update step. The env loop lives in `train` below."""

    def __init__(self, obs_dim, act_dim, low, high, cfg):
        self.cfg = cfg
        hidden = cfg['hidden']
        self.low = torch.as_tensor(low, dtype=torch.float32)
        self.high = torch.as_tensor(high, dtype=torch.float32)
        self.scale = (self.high - self.low) / 2
        self.actor = Actor(obs_dim, act_dim, hidden, low, high)
        self.critic1 = Critic(obs_dim, act_dim, hidden)
        self.critic2 = Critic(obs_dim, act_dim, hidden) if cfg['twin_critics'] else None
        self.actor_target = copy.deepcopy(self.actor)
        # the starting actor the fine-tune is anchored to (loaded with it by init_networks), never trained
        self.anchor = copy.deepcopy(self.actor).requires_grad_(False) if cfg['actor_anchor'] > 0 else None
        self.critic1_target = copy.deepcopy(self.critic1)
        self.critic2_target = copy.deepcopy(self.critic2) if self.critic2 is not None else None
        for net in self.targets():
            net.requires_grad_(False)
        critic_params = list(self.critic1.parameters())
        if self.critic2 is not None:
            critic_params += list(self.critic2.parameters())
        self.fast_path = resolve_fast_path(cfg['fast_path'], hidden)
        # Same Adam either way; the fast path runs it as one fused kernel per optimiser.
        self.opt_impl = {'fused': True} if self.fast_path != 'off' else {'foreach': True}
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=cfg['actor_lr'], **self.opt_impl)
        self.critic_opt = torch.optim.Adam(critic_params, lr=cfg['critic_lr'],
                                           weight_decay=cfg['critic_weight_decay'], **self.opt_impl)
        self.critic_updates = 0
        self.actor_updates = 0
        self.last = {}
        self.fast = None
        if self.fast_path != 'off':
            from policies.fast_update import FastUpdate
            self.fast = FastUpdate(self, self.fast_path)
        # Exploration reads the live actor through the served numpy forward (its arrays share the parameters'
        # memory, which the updates change in place): ~10x cheaper than a batch-1 torch forward. Built after
        # FastUpdate, which re-points the parameters into its stacked tensors.
        self.policy = DeterministicActor(self.actor)

    def targets(self):
        return [n for n in (self.actor_target, self.critic1_target, self.critic2_target) if n is not None]

    def online_pairs(self):
        pairs = [(self.actor_target, self.actor), (self.critic1_target, self.critic1)]
        if self.critic2 is not None:
            pairs.append((self.critic2_target, self.critic2))
        return pairs

    @flush_denormals()
    def update(self, batch):
        if self.fast is not None:  # same update, hand-fused (policies/fast_update.py)
            return self.fast.update(batch)
        cfg = self.cfg
        obs, act, rew, next_obs, done = (batch[k] for k in ReplayBuffer.FIELDS)

        # Critic: regress Q(s, a) onto the (smoothed, clipped double-Q) target.
        with torch.no_grad():
            next_act = self.actor_target(next_obs)
            if cfg['target_smoothing']:
                noise = torch.randn_like(next_act) * (cfg['smoothing_noise'] * self.scale)
                next_act = smoothed_action(next_act, noise, cfg['smoothing_clip'] * self.scale, self.low, self.high)
            q1_next = self.critic1_target(next_obs, next_act)
            q2_next = self.critic2_target(next_obs, next_act) if self.critic2 is not None else None
            y = td_target(rew, done, cfg['gamma'], q1_next, q2_next)
        q1 = self.critic1(obs, act)
        critic_loss = F.mse_loss(q1, y)
        if self.critic2 is not None:
            critic_loss = critic_loss + F.mse_loss(self.critic2(obs, act), y)
        self.critic_opt.zero_grad(set_to_none=True)
        critic_loss.backward()
        self.critic_opt.step()
        self.critic_updates += 1

        # Actor: ascend Q1(s, mu(s)), every `policy_delay` critic updates once the critic warm-up is over.
        if self.critic_updates % cfg['policy_delay'] == 0:
            if self.critic_updates > cfg['critic_warmup']:
                pi = self.actor(obs)
                q = self.critic1(obs, pi)
                if self.anchor is None:
                    actor_loss = -q.mean()
                else:
                    with torch.no_grad():
                        pi0 = self.anchor(obs)
                    actor_loss = (-q.mean() / q.abs().mean().detach()
                                  + self.anchor_weight() * F.mse_loss(pi / self.scale, pi0 / self.scale))
                self.actor_opt.zero_grad(set_to_none=True)
                actor_loss.backward()
                self.actor_opt.step()
                self.actor_updates += 1
                self.last['actor_loss'] = actor_loss
            if cfg['target_sync'] == 'soft':
                for t, s in self.online_pairs():
                    soft_update(t, s, cfg['tau'])
        if cfg['target_sync'] == 'hard' and self.critic_updates % cfg['hard_sync_every'] == 0:
            for t, s in self.online_pairs():
                hard_update(t, s)
        self.last['critic_loss'] = critic_loss
        self.last['q1'] = q1

    def anchor_weight(self):
        """actor_anchor's beta for the next actor update: constant, or falling to 0 over actor_anchor_updates."""
        beta, span = self.cfg['actor_anchor'], self.cfg['actor_anchor_updates']
        return beta * max(0.0, 1.0 - self.actor_updates / span) if span > 0 else beta

    def losses(self):
        return logged_losses(self.last)

    def act(self, obs):
        """The current actor's deterministic action (float64), as `detctl eval` would compute it."""
        return self.policy.act(obs)

    # ---- checkpoint tensors ----
    def modules(self):
        mods = {'actor': self.actor, 'critic1': self.critic1, 'actor_target': self.actor_target,
                'critic1_target': self.critic1_target}
        if self.critic2 is not None:
            mods.update(critic2=self.critic2, critic2_target=self.critic2_target)
        if self.anchor is not None:
            mods['actor_anchor'] = self.anchor
        return mods

    def tensors(self):
        out = {}
        for name, m in self.modules().items():
            out.update(ckpt.state_dict_prefixed(name, m))
        # fp32 copies: the fast path's parameters are views into stacked tensors, which safetensors refuses
        return {k: v.detach().clone() for k, v in out.items()}

    def optimizers(self):
        return (('actor_opt', self.actor_opt), ('critic_opt', self.critic_opt))

    def optimizer_tensors(self):
        """Adam state as flat tensors + JSON-able scalars (no pickle)."""
        tensors, meta = {}, {}
        for oname, opt in self.optimizers():
            t, meta[oname] = ckpt.optimizer_state(opt, oname)
            tensors.update(t)
        return tensors, meta

    def load_optimizer_tensors(self, tensors, meta):
        for oname, opt in self.optimizers():   # keeps this agent's Adam implementation, whoever saved it
            ckpt.load_optimizer_state(opt, oname, tensors, meta[oname])

    def load_tensors(self, tensors, source):
        for name, m in self.modules().items():
            ckpt.load_module_from(tensors, name, m, source)
        if self.fast is not None:
            self.fast.invalidate()


def save(path, agent, cfg, spec, step, episode, np_rng, env, buffer=None, eval_result=None, extra_files=None,
         wall_s=None):
    """Checkpoint: serving weights + manifest; plus resume state (optimisers, RNGs, counters, replay).

    env may be None (online learning: no env RNG to keep); extra_files (name -> bytes | callable(path)) are
    added to the checkpoint and hashed in the manifest like the other resume files."""
    opt_tensors, opt_meta = agent.optimizer_tensors()
    state_tensors = dict(opt_tensors)
    state_tensors.update(ckpt.rng_state_tensors(np_rng, env))
    extra = {
        'train_state.safetensors': lambda p: save_file({k: v.contiguous() for k, v in state_tensors.items()}, p),
        'train_state.json': json.dumps({'step': step, 'episode': episode, 'optim': opt_meta,
                                        'critic_updates': agent.critic_updates,
                                        'actor_updates': agent.actor_updates, 'wall_s': wall_s}).encode(),
    }
    if buffer is not None:
        extra['replay.npz'] = buffer.save
    extra.update(extra_files or {})
    return ckpt.save_checkpoint(path, agent.tensors(), _manifest(agent, cfg, spec, step, episode, eval_result), extra)


def _manifest(agent, cfg, spec, step, episode, eval_result, actor_only=False):
    obs_dim = agent.actor.net[0].in_features
    act_dim = agent.actor.action_scale.numel()
    networks = {'actor': actor_spec(obs_dim, act_dim, cfg['hidden'], agent.low.tolist(), agent.high.tolist())}
    if not actor_only:
        networks['critic1'] = critic_spec(obs_dim, act_dim, cfg['hidden'])
        if agent.critic2 is not None:
            networks['critic2'] = critic_spec(obs_dim, act_dim, cfg['hidden'])
    return ckpt.manifest(cfg, networks, spec['observation_spec'], spec['action_spec'], step, episode,
                         agent.critic_updates, eval_result, {'network': 'actor', 'dtype': 'float32'},
                         resumable=not actor_only)


def save_best(path, agent, cfg, spec, step, episode, eval_result):
    """Actor-only checkpoint of the best evaluation so far (what SB3's EvalCallback calls best_model): TD3's
    evaluations swing by thousands between neighbouring evals on Hopper, so the last one is not the one to
    ship. Small (no critics, optimiser or replay) and servable as any checkpoint."""
    tensors = {k: v.detach().clone() for k, v in ckpt.state_dict_prefixed('actor', agent.actor).items()}
    return ckpt.save_checkpoint(path, tensors, _manifest(agent, cfg, spec, step, episode, eval_result, True))


def best_eval_mean(path):
    """Mean return recorded in an existing best checkpoint (so a resumed run only replaces a better one)."""
    try:
        return float(ckpt.load_manifest(path)['eval']['mean'])
    except (ckpt.CheckpointError, KeyError, TypeError, ValueError):
        return -float('inf')


def restore(path, agent, buffer=None):
    """Load weights, optimiser state, counters, torch RNG (and replay, if saved) from checkpoint `path`.

    Returns (train_state dict, state tensors) so callers can restore their own RNGs / counters."""
    tensors, manifest = ckpt.load_checkpoint(path)
    agent.load_tensors(tensors, path)
    state = json.loads(open(ckpt.check_file(path, 'train_state.json', manifest)).read())
    st = load_file(ckpt.check_file(path, 'train_state.safetensors', manifest))
    agent.load_optimizer_tensors(st, state['optim'])
    agent.critic_updates, agent.actor_updates = state['critic_updates'], state['actor_updates']
    torch.set_rng_state(st['torch_rng'])
    if buffer is not None and 'replay.npz' in (manifest.get('files') or {}):
        buffer.load(ckpt.check_file(path, 'replay.npz', manifest))
    return state, st


def start_checkpoint(path, cfg, algos, critic_tensor, actor_only=''):
    """The checkpoint `init_from` names, checked for a run of config `cfg`: one of `algos`, trained on the same
    env, holding the critics (`critic_tensor` among its tensors: a periodic, stopped or final checkpoint, not an
    actor-only `best` or shipped actor; `actor_only`: the setting that admits one, empty where none does) and
    reading at most the run's action_history and observation_history. Returns (tensors, manifest, its past
    commands, its past observations); raises CheckpointError naming init_from."""
    def refuse(why):
        raise ckpt.CheckpointError('init_from %s: %s' % (path, why))
    try:
        tensors, manifest = ckpt.load_checkpoint(path)
        had, seen = history_steps(manifest), observation_steps(manifest)
    except (ckpt.CheckpointError, ValueError) as e:
        refuse(str(e))
    if manifest.get('algo') not in algos:
        refuse('a %s checkpoint; a %s run starts only from %s networks' % (
            manifest.get('algo'), cfg['algo'], ' / '.join(algos)))
    if manifest.get('env_id') != cfg['env_id']:
        refuse('trained on %s, this run is on %s' % (manifest.get('env_id'), cfg['env_id']))
    if critic_tensor not in tensors and not (actor_only and cfg.get(actor_only)):
        refuse('an actor only (a best or shipped checkpoint); starting needs the critics too: give a periodic, '
               'stopped-* or final checkpoint' + (', or %s > 0 to train fresh critics first' % actor_only
                                                  if actor_only else ''))
    for key, n, what in (('action_history', had, 'commands'), ('observation_history', seen, 'observations')):
        if n > int(cfg[key]):
            refuse('reads %d past %s, this run only %d (%s)' % (n, what, cfg[key], key))
    return tensors, manifest, had, seen


def check_start_inputs(path, source_inputs, run_inputs, act_dim, had, seen, cfg):
    """The env observation's size of a run reading `run_inputs` values, checked against a source reading
    `source_inputs` with `had` past commands and `seen` past observations."""
    wants, sees = int(cfg['action_history']), int(cfg['observation_history'])
    obs_dim = (run_inputs - wants * act_dim) // (1 + sees)
    if source_inputs != obs_dim * (1 + seen) + had * act_dim:
        raise ckpt.CheckpointError('init_from %s: its actor reads %d inputs (%d past commands, %d past '
                                   'observations), this run %d (%d, %d)' % (path, source_inputs, had, seen,
                                                                             run_inputs, wants, sees))
    return obs_dim


def init_networks(path, agent, cfg):
    """Start `agent` from checkpoint `path`'s networks (actor, critics and their targets), nothing else: its
    optimisers, counters and replay stay fresh. The checkpoint (`start_checkpoint`) must be a ddpg / td3 one
    with the same critic count (twin_critics) and match the run's sizes and hidden widths; one reading fewer
    past commands or observations is widened with zero weights. An actor-only one (with `critic_warmup` > 0)
    gives the actor and its target; the critics stay freshly initialised."""
    tensors, manifest, had, seen = start_checkpoint(path, cfg, ('ddpg', 'td3'), 'critic1.net.0.weight',
                                                    actor_only='critic_warmup')
    has_critics = 'critic1.net.0.weight' in tensors
    if has_critics and ('critic2.net.0.weight' in tensors) != bool(cfg['twin_critics']):
        raise ckpt.CheckpointError('init_from %s: %s, this run twin_critics=%s' % (
            path, 'two critics' if 'critic2.net.0.weight' in tensors else 'one critic', cfg['twin_critics']))
    act_dim = agent.actor.action_scale.numel()
    obs_dim = check_start_inputs(path, int(tensors['actor.net.0.weight'].shape[1]), agent.actor.net[0].in_features,
                                 act_dim, had, seen, cfg)
    tensors = widen_for_history(tensors, act_dim, had, int(cfg['action_history']), obs_dim, seen,
                                int(cfg['observation_history']))
    # the source's networks over the agent's own (an actor-only source leaves the fresh critics); its actor is
    # the actor target of an actor-only start and the anchor of an anchored one
    loaded = dict(tensors) if has_critics else dict(agent.tensors(), **tensors)
    copies_of_actor = [] if has_critics else ['actor_target']
    if agent.anchor is not None:
        copies_of_actor.append('actor_anchor')
    actor = {k[len('actor.'):]: v for k, v in tensors.items() if k.startswith('actor.')}
    for name in copies_of_actor:
        loaded.update({'%s.%s' % (name, k): v for k, v in actor.items()})
    agent.load_tensors(loaded, 'init_from %s' % path)
    return manifest


def widen_for_history(tensors, act_dim, had, wants, obs_dim=0, seen=0, sees=0):
    """DDPG / TD3 networks that read `had` past commands and `seen` past observations, given inputs for `wants`
    and `sees` (`widen_inputs` on each first layer; a critic's scored action follows the observation part)."""
    out = dict(tensors)
    for name, w in tensors.items():
        if name.endswith('.net.0.weight'):
            out[name] = widen_inputs(w, 1, act_dim, had, wants, obs_dim, seen, sees,
                                     then=act_dim if name.startswith('critic') else 0)
    return out


def load_policy(path):
    from policies.actor import load_actor
    return load_actor(path)


def train(cfg, on_step=None):
    """Offline training loop. Periodic checkpoints land at episode boundaries so resume is exact.

    `pause_at` > 0: stop at the first episode end at or after that env step, leaving a resumable
    checkpoints/latest (and no final eval), so long runs can share a machine in chunks; a SIGTERM/SIGINT
    under policies.stop_signal (as `detctl train` runs it) stops the same way.
    `on_step(step, agent)`, if given, is called after every env step (benchmarks time the loop with it)."""
    set_training_threads(cfg['threads'])
    seed = int(cfg['seed'])
    run_dir = cfg['run_dir']
    env = make_training_env(cfg)  # randomised, with the action / observation history: the training env only
    eval_env = make_env(cfg['env_id'], cfg['env_kwargs'])
    spec = env_spec_for(cfg['env_id'], cfg['env_kwargs'], env)
    obs_dim = int(np.prod(env.observation_space.shape))
    act_dim = int(np.prod(env.action_space.shape))
    low, high = env.action_space.low.astype(np.float64), env.action_space.high.astype(np.float64)

    if cfg['actor_anchor'] > 0 and not cfg.get('init_from'):
        raise ConfigError('actor_anchor: %r anchors a fine-tune to the actor it starts from; set init_from'
                          % cfg['actor_anchor'])
    torch.manual_seed(seed)
    np_rng = np.random.default_rng(seed)
    agent = DDPG(obs_dim, act_dim, low, high, cfg)
    print_update_path(cfg['algo'], agent.fast_path, cfg['fast_path'])
    buffer = ReplayBuffer(min(cfg['buffer_size'], cfg['total_steps']), obs_dim, act_dim, seed=seed + 1)
    step, episode, wall0 = 0, 0, 0.0
    obs, _ = env.reset(seed=seed)

    if cfg.get('resume'):
        state, st = restore(cfg['resume'], agent, buffer)
        step, episode, wall0 = state['step'], state['episode'], state.get('wall_s') or 0.0
        # Checkpoints are taken right before a reset: restoring the env RNG makes the next reset identical.
        ckpt.restore_rng_states(st, np_rng, env)
        obs, _ = env.reset()
    elif cfg.get('init_from'):
        start = init_networks(cfg['init_from'], agent, cfg)
        print('[detctl] networks from %s (%s, %s env steps); optimisers and replay fresh' % (
            cfg['init_from'], start['algo'], start.get('env_steps')), file=sys.stderr)
    # a checkpoint without its replay (save_replay: false): refill learning_starts steps (current actor + noise)
    # before updating again, instead of regressing onto a handful of fresh transitions
    refill = min(cfg['learning_starts'], buffer.capacity) if cfg.get('resume') and len(buffer) == 0 else 0
    if refill:
        print('[detctl] %s holds no replay: refilling it with %d steps of the current actor (with exploration '
              'noise) before the next update' % (cfg['resume'], refill), file=sys.stderr)

    logger = RunLogger(run_dir, cfg, cfg['total_steps'], tensorboard=cfg['tensorboard'],
                       progress=cfg['progress'], start_step=step, start_updates=agent.critic_updates,
                       start_wall=wall0)
    ep_ret, ep_len = 0.0, 0
    noise_dur = cfg['noise_anneal_steps']
    want_ckpt = False
    last_eval = None
    latest = os.path.join(run_dir, 'checkpoints', 'latest')
    best_path = os.path.join(run_dir, 'best')
    best_mean = best_eval_mean(best_path)

    def evaluate_and_keep_best():
        nonlocal best_mean
        served = with_memory(DeterministicActor(agent.actor, spec['action_spec']), steps=cfg['action_history'],
                             observations=cfg['observation_history'])
        rets = evaluate(served, eval_env, cfg['eval_episodes'], seed=seed + 10_000)
        result = {'mean': float(np.mean(rets)), 'std': float(np.std(rets)), 'episodes': len(rets), 'step': step}
        logger.evaluation(step, result['mean'], result['std'], rets)
        if cfg['keep_best'] and result['mean'] > best_mean:
            best_mean = result['mean']
            save_best(best_path, agent, cfg, spec, step, episode, result)
        return result

    # uniform random actions fill the first replay, unless the networks came trained (init_from)
    random_until = 0 if cfg.get('init_from') else cfg['learning_starts']
    t_start, step0 = time.time(), step   # a resumed run reports the steps of this process
    while step < cfg['total_steps']:
        if step < random_until:
            action = np_rng.uniform(low, high)
        else:
            sigma = linear_schedule(cfg['noise_start'], cfg['noise_end'], noise_dur, step)
            action = agent.act(obs) + np_rng.normal(0.0, sigma, act_dim) * (high - low) / 2
            action = np.clip(action, low, high)
        next_obs, rew, terminated, truncated, _ = env.step(action)
        buffer.add(obs, action, rew, next_obs, terminated)
        obs = next_obs
        ep_ret += float(rew)
        ep_len += 1
        step += 1

        if (step > cfg['learning_starts'] and len(buffer) >= refill
                and step % cfg['train_every'] == 0):
            for _ in range(cfg['gradient_steps']):
                agent.update(buffer.sample(cfg['batch_size']))
            if agent.critic_updates % cfg['log_every'] < cfg['gradient_steps']:
                logger.scalars(step, **agent.losses())
        if step % cfg['eval_every'] == 0:
            last_eval = evaluate_and_keep_best()
        if step % cfg['checkpoint_every'] == 0:
            want_ckpt = True
        if terminated or truncated:
            episode += 1
            logger.episode(step, ep_ret, ep_len)
            ep_ret, ep_len = 0.0, 0
            pause = stop_signal.pause_due(cfg['pause_at'], step)
            if want_ckpt or pause:
                save(latest, agent, cfg, spec, step, episode, np_rng, env,
                     buffer if cfg['save_replay'] else None, last_eval, wall_s=logger.wall())
                want_ckpt = False
            if pause:
                logger.close()
                print(stop_signal.stopped_line(step, latest))
                return latest
            obs, _ = env.reset()
        logger.progress(step, agent.critic_updates)
        if on_step is not None:
            on_step(step, agent)

    # the last step was just evaluated (total_steps a multiple of eval_every): same actor, same seeds
    final_eval = last_eval if last_eval is not None and last_eval['step'] == step else evaluate_and_keep_best()
    final = save(os.path.join(run_dir, 'final'), agent, cfg, spec, step, episode, np_rng, env,
                 buffer if cfg['save_replay'] else None, final_eval, wall_s=logger.wall())
    wall = time.time() - t_start
    logger.close()
    print('[detctl] %s %s: %d steps in %.0f s (%.1f steps/s), eval %.1f +- %.1f over %d episodes -> %s' % (
        cfg['algo'], cfg['env_id'], step - step0, wall, (step - step0) / max(wall, 1e-9), final_eval['mean'],
        final_eval['std'], final_eval['episodes'], final))
    return final
