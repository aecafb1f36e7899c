"""DQN family as one algorithm with two flags (registry names: dqn, ddqn, dueling, dddqn).

  double: false   y = r + gamma (1 - done) max_a' Qhat(s', a')                      (Mnih et al. 2015)
  double: true    y = r + gamma (1 - done) Qhat(s', argmax_a' Q(s', a'))            (seed eq. 3)
  dueling: true   Q(s, a) = V(s) + A(s, a) - mean_a' A(s, a')                       (seed eq. 5)

Observations: stacked 84x84 frames (Nature CNN, frame-once replay), Atari RAM bytes (MLP 512-256-256)
or plain vectors such as CartPole (MLP). Exploration: epsilon-greedy, linear in env steps (standard:
1.0 -> 0.01 over 10 % of the steps) or in episodes (the seed: 0.6 -> 0.1 over 500 games). The seed's
tricks are options: `write_prob` (randomly skip writing a transition) and `train_every` ("skip frame":
one update every k env steps). Target net copied every `target_update_every` env steps (C). `n_step` > 1
(pixels) regresses onto n-step returns, r_t + ... + gamma^(m-1) r_(t+m-1) + gamma^m Qhat(s_(t+m), .), built
by the frame replay (policies/frame_replay.py).

`load_policy` returns an epsilon-greedy policy with the checkpoint's `eval_epsilon` (0 = greedy, the
literature evaluates Atari at 0.001-0.05) and a fixed-seed RNG, so an evaluation is reproducible.
"""
import dataclasses
import json
import os
import sys
import time
from typing import Optional, Union

import numpy as np
import torch
import torch.nn.functional as F

from policies import atari
from policies.actor import linear_view, numpy_layers
from policies.atari import AtariOptions
from policies import checkpoint as ckpt
from policies import stop_signal
from policies.checkpoint import load_optimizer_state, optimizer_state
from policies.buffers import ReplayBuffer
from policies.config import ConfigError, RunOptions, option
from policies.cpu import cpu_has_fast_bf16, flush_denormals, set_training_threads, warn_slow_bf16
from policies.envs import discrete_action_spec, discrete_observation_spec, make_discrete_train_env, obs_kind
from policies.envs import make_eval_env  # noqa: F401 -- part of the algorithm module's interface (registry)
from policies.evaluate import evaluate
from policies.frame_replay import FrameReplay
from policies.logger import RunLogger
from policies.networks import build_network
from policies.networks_discrete import MLPBody, body_spec
from policies.schedules import linear_schedule


@dataclasses.dataclass
class DQNConfig(AtariOptions, RunOptions):
    """The DQN family: Nature DQN network and preprocessing, RL Baselines3 Zoo's Atari hyper-parameters.
    double / dueling come from the algorithm name (dqn, ddqn, dueling, dddqn; policies/registry.py)."""
    total_steps: int = option(10_000_000, 'agent steps (x frame_skip frames)')
    double: bool = option(False, 'Double DQN: the online net picks the next action, the target net values it')
    dueling: bool = option(False, 'dueling heads: Q = V + A - mean(A)')
    cnn_channels: list = option([32, 64, 64], 'conv filter counts (Nature DQN)')
    cnn_kernels: list = option([8, 4, 3], 'conv kernel sizes')
    cnn_strides: list = option([4, 2, 1], 'conv strides')
    head_hidden: int = option(512, 'the fully connected layer after the body (each dueling stream has its own)')
    hidden: list = option([512, 256, 256], 'MLP body for RAM / vector observations')
    activation: str = option('relu', 'MLP body activation', choices=('relu', 'tanh', 'elu'))
    buffer_size: int = option(100_000, 'replay capacity in transitions')
    learning_starts: int = option(100_000, 'agent steps before the first update')
    batch_size: int = option(32, 'transitions per update')
    lr: float = option(1e-4, 'Adam learning rate')
    adam_eps: float = option(1.5e-4, 'Adam epsilon')
    gamma: float = option(0.99, 'discount')
    n_step: int = option(1, 'n-step returns (frame replay, pixels only)')
    loss: str = option('huber', 'TD loss', choices=('huber', 'mse'))
    max_grad_norm: Optional[float] = option(10.0, 'gradient norm clip (null: none)')
    train_every: int = option(4, 'agent steps per update')
    gradient_steps: int = option(1, 'updates each time it trains')
    target_update_every: int = option(1000, 'C: agent steps between target network copies')
    write_prob: float = option(1.0, "the seed's random writes: probability of storing a step")
    save_replay: bool = option(False, 'keep the replay in resumable checkpoints (large for Atari)')
    eps_schedule: str = option('steps', 'epsilon anneal clock', choices=('steps', 'episodes'))
    eps_start: float = option(1.0, 'exploration epsilon at the start')
    eps_end: float = option(0.01, 'exploration epsilon after the anneal')
    eps_fraction: float = option(0.1, 'steps schedule: anneal over this fraction of total_steps')
    eps_episodes: int = option(500, 'episodes schedule: anneal over this many games')
    max_episodes: int = option(0, 'stop after this many games (0: no limit)')
    eval_epsilon: float = option(0.05, 'evaluation epsilon (Nature DQN: 0.05)')
    eval_every: int = option(250_000, 'agent steps between evaluations')
    eval_episodes: int = option(5, 'games per evaluation')
    checkpoint_every: int = option(100_000, 'agent steps between resumable checkpoints')
    log_every: int = option(100, 'updates between logged losses')
    amp_bf16: Union[bool, str] = option(False, 'bf16 autocast updates with fp32 masters: true | false | auto '
                                               '(only where the CPU has hardware bf16)')
    stop_return: Optional[float] = option(None, "stop once an evaluation's mean reaches this")


