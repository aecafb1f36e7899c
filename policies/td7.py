"""TD7 (Fujimoto et al. 2023, "For SALE"): TD3 plus four components, each its own config flag.

  sale                SALE embeddings zs = f(s), zsa = g(zs, a) feed actor and critics (policies/sale.py).
  lap                 loss-adjusted prioritised replay and the LAP Huber loss (policies/lap.py); off: uniform
                      draws and 0.5 * delta^2.
  value_clipping      y = r + gamma (1 - done) clip(min_k Q_k'(s', a'), q_low, q_high), where [q_low, q_high]
                      is the range of targets y computed so far, frozen at each target refresh.
  policy_checkpoints  the evaluated and served policy is the checkpoint one (`CheckpointRule`); training runs
                      in bursts at episode ends, as many updates as the episodes took steps.

TD3's tricks stay: twin critics (min over both), target policy smoothing, delayed actor updates. Targets are hard
copies every `target_update_every` updates: actor and critic targets, the fixed encoder (which actor and critic
read) and the target fixed encoder (which the target networks read) each move one generation on.

Actions are trained on in [-1, 1]; the served `TD7Policy` maps them onto the env's action box.
"""
import copy
import dataclasses
import json
import math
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
from policies.config import check_config, option
from policies.cpu import flush_denormals, set_training_threads
from policies.ddpg import (FAST_PATHS, check_start_inputs, logged_losses, print_update_path, resolve_fast_path,
                           start_checkpoint)
from policies.action_history import widen_inputs, with_memory
from policies.envs import (ContinuousControlOptions, env_spec_for, make_env, make_eval_env,  # noqa: F401 -- make_eval_env: the module's interface
                           make_training_env)
from policies.evaluate import evaluate
from policies.lap import LAPReplay, lap_huber, lap_priority
from policies.logger import RunLogger
from policies.networks import build_network
from policies.sale import Encoder, SaleActor, TD7Policy, TwinCritic, td7_policy_spec


@dataclasses.dataclass
class TD7Config(ContinuousControlOptions):
    """TD7's hyper-parameters; the defaults are the published ones (sfujim/TD7, MuJoCo)."""
    learning_starts: int = option(25_000, 'uniform random actions before the first update')
    buffer_size: int = option(1_000_000, 'replay capacity in transitions')
    batch_size: int = option(256, 'transitions per update')
    gamma: float = option(0.99, 'discount')
    exploration_noise: float = option(0.1, 'Gaussian exploration sigma, in half action ranges')
    target_noise: float = option(0.2, 'target policy smoothing sigma, in half action ranges')
    target_noise_clip: float = option(0.5, 'bound on the smoothing noise, in half action ranges')
    policy_delay: int = option(2, 'critic updates per actor update')
    target_update_every: int = option(250, 'updates between target refreshes (hard copies)')
    # the four components
    sale: bool = option(True, 'SALE state and state-action embeddings')
    lap: bool = option(True, 'LAP prioritised replay and Huber loss (off: uniform replay, squared loss)')
    value_clipping: bool = option(True, 'clip bootstrapped values to the range of targets seen so far')
    policy_checkpoints: bool = option(True, 'evaluate and serve the checkpoint policy; train at episode ends')
    # SALE
    zs_dim: int = option(256, 'embedding width of zs and zsa')
    enc_hidden: int = option(256, 'hidden width of the encoders f and g')
    encoder_lr: float = option(3e-4, 'Adam learning rate of the encoders')
    actor_hidden: int = option(256, 'hidden width of the actor')
    actor_lr: float = option(3e-4, 'Adam learning rate of the actor')
    critic_hidden: int = option(256, 'hidden width of each critic')
    critic_lr: float = option(3e-4, 'Adam learning rate of the critics')
    fast_path: str = option('auto', 'update implementation (policies/td7_fast.py): auto = bf16 on bf16 CPUs for '
                                    '>=128-unit nets, fp32-fused elsewhere; off = the plain autograd update',
                            choices=FAST_PATHS)
    # LAP
    lap_alpha: float = option(0.4, 'priority exponent alpha')
    lap_min_priority: float = option(1.0, 'priority floor; also the Huber loss knee')
    # policy checkpoints
    checkpoint_episodes: int = option(20, 'episodes a policy is assessed on once updates reach the switch')
    checkpoint_switch_updates: int = option(750_000, 'updates before switching from 1 assessed episode to many '
                                                     '(0: many from the start)')
    checkpoint_reset_weight: float = option(0.9, 'the best minimum return is scaled by this at the switch')
    # bookkeeping
    save_replay: bool = option(True, 'keep the replay (and its priorities) in resumable checkpoints')
    keep_best: bool = option(True, 'run_dir/best: policy-only checkpoint of the best evaluation')
    pause_at: int = option(0, '>0: stop resumable at the first episode end at or after this env step')
    init_from: typing.Optional[str] = option(
        None, "resumable TD7 checkpoint whose networks (encoders, actor, critics, their targets, the checkpoint "
              "policy) and value-clipping range a new run starts from (fine-tuning): fresh optimisers, replay and "
              "checkpoint rule, step 0, acted by the loaded actor (reading the fixed encoder) with exploration "
              "noise from the first step; a source reading fewer past commands or observations gets zero weights "
              "on the new inputs; ignored on --resume")


