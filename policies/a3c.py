"""A3C (Mnih et al. 2016): the stochastic baseline the seed compares deterministic control against.

`workers` torch.multiprocessing processes each run their own env copy and a local copy of the network.
Each rollout of up to `n_steps` steps is scored with n-step returns (bootstrapped from V unless the episode
terminated); the loss is policy gradient with advantage + value regression - entropy bonus; gradients are
copied onto the shared parameters and one step of the shared optimiser (Adam or RMSProp whose statistics
live in shared memory) is applied, lock-free (Hogwild). Categorical policy for discrete actions (Atari,
CartPole), Gaussian with state-independent log-std for continuous ones (MuJoCo).

The main process only starts workers, logs their episodes, checkpoints and evaluates. `load_policy` acts
deterministically: argmax of the logits, or the Gaussian mean (clipped to the action box).
"""
import dataclasses
import json
import os
import queue as queue_mod
import signal
import time
from typing import Optional

import gymnasium as gym
import numpy as np
import torch
import torch.multiprocessing as mp

from policies import atari
from policies.atari import AtariOptions
from policies import checkpoint as ckpt
from policies import stop_signal
from policies.config import RunOptions, option
from policies.cpu import flush_denormals, set_training_threads
from policies.checkpoint import load_optimizer_state, optimizer_state
from policies.envs import (discrete_action_spec, discrete_observation_spec, make_discrete_train_env, make_eval_env,
                           obs_kind)
from policies.evaluate import evaluate
from policies.logger import RunLogger
from policies.networks import build_network
from policies.networks_discrete import body_spec


@dataclasses.dataclass
class A3CConfig(AtariOptions, RunOptions):
    """A3C (Mnih et al. 2016): n-step actor-critic, shared optimiser statistics, the A3C paper's conv net."""
    total_steps: int = option(10_000_000, 'env (agent) steps summed over workers')
    workers: int = option(2, 'worker processes (the paper: 16)')
    mp_start: str = option('fork', 'torch.multiprocessing start method', choices=('fork', 'spawn'))
    n_steps: int = option(5, 't_max: steps per rollout before an update')
    gamma: float = option(0.99, 'discount')
    value_coef: float = option(0.5, 'value loss weight')
    entropy_coef: float = option(0.01, 'entropy bonus weight')
    max_grad_norm: float = option(40.0, 'gradient norm clip')
    optimizer: str = option('rmsprop', 'optimiser, its statistics shared across workers', choices=('rmsprop', 'adam'))
    lr: float = option(7e-4, 'learning rate')
    rmsprop_alpha: float = option(0.99, 'RMSProp smoothing')
    rmsprop_eps: float = option(0.1, 'RMSProp epsilon')
    adam_eps: float = option(1e-8, 'Adam epsilon')
    init_log_std: float = option(-0.5, 'initial log std of Gaussian policies')
    cnn_channels: list = option([16, 32], 'conv filter counts (A3C paper)')
    cnn_kernels: list = option([8, 4], 'conv kernel sizes')
    cnn_strides: list = option([4, 2], 'conv strides')
    head_hidden: int = option(256, 'the fully connected layer after the body')
    hidden: list = option([256, 256], 'MLP body for RAM / vector observations')
    activation: str = option('relu', 'MLP body activation', choices=('relu', 'tanh', 'elu'))
    eval_every: int = option(0, 'global steps between main-process evaluations (0: only at the end)')
    eval_episodes: int = option(5, 'episodes per evaluation')
    stop_return: Optional[float] = option(None, "stop once an evaluation's mean reaches this")
    checkpoint_every: int = option(500_000, 'global steps between resumable checkpoints')
    log_every: int = option(100, 'shared updates between loss scalars sent by worker 0')


CONFIG = A3CConfig


# ---- pure pieces (unit-tested) ----

def nstep_returns(rewards, dones, bootstrap, gamma):
    """R_t = r_t + gamma (1 - done_t) R_{t+1}, with R_n = bootstrap (V(s_n), or 0 after a terminal)."""
    out = np.zeros(len(rewards), dtype=np.float32)
    running = float(bootstrap)
    for t in reversed(range(len(rewards))):
        running = rewards[t] + gamma * (1.0 - dones[t]) * running
        out[t] = running
    return out


def a3c_loss(net, obs, actions, returns, value_coef, entropy_coef):
    """-(log pi(a|s) * A) + c_v * A^2 - c_e * H[pi], A = R - V(s) (advantage detached for the policy term)."""
    head, values = net(obs)
    dist = net.distribution(head)
    logp = dist.log_prob(actions)
    entropy = dist.entropy()
    if net.continuous:
        logp, entropy = logp.sum(-1), entropy.sum(-1)
    adv = returns - values
    policy_loss = -(logp * adv.detach()).mean()
    value_loss = adv.pow(2).mean()
    loss = policy_loss + value_coef * value_loss - entropy_coef * entropy.mean()
    return loss, {'policy_loss': policy_loss.detach(), 'value_loss': value_loss.detach(),
                  'entropy': entropy.mean().detach()}