CONFIG = DQNConfig


# ---- the definitions, as pure functions (unit-tested against their formulas) ----

def td_target(rew, done, gamma, next_q_target, next_q_online=None):
    """DQN target from the target net's Q(s', .); Double DQN when the online net's Q(s', .) is given:
    the online net picks the action, the target net values it."""
    if next_q_online is None:
        next_v = next_q_target.max(dim=1).values
    else:
        next_v = next_q_target.gather(1, next_q_online.argmax(dim=1, keepdim=True)).squeeze(1)
    return rew + gamma * (1.0 - done) * next_v


def epsilon_at(cfg, step, games):
    """Exploration rate after `step` env steps and `games` finished games (the schedule's clock is chosen by
    eps_schedule: 'steps' over eps_fraction * total_steps, or 'episodes' over eps_episodes)."""
    if cfg['eps_schedule'] == 'episodes':
        return linear_schedule(cfg['eps_start'], cfg['eps_end'], cfg['eps_episodes'], games)
    if cfg['eps_schedule'] == 'steps':
        return linear_schedule(cfg['eps_start'], cfg['eps_end'], cfg['eps_fraction'] * cfg['total_steps'], step)
    raise ConfigError('eps_schedule must be "steps" or "episodes", got %r' % cfg['eps_schedule'])


def resolve_amp_bf16(value):
    """`amp_bf16` config (false | true | auto) -> whether updates run under bf16 autocast. auto: only where the
    CPU has hardware bf16 (AMX or AVX512-BF16); true elsewhere is kept but warned about (emulated bf16 is slow)."""
    if value == 'auto':
        return cpu_has_fast_bf16()
    if not isinstance(value, bool):
        raise ConfigError('amp_bf16 must be true, false or auto, got %r' % (value,))
    if value:
        warn_slow_bf16('amp_bf16: true')
    return value