CONFIG = TD7Config


class CheckpointRule:
    """TD7's policy checkpoints, as a pure rule over episode returns (no torch; unit-tested on scripted returns).

    A policy is assessed on `episodes` consecutive episodes (1 at first, `episodes_after_switch` once the update
    count reaches `switch_updates`). Assessment ends early once its minimum return falls below the checkpoint's
    (the policy is discarded); if it survives all its episodes it becomes the checkpoint, with its minimum as the
    bar. Either way the agent then trains for as many updates as the assessed episodes had steps."""

    def __init__(self, episodes_after_switch=20, switch_updates=750_000, reset_weight=0.9):
        self.episodes_after_switch = int(episodes_after_switch)
        self.switch_updates = int(switch_updates)
        self.reset_weight = float(reset_weight)
        # switch_updates 0: many episodes from the first assessment on (a first one-episode checkpoint would set
        # the bar on one draw, e.g. of a randomised world's easiest case)
        self.episodes = self.episodes_after_switch if self.switch_updates <= 0 else 1
        self.assessed_episodes = 0
        self.assessed_steps = 0
        self.min_return = math.inf
        self.best_min_return = -math.inf

    def episode_end(self, steps, ret):
        """-> (make_checkpoint, updates_to_run). make_checkpoint: the current policy becomes the checkpoint."""
        self.assessed_episodes += 1
        self.assessed_steps += int(steps)
        self.min_return = min(self.min_return, float(ret))
        if self.min_return < self.best_min_return:
            make = False
        elif self.assessed_episodes == self.episodes:
            self.best_min_return = self.min_return
            make = True
        else:
            return False, 0
        updates = self.assessed_steps
        self.assessed_episodes, self.assessed_steps, self.min_return = 0, 0, math.inf
        return make, updates

    def before_update(self, updates_done):
        if updates_done == self.switch_updates:
            self.best_min_return *= self.reset_weight
            self.episodes = self.episodes_after_switch

    def state(self):
        return {k: getattr(self, k) for k in ('episodes', 'assessed_episodes', 'assessed_steps', 'min_return',
                                              'best_min_return')}

    def load_state(self, state):
        for k, v in state.items():
            setattr(self, k, v)


def _frozen_copy(module):
    return copy.deepcopy(module).requires_grad_(False)