def shared_optimizer(params, cfg):
    """Adam / RMSProp with state created up front and moved to shared memory, so every worker's step
    updates the same moment estimates (the A3C paper's 'shared RMSProp')."""
    params = list(params)
    if cfg['optimizer'] == 'adam':
        # fused: on this CPU torch's sqrt is ~20x slower on zeros (dead units' second moments); the fused
        # kernel is not. Same Adam up to rounding; the state tensors below stay shared.
        opt = torch.optim.Adam(params, lr=cfg['lr'], eps=cfg['adam_eps'], fused=True)
        keys = ('exp_avg', 'exp_avg_sq')
    elif cfg['optimizer'] == 'rmsprop':
        opt = torch.optim.RMSprop(params, lr=cfg['lr'], alpha=cfg['rmsprop_alpha'], eps=cfg['rmsprop_eps'],
                                  foreach=False)
        keys = ('square_avg',)
    else:
        from policies.config import ConfigError
        raise ConfigError('optimizer must be adam or rmsprop, got %r' % cfg['optimizer'])
    for p in params:
        st = opt.state[p]
        st['step'] = torch.zeros(()).share_memory_()
        for k in keys:
            st[k] = torch.zeros_like(p).share_memory_()
    return opt


# ---- envs and policies ----

def make_env(cfg):
    prep = atari.default_preprocessing(cfg['env_id'], cfg)
    return make_discrete_train_env(cfg, prep), prep


class ActorCriticPolicy:
    """Deterministic policy from an actor-critic net: argmax logits / clipped Gaussian mean (env units)."""

    def __init__(self, net, low=None, high=None, manifest=None, action_spec=None):
        self.net = net.eval()
        self.low, self.high = low, high
        self.manifest = manifest or {}
        self.action_spec = action_spec

    @torch.inference_mode()
    def act(self, obs):
        head, _ = self.net(torch.as_tensor(np.asarray(obs)).unsqueeze(0))
        if not self.net.continuous:
            return np.int64(head.argmax(dim=1)[0])
        return to_env_action(head[0].double().numpy(), self.low, self.high)


def to_env_action(a, low, high):
    """Policy acts in [-1, 1]^d; map onto the env's box and clip."""
    return np.clip(low + (np.clip(a, -1.0, 1.0) + 1.0) * 0.5 * (high - low), low, high)


def load_policy(path):
    tensors, manifest = ckpt.load_checkpoint(path)
    net = build_network(manifest['networks']['actor_critic'])
    ckpt.load_module_from(tensors, 'actor_critic', net, path)
    a = manifest['action_spec']
    if net.continuous:
        return ActorCriticPolicy(net, np.asarray(a['low']), np.asarray(a['high']), manifest, action_spec=a)
    return ActorCriticPolicy(net, manifest=manifest)


# ---- the worker: rollout, n-step returns, loss, shared-optimiser step ----

def worker(rank, cfg, spec, shared, opt, global_step, updates, episodes, stop):
    # the main process decides when to stop (on `stop`); a forked worker must not inherit its graceful handler,
    # or the terminate() of a stuck worker would be swallowed. Ctrl-C reaches the whole process group.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    set_training_threads(1)   # and keep freed memory: each update allocates and frees the same buffers
    seed = int(cfg['seed']) + 1000 * (rank + 1)
    torch.manual_seed(seed)
    env, _ = make_env(dict(cfg, seed=seed))
    low = high = None
    if isinstance(env.action_space, gym.spaces.Box):
        low, high = env.action_space.low.astype(np.float64), env.action_space.high.astype(np.float64)
    local = build_network(spec)
    obs, _ = env.reset(seed=seed)
    n, gamma = cfg['n_steps'], cfg['gamma']
    while not stop.is_set() and global_step.value < cfg['total_steps']:
        local.load_state_dict(shared.state_dict())
        obs_buf, act_buf, rew_buf, done_buf = [], [], [], []
        terminated = truncated = False
        with torch.no_grad():
            for _ in range(n):
                head, _ = local(torch.as_tensor(obs).unsqueeze(0))
                a = local.distribution(head).sample()[0]
                env_action = to_env_action(a.double().numpy(), low, high) if local.continuous else int(a)
                next_obs, rew, terminated, truncated, info = env.step(env_action)
                obs_buf.append(obs)
                act_buf.append(a)
                rew_buf.append(float(rew))
                done_buf.append(float(terminated))
                obs = next_obs
                if 'episode' in info:
                    # the run's env step at this episode's end (global_step counts whole rollouts, so add ours)
                    episodes.put(('episode', rank, float(info['episode']['r']), int(info['episode']['l']),
                                  global_step.value + len(rew_buf)))
                if terminated or truncated:
                    break
            bootstrap = 0.0 if terminated else float(local(torch.as_tensor(obs).unsqueeze(0))[1][0])
        if terminated or truncated:
            obs, _ = env.reset()
        returns = nstep_returns(rew_buf, done_buf, bootstrap, gamma)

        with flush_denormals():
            loss, parts = a3c_loss(local, torch.as_tensor(np.stack(obs_buf)), torch.stack(act_buf),
                                   torch.from_numpy(returns), cfg['value_coef'], cfg['entropy_coef'])
            local.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(local.parameters(), cfg['max_grad_norm'])
            for lp, sp in zip(local.parameters(), shared.parameters()):
                sp.grad = lp.grad  # this process's view of the shared params takes the local gradient
            opt.step()
        with global_step.get_lock():
            global_step.value += len(rew_buf)
        with updates.get_lock():
            updates.value += 1
            u = updates.value
        if rank == 0 and u % cfg['log_every'] < cfg['workers']:
            episodes.put(('loss', {k: float(v) for k, v in parts.items()}, global_step.value))
    env.close()