class DQN:
    """Online and target Q-networks, Adam, and the update. The env loop lives in `train` below."""

    def __init__(self, spec, cfg):
        self.cfg = cfg
        self.spec = spec
        self.q = build_network(spec)
        self.q_target = build_network(spec)
        self.q_target.load_state_dict(self.q.state_dict())
        self.q_target.requires_grad_(False)
        # fused: one kernel over each tensor instead of ~10 passes. On this CPU the foreach path's sqrt is ~14x
        # slower on zeros (the second moments of dead units), so the fused step is 6-13x faster for the
        # Nature CNN's 1.6M-weight FC layer (1.1 vs 6-14 ms). Same Adam up to rounding.
        self.opt = torch.optim.Adam(self.q.parameters(), lr=cfg['lr'], eps=cfg['adam_eps'], fused=True)
        self.policy = QPolicy(self.q, spec['n_actions'])   # greedy actions (numpy for MLP Q-nets)
        self.updates = 0
        self.last = {}
        self.amp_bf16 = resolve_amp_bf16(cfg['amp_bf16'])

    @flush_denormals()
    def update(self, batch):
        cfg = self.cfg
        obs, act, rew, next_obs, done = (batch[k] for k in ('obs', 'act', 'rew', 'next_obs', 'done'))
        act = act.long().view(-1, 1)

        # TD target from the frozen target net (Double DQN: action chosen by the online net).
        with torch.no_grad(), self.autocast():
            next_q_target = self.q_target(next_obs).float()
            next_q_online = self.q(next_obs).float() if cfg['double'] else None
            # n-step replay: gamma^m per sample for the m rewards already summed into rew
            y = td_target(rew, done, batch.get('discount', cfg['gamma']), next_q_target, next_q_online)

        # Regress Q(s, a) onto y.
        with self.autocast():
            q_sa = self.q(obs).float().gather(1, act).squeeze(1)
        loss = F.smooth_l1_loss(q_sa, y) if cfg['loss'] == 'huber' else F.mse_loss(q_sa, y)
        self.opt.zero_grad(set_to_none=True)
        loss.backward()
        if cfg['max_grad_norm']:
            torch.nn.utils.clip_grad_norm_(self.q.parameters(), cfg['max_grad_norm'])
        self.opt.step()
        self.updates += 1
        self.last = {'loss': loss, 'q': q_sa}

    def autocast(self):
        # Optional bf16 mixed precision on CPU (weights, grads and Adam stay fp32): faster CNN updates on
        # CPUs with hardware bf16. Off by default: the reference numbers are fp32.
        return torch.autocast('cpu', dtype=torch.bfloat16, enabled=self.amp_bf16)

    @torch.no_grad()
    def sync_target(self):
        self.q_target.load_state_dict(self.q.state_dict())

    def losses(self):
        """Scalars for logging; .item() only here so the update itself never syncs."""
        if not self.last:
            return {}
        return {'loss': float(self.last['loss'].detach()), 'q_mean': float(self.last['q'].detach().mean())}

    def greedy(self, obs):
        return int(self.policy.act(obs))

    def tensors(self):
        return {**ckpt.state_dict_prefixed('q', self.q), **ckpt.state_dict_prefixed('q_target', self.q_target)}

    def load_tensors(self, tensors, source):
        ckpt.load_module_from(tensors, 'q', self.q, source)
        ckpt.load_module_from(tensors, 'q_target', self.q_target, source)


def q_numpy_plan(q):
    """An MLP-bodied Q-network as float32 numpy views of its parameters (sharing their memory, so the updates,
    made in place, are seen): (input scale, body layers, {stream: layers}), each layers list as
    policies.actor.numpy_layers takes it; None for a CNN body or non-fp32 parameters (torch runs those). At
    batch 1 torch's per-op dispatch costs more than the arithmetic of a 256-256 MLP, as for the served actors."""
    body = q.body
    if not isinstance(body, MLPBody) or any(p.dtype != torch.float32 or p.device.type != 'cpu'
                                            for p in q.parameters()):
        return None

    def layers(modules, hidden, last):
        linears = [m for m in modules if isinstance(m, torch.nn.Linear)]
        return [(*linear_view(m), hidden if i < len(linears) - 1 else last) for i, m in enumerate(linears)]
    activation = 'tanh' if any(isinstance(m, torch.nn.Tanh) for m in body.net) else 'relu'
    streams = {'value': q.value, 'advantage': q.advantage} if q.dueling else {'q': q.q}
    # a stream is one Linear or Linear-ReLU-Linear (networks_discrete._stream)
    return (np.float32(body.input_scale), layers(body.net, activation, activation),
            {name: layers(m if isinstance(m, torch.nn.Sequential) else [m], 'relu', None)
             for name, m in streams.items()})


def q_numpy_values(plan, obs):
    """QNetwork.forward for one observation, in float32 numpy: Q(s, .) for every action."""
    scale, body, streams = plan
    h = numpy_layers(body, np.asarray(obs).astype(np.float32).ravel() * scale)
    if 'q' in streams:
        return numpy_layers(streams['q'], h)
    advantage = numpy_layers(streams['advantage'], h)
    return numpy_layers(streams['value'], h) + advantage - advantage.mean()