class TD7:
    """Networks, optimisers and the update. The env loop lives in `train` below."""

    def __init__(self, obs_dim, act_dim, low, high, hp):
        self.hp = hp
        zs_dim = hp.zs_dim if hp.sale else 0
        self.actor = SaleActor(obs_dim, act_dim, zs_dim, hp.actor_hidden)
        self.critic = TwinCritic(obs_dim, act_dim, zs_dim, hp.critic_hidden)
        self.encoder = Encoder(obs_dim, act_dim, zs_dim, hp.enc_hidden) if hp.sale else None
        self.actor_target = _frozen_copy(self.actor)
        self.critic_target = _frozen_copy(self.critic)
        self.fixed_encoder = _frozen_copy(self.encoder) if hp.sale else None
        self.fixed_encoder_target = _frozen_copy(self.encoder) if hp.sale else None
        self.spec = td7_policy_spec(obs_dim, act_dim, zs_dim, hp.enc_hidden, hp.actor_hidden, low, high)
        # the live policy shares the actor's and the fixed encoder's parameters; the checkpoint one is a copy
        self.current_policy = TD7Policy(obs_dim, act_dim, zs_dim, hp.enc_hidden, hp.actor_hidden, low, high)
        self.current_policy.actor = self.actor
        self.current_policy.encoder = self.fixed_encoder.state if hp.sale else None
        self.checkpoint_policy = _frozen_copy(self.current_policy)
        opt = dict(fused=True)
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=hp.actor_lr, **opt)
        self.critic_opt = torch.optim.Adam(self.critic.parameters(), lr=hp.critic_lr, **opt)
        self.encoder_opt = torch.optim.Adam(self.encoder.parameters(), lr=hp.encoder_lr, **opt) if hp.sale else None
        self.updates = 0
        self.q_low, self.q_high = 0.0, 0.0           # the clipping range in force
        self.seen_low, self.seen_high = math.inf, -math.inf   # targets seen so far
        self.last = {}
        # numpy forward of the live policy for exploration (views of the parameters, updated in place)
        self.explorer = DeterministicActor(self.current_policy)
        hidden = [hp.actor_hidden, hp.critic_hidden] + ([hp.enc_hidden, hp.zs_dim] if hp.sale else [])
        self.fast_path = resolve_fast_path(hp.fast_path, hidden)
        self.fast = None
        if self.fast_path != 'off':   # the same update, hand-fused; the parameters stay where they are
            from policies.td7_fast import TD7FastUpdate
            self.fast = TD7FastUpdate(self, self.fast_path, two_threads=hp.threads == 2)

    def served_policy(self):
        return self.checkpoint_policy if self.hp.policy_checkpoints else self.current_policy

    def make_checkpoint(self):
        self.checkpoint_policy.load_state_dict(self.current_policy.state_dict())

    @flush_denormals()
    def train_step(self, buffer):
        """One TD7 update on a batch drawn from `buffer` (an LAPReplay; priorities written back)."""
        if self.fast is not None:
            return self.fast.train_step(buffer)
        hp = self.hp
        batch = buffer.sample(hp.batch_size)
        obs, act, rew, next_obs, done = (batch[k] for k in LAPReplay.FIELDS)
        self.updates += 1

        # SALE: g(f(s), a) regresses onto f(s') of the same (learning) encoder, without gradient through f(s').
        if self.encoder is not None:
            with torch.no_grad():
                next_zs = self.encoder.zs(next_obs)
            encoder_loss = F.mse_loss(self.encoder.zsa(self.encoder.zs(obs), act), next_zs)
            self.encoder_opt.zero_grad(set_to_none=True)
            encoder_loss.backward()
            self.encoder_opt.step()
            self.last['encoder_loss'] = encoder_loss

        # Critic: smoothed target action, min over the twin targets, clipped to the values seen, LAP Huber.
        with torch.no_grad():
            zs_next = zsa_next = zs = zsa = None
            if self.encoder is not None:
                zs_next = self.fixed_encoder_target.zs(next_obs)
            noise = (torch.randn_like(act) * hp.target_noise).clamp(-hp.target_noise_clip, hp.target_noise_clip)
            next_act = (self.actor_target(next_obs, zs_next) + noise).clamp(-1.0, 1.0)
            if self.encoder is not None:
                zsa_next = self.fixed_encoder_target.zsa(zs_next, next_act)
            q_next = self.critic_target(next_obs, next_act, zsa_next, zs_next).min(dim=1).values
            if hp.value_clipping:
                q_next = q_next.clamp(self.q_low, self.q_high)
            y = rew + hp.gamma * (1.0 - done) * q_next
            self.seen_low = min(self.seen_low, float(y.min()))
            self.seen_high = max(self.seen_high, float(y.max()))
            if self.encoder is not None:
                zs = self.fixed_encoder.zs(obs)
                zsa = self.fixed_encoder.zsa(zs, act)
        q = self.critic(obs, act, zsa, zs)
        td_abs = (q - y.unsqueeze(1)).abs()
        critic_loss = lap_huber(td_abs, hp.lap_min_priority) if hp.lap else 0.5 * td_abs.pow(2).sum(dim=1).mean()
        self.critic_opt.zero_grad(set_to_none=True)
        critic_loss.backward()
        self.critic_opt.step()
        buffer.update_priority(lap_priority(td_abs.detach(), hp.lap_min_priority, hp.lap_alpha))

        # Actor: ascend the mean of both critics at (s, pi(s, zs)), every policy_delay updates.
        if self.updates % hp.policy_delay == 0:
            self.critic.requires_grad_(False)   # only the actor's gradient is needed through the critics
            pi = self.actor(obs, zs)
            zsa_pi = self.fixed_encoder.zsa(zs, pi) if self.encoder is not None else None
            actor_loss = -self.critic(obs, pi, zsa_pi, zs).mean()
            self.actor_opt.zero_grad(set_to_none=True)
            actor_loss.backward()
            self.actor_opt.step()
            self.critic.requires_grad_(True)
            self.last['actor_loss'] = actor_loss

        # Target refresh: every network one generation on, the clipping range and LAP's max priority with them.
        if self.updates % hp.target_update_every == 0:
            with torch.no_grad():
                self.actor_target.load_state_dict(self.actor.state_dict())
                self.critic_target.load_state_dict(self.critic.state_dict())
                if self.encoder is not None:
                    self.fixed_encoder_target.load_state_dict(self.fixed_encoder.state_dict())
                    self.fixed_encoder.load_state_dict(self.encoder.state_dict())
            buffer.reset_max_priority()
            self.q_low, self.q_high = self.seen_low, self.seen_high
        self.last['critic_loss'] = critic_loss
        self.last['q1'] = q[:, 0]

    def losses(self):
        return logged_losses(self.last)

    def explore(self, obs, np_rng):
        """Live policy + Gaussian noise, in [-1, 1] (normalised action units)."""
        act = self.explorer.act(obs)
        act = (act - self.current_policy.action_bias.numpy()) / self.current_policy.action_scale.numpy()
        return np.clip(act + np_rng.normal(0.0, self.hp.exploration_noise, act.shape), -1.0, 1.0)

    # ---- checkpoint tensors ----
    def modules(self):
        mods = {'policy': self.served_policy(), 'actor': self.actor, 'actor_target': self.actor_target,
                'critic': self.critic, 'critic_target': self.critic_target,
                'checkpoint_policy': self.checkpoint_policy}
        if self.encoder is not None:
            mods.update(encoder=self.encoder, fixed_encoder=self.fixed_encoder,
                        fixed_encoder_target=self.fixed_encoder_target)
        return mods

    def tensors(self):
        out = {}
        for name, m in self.modules().items():
            out.update(ckpt.state_dict_prefixed(name, m))
        return {k: v.detach().clone().contiguous() for k, v in out.items()}

    def optimizers(self):
        opts = [('actor_opt', self.actor_opt), ('critic_opt', self.critic_opt)]
        if self.encoder_opt is not None:
            opts.append(('encoder_opt', self.encoder_opt))
        return opts

    def counters(self):
        return {'updates': self.updates, 'q_low': self.q_low, 'q_high': self.q_high, 'seen_low': self.seen_low,
                'seen_high': self.seen_high}

    def load_counters(self, state):
        for k, v in state.items():
            setattr(self, k, v)

    def load_tensors(self, tensors, source):
        for name, m in self.modules().items():
            if name != 'policy':   # the served copy of actor/encoder or of checkpoint_policy
                ckpt.load_module_from(tensors, name, m, source)