# ---- checkpoints ----

def save(path, net, opt, spec, cfg, prep, env, step, games, eval_result=None, wall_s=None):
    opt_tensors, opt_meta = optimizer_state(opt, 'opt')
    from safetensors.torch import save_file
    state = {**opt_tensors, 'torch_rng': torch.get_rng_state()}
    extra = {
        'train_state.safetensors': lambda p: save_file({k: v.contiguous().clone() for k, v in state.items()}, p),
        'train_state.json': json.dumps({'step': step, 'games': games, 'optim': opt_meta, 'wall_s': wall_s}).encode(),
    }
    if isinstance(env.action_space, gym.spaces.Box):
        from policies.envs import env_spec_for
        specs = env_spec_for(cfg['env_id'], cfg['env_kwargs'], env)
        obs_spec, act_spec = specs['observation_spec'], specs['action_spec']
    else:
        obs_spec = discrete_observation_spec(env, obs_kind(cfg))
        act_spec = discrete_action_spec(env)
    manifest = ckpt.manifest(cfg, {'actor_critic': spec}, obs_spec, act_spec, step, games, None, eval_result,
                             {'network': 'actor_critic', 'dtype': 'float32', 'deterministic': 'argmax / mean'},
                             preprocessing=prep, human_scores=atari.human_scores(cfg['env_id']))
    return ckpt.save_checkpoint(path, ckpt.state_dict_prefixed('actor_critic', net), manifest, extra)


def restore(path, net, opt):
    """Load the shared net's weights and the optimiser's statistics from checkpoint `path` (A3C's workers are
    asynchronous: a resume continues, it does not replay the same steps).
    Returns (train_state, the optimiser with its statistics in shared memory again)."""
    tensors, manifest = ckpt.load_checkpoint(path)
    ckpt.load_module_from(tensors, 'actor_critic', net, path)
    state = json.loads(open(ckpt.check_file(path, 'train_state.json', manifest)).read())
    from safetensors.torch import load_file
    st = load_file(ckpt.check_file(path, 'train_state.safetensors', manifest))
    load_optimizer_state(opt, 'opt', st, state['optim'])
    return state, _reshare(opt)


def _evaluate(net, cfg, eval_env, step):
    low = high = None
    if isinstance(eval_env.action_space, gym.spaces.Box):
        low, high = eval_env.action_space.low.astype(np.float64), eval_env.action_space.high.astype(np.float64)
    # Workers keep updating the shared weights: evaluate (and possibly keep) a frozen copy.
    snapshot = build_network(net.spec)
    snapshot.load_state_dict(net.state_dict())
    rets = evaluate(ActorCriticPolicy(snapshot, low, high), eval_env, cfg['eval_episodes'], seed=cfg['seed'] + 10_000)
    result = {'mean': float(np.mean(rets)), 'std': float(np.std(rets)), 'episodes': len(rets), 'step': step}
    return result, rets, snapshot