class QPolicy:
    """Served/evaluated policy: argmax Q, with probability `epsilon` a uniform action from a seeded RNG."""

    def __init__(self, q, n_actions, epsilon=0.0, seed=0, manifest=None):
        self.q = q.eval()
        self.plan = q_numpy_plan(q)
        self.n_actions = n_actions
        self.epsilon = float(epsilon)
        self.rng = np.random.default_rng(seed)
        self.manifest = manifest or {}

    @torch.inference_mode()
    def act(self, obs):
        if self.epsilon > 0 and self.rng.random() < self.epsilon:
            return np.int64(self.rng.integers(self.n_actions))
        if self.plan is not None:
            return np.int64(np.argmax(q_numpy_values(self.plan, obs)))
        return np.int64(self.q(torch.as_tensor(np.asarray(obs)).unsqueeze(0)).argmax(dim=1)[0])


# ---- envs ----

def q_network_spec(cfg, obs_shape, n_actions, kind):
    """The Q-network's JSON spec (kept in the checkpoint manifest) from the config and the env's shapes."""
    return {'type': 'q_network', 'n_actions': int(n_actions), 'dueling': bool(cfg['dueling']),
            'head_hidden': int(cfg['head_hidden']), **body_spec(obs_shape, cfg, kind)}


def load_policy(path, epsilon=None):
    tensors, manifest = ckpt.load_checkpoint(path)
    q = build_network(manifest['networks']['q'])
    ckpt.load_module_from(tensors, 'q', q, path)
    eps = manifest['config'].get('eval_epsilon', 0.0) if epsilon is None else epsilon
    return QPolicy(q, manifest['networks']['q']['n_actions'], eps, seed=manifest.get('seed', 0), manifest=manifest)


# ---- checkpoints (weights + manifest; resume state: Adam moments, RNGs, counters, optional replay) ----

def save(path, agent, cfg, prep, env, counters, np_rng, replay=None, eval_result=None, timing=None, wall_s=None):
    opt_tensors, opt_meta = optimizer_state(agent.opt, 'opt')
    state = {**opt_tensors, **ckpt.rng_state_tensors(np_rng, env)}
    from safetensors.torch import save_file
    extra = {
        'train_state.safetensors': lambda p: save_file({k: v.contiguous() for k, v in state.items()}, p),
        'train_state.json': json.dumps({**counters, 'updates': agent.updates, 'optim': opt_meta,
                                        'wall_s': wall_s}).encode(),
    }
    if replay is not None:
        extra['replay.npz'] = replay.save
    manifest = ckpt.manifest(cfg, {'q': agent.spec}, discrete_observation_spec(env, obs_kind(cfg)),
                             discrete_action_spec(env), counters['step'], counters['episode'], agent.updates,
                             eval_result, {'network': 'q', 'dtype': 'float32'}, preprocessing=prep,
                             games=counters['games'], human_scores=atari.human_scores(cfg['env_id']), timing=timing)
    return ckpt.save_checkpoint(path, agent.tensors(), manifest, extra)


def restore(path, agent, np_rng, env, replay):
    """Load weights, Adam state, update count, RNGs (torch, numpy, env) and, if saved, the replay from checkpoint
    `path`. Returns its train_state (counters). The env RNG is the one saved right before a reset."""
    tensors, manifest = ckpt.load_checkpoint(path)
    agent.load_tensors(tensors, path)
    state = json.loads(open(ckpt.check_file(path, 'train_state.json', manifest)).read())
    from safetensors.torch import load_file
    st = load_file(ckpt.check_file(path, 'train_state.safetensors', manifest))
    load_optimizer_state(agent.opt, 'opt', st, state['optim'])
    agent.updates = state['updates']
    ckpt.restore_rng_states(st, np_rng, env)
    if 'replay.npz' in (manifest.get('files') or {}):
        replay.load(ckpt.check_file(path, 'replay.npz', manifest))
    return state


def _evaluate(agent, cfg, eval_env, n_actions, step):
    policy = QPolicy(agent.q, n_actions, cfg['eval_epsilon'], seed=cfg['seed'] + 20_000)
    rets = evaluate(policy, eval_env, cfg['eval_episodes'], seed=cfg['seed'] + 10_000)
    agent.q.train()
    return {'mean': float(np.mean(rets)), 'std': float(np.std(rets)), 'episodes': len(rets), 'step': step,
            'epsilon': cfg['eval_epsilon']}, rets