def _manifest(agent, hp, spec, step, episode, eval_result, policy_only=False):
    return ckpt.manifest(dataclasses.asdict(hp), {'policy': agent.spec}, spec['observation_spec'],
                         spec['action_spec'], step, episode, agent.updates, eval_result,
                         {'network': 'policy', 'dtype': 'float32'}, resumable=not policy_only)


def save(path, agent, hp, spec, step, episode, np_rng, env, rule, buffer=None, eval_result=None, wall_s=None):
    """Serving policy + manifest, plus everything a bit-exact resume needs (no pickle)."""
    state_tensors = {}
    optim_meta = {}
    for name, opt in agent.optimizers():
        t, optim_meta[name] = ckpt.optimizer_state(opt, name)
        state_tensors.update(t)
    state_tensors.update(ckpt.rng_state_tensors(np_rng, env))
    state = {'step': step, 'episode': episode, 'optim': optim_meta, 'agent': agent.counters(),
             'checkpoint_rule': rule.state(), 'wall_s': wall_s}
    extra = {
        'train_state.safetensors': lambda p: save_file({k: v.contiguous() for k, v in state_tensors.items()}, p),
        'train_state.json': json.dumps(state).encode(),
    }
    if buffer is not None:
        extra['replay.npz'] = buffer.save
    return ckpt.save_checkpoint(path, agent.tensors(), _manifest(agent, hp, spec, step, episode, eval_result), extra)