def train(cfg):
    torch.set_num_threads(1)
    seed = int(cfg['seed'])
    run_dir = cfg['run_dir']
    kind = obs_kind(cfg)
    env, prep = make_env(cfg)
    eval_env = make_eval_env({'env_id': cfg['env_id'], 'preprocessing': prep, 'env_kwargs': cfg['env_kwargs']})
    if isinstance(env.action_space, gym.spaces.Box):
        action = {'action': 'gaussian', 'act_dim': int(np.prod(env.action_space.shape)),
                  'init_log_std': float(cfg['init_log_std'])}
    else:
        action = {'action': 'categorical', 'act_dim': int(env.action_space.n)}
    spec = {'type': 'actor_critic', 'head_hidden': int(cfg['head_hidden']), **action,
            **body_spec(env.observation_space.shape, cfg, kind)}

    torch.manual_seed(seed)
    shared = build_network(spec)
    shared.spec = spec
    opt = shared_optimizer(shared.parameters(), cfg)
    step, games, wall0 = 0, 0, 0.0
    if cfg.get('resume'):
        state, opt = restore(cfg['resume'], shared, opt)
        step, games, wall0 = state['step'], state['games'], state.get('wall_s') or 0.0
        print('[a3c] resumed %s at step %d' % (cfg['resume'], step))
    shared.share_memory()

    ctx = mp.get_context(cfg['mp_start'])
    global_step = ctx.Value('l', step)
    updates = ctx.Value('l', 0)
    episodes = ctx.Queue()
    stop = ctx.Event()
    procs = [ctx.Process(target=worker, args=(r, cfg, spec, shared, opt, global_step, updates, episodes, stop),
                         daemon=True) for r in range(int(cfg['workers']))]
    for p in procs:
        p.start()

    logger = RunLogger(run_dir, cfg, cfg['total_steps'], tensorboard=cfg['tensorboard'],
                       progress=cfg['progress'], start_step=step, start_wall=wall0)
    latest = os.path.join(run_dir, 'checkpoints', 'latest')
    t_start, step0 = time.time(), step
    next_eval = step + cfg['eval_every'] if cfg['eval_every'] else None
    next_ckpt = step + cfg['checkpoint_every']
    last_eval = solved = None
    try:
        while any(p.is_alive() for p in procs):
            try:
                item = episodes.get(timeout=0.2)
                if item[0] == 'episode':
                    games += 1
                    logger.episode(item[4], item[2], item[3], worker=item[1])
                else:
                    logger.scalars(item[2], **item[1])
            except queue_mod.Empty:
                pass
            step = global_step.value
            logger.progress(step, updates.value)
            if stop_signal.requested() is not None:
                break
            if next_eval is not None and step >= next_eval:
                next_eval += cfg['eval_every']
                last_eval, rets, snapshot = _evaluate(shared, cfg, eval_env, step)
                logger.evaluation(step, last_eval['mean'], last_eval['std'], rets)
                if cfg['stop_return'] is not None and last_eval['mean'] >= cfg['stop_return']:
                    print('[a3c] evaluation %.1f >= stop_return %s at step %d: stopping' % (
                        last_eval['mean'], cfg['stop_return'], step))
                    solved = snapshot
                    stop.set()
            if step >= next_ckpt:
                next_ckpt += cfg['checkpoint_every']
                save(latest, shared, opt, spec, cfg, prep, env, step, games, last_eval, wall_s=logger.wall())
    finally:
        stop.set()
        deadline = time.time() + 30
        while any(p.is_alive() for p in procs) and time.time() < deadline:
            try:  # drain, or a worker blocks on exit flushing its queue
                episodes.get(timeout=0.1)
            except queue_mod.Empty:
                pass
        for p in procs:
            if p.is_alive():
                p.terminate()
            p.join()
    bad = [p.exitcode for p in procs if p.exitcode not in (0, None)]
    if bad:
        raise RuntimeError('a3c: %d worker(s) failed (exit codes %s)' % (len(bad), bad))
    step = global_step.value
    wall = time.time() - t_start
    if stop_signal.requested() is not None and solved is None:
        save(latest, shared, opt, spec, cfg, prep, env, step, games, last_eval, wall_s=logger.wall())
        logger.close()
        print(stop_signal.stopped_line(step, latest))
        return latest
    if solved is not None:  # the final checkpoint is exactly the evaluated weights (and their step count)
        shared.load_state_dict(solved.state_dict())
        final_eval = last_eval
        step = last_eval['step']
    else:
        final_eval, rets, _ = _evaluate(shared, cfg, eval_env, step)
        logger.evaluation(step, final_eval['mean'], final_eval['std'], rets)
    final = save(os.path.join(run_dir, 'final'), shared, opt, spec, cfg, prep, env, step, games, final_eval,
                 wall_s=logger.wall())
    logger.close()
    print('[detctl] a3c %s: %d steps in %.0f s (%.1f steps/s, %d workers), eval %.1f +- %.1f over %d episodes -> %s'
          % (cfg['env_id'], step - step0, wall, (step - step0) / max(wall, 1e-9), cfg['workers'],
             final_eval['mean'], final_eval['std'], final_eval['episodes'], final))
    return final


def _reshare(opt):
    """After load_state_dict the optimiser state tensors are fresh copies: move them to shared memory."""
    for st in opt.state.values():
        for k, v in st.items():
            if torch.is_tensor(v):
                st[k] = v.share_memory_()
    return opt