def train(cfg):
    """Offline training loop. Checkpoints land at game boundaries; a resumed run starts a fresh game."""
    set_training_threads(cfg['threads'])
    if cfg['loss'] not in ('huber', 'mse'):
        raise ConfigError('loss must be "huber" or "mse", got %r' % cfg['loss'])
    epsilon_at(cfg, 0, 0)  # validates the schedule before any env is built
    n_step = cfg['n_step']
    if not isinstance(n_step, int) or n_step < 1:
        raise ConfigError('n_step must be an integer >= 1, got %r' % (n_step,))
    seed = int(cfg['seed'])
    run_dir = cfg['run_dir']
    kind = obs_kind(cfg)
    if n_step > 1 and kind != 'pixels':
        raise ConfigError('n_step %d: n-step returns are implemented in the frame replay only (Atari pixels); '
                          'use n_step: 1 for %s observations' % (n_step, kind))
    prep = atari.default_preprocessing(cfg['env_id'], cfg)
    env = make_discrete_train_env(cfg, prep)
    eval_env = make_eval_env({'env_id': cfg['env_id'], 'preprocessing': prep, 'env_kwargs': cfg['env_kwargs']})
    n_actions = int(env.action_space.n)
    spec = q_network_spec(cfg, env.observation_space.shape, n_actions, kind)

    torch.manual_seed(seed)
    np_rng = np.random.default_rng(seed)
    agent = DQN(spec, cfg)
    print('[detctl] %s update: %s (amp_bf16=%s)' % (cfg['algo'], 'bf16 autocast, fp32 masters' if agent.amp_bf16
                                                    else 'fp32', cfg['amp_bf16']), file=sys.stderr)
    capacity = int(cfg['buffer_size'])  # np.zeros commits pages lazily: a short run touches only what it uses
    if kind == 'pixels':
        replay = FrameReplay(capacity, frame_shape=env.observation_space.shape[1:],
                             stack=env.observation_space.shape[0], seed=seed + 1, n_step=n_step,
                             gamma=cfg['gamma'])
    else:
        obs_dim = int(np.prod(env.observation_space.shape))
        replay = ReplayBuffer(capacity, obs_dim, 1, obs_dtype=np.uint8 if kind == 'ram' else np.float32, seed=seed + 1)
        print('[dqn] replay: %d x %d %s observations, %.1f MiB' % (
            capacity, obs_dim, replay.obs.dtype, sum(getattr(replay, k).nbytes for k in replay.FIELDS) / 2 ** 20))
    counters = {'step': 0, 'episode': 0, 'games': 0}
    filled = 0  # transitions written since the replay was created or restored
    min_filled = cfg['batch_size']  # transitions written before updates start (more after a resume without replay)
    wall0 = 0.0
    obs, _ = env.reset(seed=seed)

    if cfg.get('resume'):
        state = restore(cfg['resume'], agent, np_rng, env, replay)
        counters = {k: state[k] for k in counters}
        wall0 = state.get('wall_s') or 0.0
        filled = len(replay)
        obs, _ = env.reset()
        print('[dqn] resumed %s at step %d (%d games, %d updates, replay %d)' % (
            cfg['resume'], counters['step'], counters['games'], agent.updates, filled))
        if not filled:  # a checkpoint without its replay: refill learning_starts steps before updating again
            min_filled = max(min_filled, int(cfg['learning_starts']))
            print('[dqn] the checkpoint holds no replay: refilling it with %d steps of the current policy '
                  '(epsilon-greedy) before the next update' % int(cfg['learning_starts']))
    if kind == 'pixels':
        replay.start_episode(obs)

    logger = RunLogger(run_dir, cfg, cfg['total_steps'], tensorboard=cfg['tensorboard'],
                       progress=cfg['progress'], start_step=counters['step'], start_updates=agent.updates,
                       start_wall=wall0)
    latest = os.path.join(run_dir, 'checkpoints', 'latest')
    save_replay = cfg['save_replay']
    max_games = cfg['max_episodes'] or 0
    want_ckpt, last_eval = False, None
    t_start, step0, updates0 = time.time(), counters['step'], agent.updates
    eps = epsilon_at(cfg, counters['step'], counters['games'])
    while counters['step'] < cfg['total_steps'] and not (max_games and counters['games'] >= max_games):
        step = counters['step']
        # Act: uniform until learning starts, then epsilon-greedy (no forward pass when exploring).
        if step < cfg['learning_starts'] or np_rng.random() < eps:
            action = int(np_rng.integers(n_actions))
        else:
            action = agent.greedy(obs)
        next_obs, rew, terminated, truncated, info = env.step(action)
        write = cfg['write_prob'] >= 1.0 or np_rng.random() < cfg['write_prob']
        if kind == 'pixels':
            replay.add(action, rew, next_obs, terminated, write=write)
        elif write:
            replay.add(obs, action, rew, next_obs, terminated)
        filled += write
        obs = next_obs
        counters['step'] = step = step + 1

        # Learn: `gradient_steps` updates every `train_every` env steps; copy the target every C steps.
        if step > cfg['learning_starts'] and filled >= min_filled and step % cfg['train_every'] == 0:
            for _ in range(cfg['gradient_steps']):
                agent.update(replay.sample(cfg['batch_size']))
            if agent.updates % cfg['log_every'] < cfg['gradient_steps']:
                logger.scalars(step, epsilon=eps, **agent.losses())
        if step % cfg['target_update_every'] == 0:
            agent.sync_target()
        if cfg['eval_every'] and step % cfg['eval_every'] == 0:
            last_eval, rets = _evaluate(agent, cfg, eval_env, n_actions, step)
            logger.evaluation(step, last_eval['mean'], last_eval['std'], rets)
            if cfg['stop_return'] is not None and last_eval['mean'] >= cfg['stop_return']:
                print('[dqn] evaluation %.1f >= stop_return %s at step %d: stopping' % (
                    last_eval['mean'], cfg['stop_return'], step))
                break
        if step % cfg['checkpoint_every'] == 0:
            want_ckpt = True

        if 'episode' in info:  # a whole game ended (with episodic life, not every lost life)
            counters['games'] += 1
            logger.episode(step, float(info['episode']['r']), int(info['episode']['l']), epsilon=round(eps, 4))
            eps = epsilon_at(cfg, step, counters['games'])
        if terminated or truncated:
            counters['episode'] += 1
            game_over = 'episode' in info
            stop = game_over and stop_signal.requested() is not None
            if game_over and (want_ckpt or stop):
                save(latest, agent, cfg, prep, env, counters, np_rng, replay if save_replay else None, last_eval,
                     wall_s=logger.wall())
                want_ckpt = False
            if stop:
                logger.close()
                print(stop_signal.stopped_line(step, latest))
                return latest
            obs, _ = env.reset()
            if kind == 'pixels':
                replay.start_episode(obs)
        if cfg['eps_schedule'] == 'steps':
            eps = epsilon_at(cfg, step, counters['games'])
        logger.progress(step, agent.updates)

    train_wall = time.time() - t_start
    if last_eval is not None and last_eval['step'] == counters['step']:
        final_eval = last_eval  # just evaluated (stop_return): same policy, same seeds
    elif not cfg['eval_episodes']:
        final_eval = None
    else:
        final_eval, rets = _evaluate(agent, cfg, eval_env, n_actions, counters['step'])
        logger.evaluation(counters['step'], final_eval['mean'], final_eval['std'], rets)
    steps = counters['step'] - step0
    timing = {'train_wall_s': round(train_wall, 3), 'train_steps': steps, 'train_updates': agent.updates - updates0}
    final = save(os.path.join(run_dir, 'final'), agent, cfg, prep, env, counters, np_rng,
                 replay if save_replay else None, final_eval, timing, wall_s=logger.wall())
    logger.close()
    human = atari.human_scores(cfg['env_id'])
    score = ('eval %.1f +- %.1f over %d episodes (eps %.3f)' % (
        final_eval['mean'], final_eval['std'], final_eval['episodes'], cfg['eval_epsilon'])
    ) if final_eval else 'no eval'
    print('[detctl] %s %s: %d steps in %.0f s (%.1f steps/s, %d updates), %s%s -> %s' % (
        cfg['algo'], cfg['env_id'], steps, train_wall, steps / max(train_wall, 1e-9), agent.updates, score,
        '; human: seed %.1f, Nature %.1f' % (human['seed_human'], human['nature_human']) if human else '', final))
    return final