def save_best(path, agent, hp, spec, step, episode, eval_result):
    tensors = {k: v.detach().clone() for k, v in ckpt.state_dict_prefixed('policy', agent.served_policy()).items()}
    return ckpt.save_checkpoint(path, tensors, _manifest(agent, hp, spec, step, episode, eval_result, True))


def save_live_policy(src, dst):
    """The policy a TD7 run acts with (its actor on the fixed encoder's zs, before exploration noise), taken from
    the resumable checkpoint `src` and written to `dst` as a policy-only checkpoint that every consumer serves.
    With policy checkpoints on, a run serves its checkpoint policy instead: this is the other candidate, worth
    measuring where the checkpoint rule's assessment is noisy (training episodes under `randomize`)."""
    tensors, manifest = ckpt.load_checkpoint(src)
    if manifest.get('algo') != 'td7' or not manifest.get('resumable'):
        raise ckpt.CheckpointError('%s: the live policy needs a resumable TD7 checkpoint (checkpoints/latest, '
                                   'final or a stopped-* copy), not a policy-only one' % src)
    # the served policy's network (its sizes and action range), holding the live actor and, wired as in
    # TD7.current_policy, the fixed state encoder; load_module_from checks every name and shape
    live = build_network(manifest['networks']['policy'])
    ckpt.load_module_from(tensors, 'actor', live.actor, src)
    if live.encoder is not None:
        ckpt.load_module_from(tensors, 'fixed_encoder.state', live.encoder, src)
    # the periodic evaluation in the manifest measured the served policy, not this one
    manifest = dict(manifest, resumable=False, eval=None, live_policy_of=os.path.abspath(src))
    manifest.pop('files', None)
    return ckpt.save_checkpoint(dst, ckpt.state_dict_prefixed('policy', live), manifest)


def restore(path, agent, rule, np_rng, env, buffer=None):
    tensors, manifest = ckpt.load_checkpoint(path)
    if not manifest.get('resumable'):
        raise ckpt.CheckpointError('%s holds a policy only, not the state a resume needs' % path)
    agent.load_tensors(tensors, path)
    state = json.loads(open(ckpt.check_file(path, 'train_state.json', manifest)).read())
    st = load_file(ckpt.check_file(path, 'train_state.safetensors', manifest))
    for name, opt in agent.optimizers():
        ckpt.load_optimizer_state(opt, name, st, state['optim'][name])
    agent.load_counters(state['agent'])
    rule.load_state(state['checkpoint_rule'])
    ckpt.restore_rng_states(st, np_rng, env)
    if buffer is not None and 'replay.npz' in (manifest.get('files') or {}):
        buffer.load(ckpt.check_file(path, 'replay.npz', manifest))
    return state


# the first layers that read the observation (then, in a critic, the action it scores)
_READS_OBSERVATION = ('.zs1.weight', '.l0.weight')
_READS_OBSERVATION_AND_ACTION = ('critic.weights.0', 'critic_target.weights.0')


def init_networks(path, agent, hp):
    """Start `agent` from checkpoint `path`'s networks (`start_checkpoint`: a resumable TD7 checkpoint of the same
    env, with SALE on or off as the run and the same widths) and its value-clipping range: a loaded critic's
    targets clipped to [0, 0] until the first refresh would undo it. Optimisers, counters, replay and the
    checkpoint rule stay fresh. A source reading fewer past commands or observations is widened with zero
    weights."""
    cfg = dataclasses.asdict(hp)
    tensors, manifest, had, seen = start_checkpoint(path, cfg, ('td7',), 'critic.weights.0')
    source_sale = (manifest.get('config') or {}).get('sale')
    if source_sale != hp.sale:   # other widths: load_tensors names the tensor
        raise ckpt.CheckpointError('init_from %s: sale=%r, this run sale=%r' % (path, source_sale, hp.sale))
    try:   # read before anything is loaded: a refused source leaves the agent as it was
        state = json.loads(open(ckpt.check_file(path, 'train_state.json', manifest)).read())['agent']
    except ckpt.CheckpointError as e:
        raise ckpt.CheckpointError('init_from %s: TD7 starts from the value-clipping range in train_state.json '
                                   '(checkpoints/latest, final, a results/snapshot.sh copy): %s' % (path, e))
    act_dim = agent.actor.l3.out_features
    obs_dim = check_start_inputs(path, int(tensors['actor.l0.weight'].shape[1]), agent.actor.l0.in_features,
                                 act_dim, had, seen, cfg)
    wants, sees = hp.action_history, hp.observation_history
    for name, w in list(tensors.items()):
        if name.endswith(_READS_OBSERVATION):
            tensors[name] = widen_inputs(w, 1, act_dim, had, wants, obs_dim, seen, sees)
        elif name in _READS_OBSERVATION_AND_ACTION:   # (2, inputs, hidden)
            tensors[name] = widen_inputs(w, 1, act_dim, had, wants, obs_dim, seen, sees, then=act_dim)
    agent.load_tensors(tensors, 'init_from %s' % path)
    agent.q_low, agent.q_high, agent.seen_low, agent.seen_high = (state[k] for k in (
        'q_low', 'q_high', 'seen_low', 'seen_high'))
    return manifest


def load_policy(path):
    from policies.actor import load_actor
    return load_actor(path)


def train(cfg, on_step=None):
    """Offline training loop; checkpoints land at episode boundaries (after that episode's training burst), so a
    resume is exact. pause_at / SIGTERM stop resumably, as in policies.ddpg.train. `on_step(step, agent, buffer)`,
    if given, is called after every env step (benchmarks time the loop with it)."""
    hp = check_config(TD7Config, cfg)
    set_training_threads(hp.threads)
    env = make_training_env(hp)   # randomised, with the action / observation history: the training env only
    eval_env = make_env(hp.env_id, hp.env_kwargs)
    spec = env_spec_for(hp.env_id, hp.env_kwargs, env)
    obs_dim = int(np.prod(env.observation_space.shape))
    act_dim = int(np.prod(env.action_space.shape))
    low, high = env.action_space.low.astype(np.float64), env.action_space.high.astype(np.float64)

    torch.manual_seed(hp.seed)
    np_rng = np.random.default_rng(hp.seed)
    agent = TD7(obs_dim, act_dim, low, high, hp)
    print_update_path('td7', agent.fast_path, hp.fast_path)
    rule = CheckpointRule(hp.checkpoint_episodes, hp.checkpoint_switch_updates, hp.checkpoint_reset_weight)
    buffer = LAPReplay(min(hp.buffer_size, hp.total_steps), obs_dim, act_dim, seed=hp.seed + 1, prioritized=hp.lap)
    step, episode, wall0 = 0, 0, 0.0
    obs, _ = env.reset(seed=hp.seed)
    if hp.resume:
        state = restore(hp.resume, agent, rule, np_rng, env, buffer if hp.save_replay else None)
        step, episode, wall0 = state['step'], state['episode'], state.get('wall_s') or 0.0
        if len(buffer) == 0:
            raise ckpt.CheckpointError('%s holds no replay; TD7 resumes only with its replay' % hp.resume)
        obs, _ = env.reset()   # the env RNG was saved right before this reset
    elif hp.init_from:
        start = init_networks(hp.init_from, agent, hp)
        print('[detctl] networks from %s (td7, %s env steps); optimisers, replay and checkpoint rule fresh' % (
            hp.init_from, start.get('env_steps')), file=sys.stderr)

    logger = RunLogger(hp.run_dir, dataclasses.asdict(hp), hp.total_steps, tensorboard=hp.tensorboard,
                       progress=hp.progress, start_step=step, start_updates=agent.updates, start_wall=wall0)
    latest = os.path.join(hp.run_dir, 'checkpoints', 'latest')
    best_path = os.path.join(hp.run_dir, 'best')
    from policies.ddpg import best_eval_mean
    best_mean = best_eval_mean(best_path)
    last_eval = None
    checkpoint_step = -1   # the step of the last episode end that made a new checkpoint policy
    want_ckpt = False

    def evaluate_and_keep_best():
        nonlocal best_mean
        rets = evaluate(with_memory(DeterministicActor(agent.served_policy(), spec['action_spec']),
                                    steps=hp.action_history, observations=hp.observation_history), eval_env,
                        hp.eval_episodes, seed=hp.seed + 10_000)
        result = {'mean': float(np.mean(rets)), 'std': float(np.std(rets)), 'episodes': len(rets), 'step': step}
        logger.evaluation(step, result['mean'], result['std'], rets)
        if hp.keep_best and result['mean'] > best_mean:
            best_mean = result['mean']
            save_best(best_path, agent, hp, spec, step, episode, result)
        return result

    def train_burst(n):
        for _ in range(n):
            rule.before_update(agent.updates)
            agent.train_step(buffer)
            if agent.updates % hp.log_every == 0:
                logger.scalars(step, **agent.losses())

    scale, bias = (high - low) / 2, (high + low) / 2
    learning = step >= hp.learning_starts   # training starts at the first episode end after learning_starts
    # uniform random actions fill the first replay, unless the networks came trained (init_from)
    acting = bool(hp.init_from)
    ep_ret, ep_len = 0.0, 0
    t_start, step0 = time.time(), step   # a resumed run reports the steps of this process
    while step < hp.total_steps:
        norm_act = agent.explore(obs, np_rng) if learning or acting else np_rng.uniform(-1.0, 1.0, act_dim)
        next_obs, rew, terminated, truncated, _ = env.step(norm_act * scale + bias)
        buffer.add(obs, norm_act, rew, next_obs, terminated)
        obs = next_obs
        ep_ret += float(rew)
        ep_len += 1
        step += 1
        if learning and not hp.policy_checkpoints:
            train_burst(1)
        if step % hp.eval_every == 0:
            last_eval = evaluate_and_keep_best()
        if step % hp.checkpoint_every == 0:
            want_ckpt = True
        if terminated or truncated:
            episode += 1
            logger.episode(step, ep_ret, ep_len)
            if learning and hp.policy_checkpoints:
                make, n = rule.episode_end(ep_len, ep_ret)
                if make:
                    agent.make_checkpoint()
                    checkpoint_step = step
                train_burst(n)
            learning = learning or step >= hp.learning_starts
            ep_ret, ep_len = 0.0, 0
            pause = stop_signal.pause_due(hp.pause_at, step)
            if want_ckpt or pause:
                save(latest, agent, hp, spec, step, episode, np_rng, env, rule,
                     buffer if hp.save_replay else None, last_eval, wall_s=logger.wall())
                want_ckpt = False
            if pause:
                logger.close()
                print(stop_signal.stopped_line(step, latest))
                return latest
            obs, _ = env.reset()
        logger.progress(step, agent.updates)
        if on_step is not None:
            on_step(step, agent, buffer)

    # an evaluation of this step measured the served policy unless the episode end after it made a new checkpoint
    fresh = last_eval is not None and last_eval['step'] == step and checkpoint_step < step
    final_eval = last_eval if fresh else evaluate_and_keep_best()
    final = save(os.path.join(hp.run_dir, 'final'), agent, hp, spec, step, episode, np_rng, env, rule,
                 buffer if hp.save_replay else None, final_eval, wall_s=logger.wall())
    wall = time.time() - t_start
    logger.close()
    print('[detctl] td7 %s: %d steps in %.0f s (%.1f steps/s), eval %.1f +- %.1f over %d episodes -> %s' % (
        hp.env_id, step - step0, wall, (step - step0) / max(wall, 1e-9), final_eval['mean'], final_eval['std'],
        final_eval['episodes'], final))
    return final
