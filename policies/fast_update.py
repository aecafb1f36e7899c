"""Fast path for `DDPG.update`: the same update, written out by hand for a CPU.

At 400-300 nets and batch 256 a TD3 update is ~0.8 GFLOP, i.e. ~1 ms of AMX bf16 work, but the plain
autograd update spends most of its time in per-op overhead (autograd graph, dtype casts, one kernel per
tensor). This module computes exactly the plain path's quantities (`policies.ddpg.DDPG.update`: same
targets, same losses, same trick flags, same RNG draws, same Adam) with:

- the forward and backward passes of the MLPs written out (no autograd graph), gradients written straight
  into preallocated `.grad` buffers;
- twin critics (and their targets) as ONE batched matmul: their parameters are stacked into one tensor per
  layer and the nn.Module parameters become views into it, so optimisers, checkpoints and `act()` see the
  same fp32 tensors as before;
- `precision='bf16'`: the hidden->hidden layers (~96 % of the FLOPs) multiply in bf16 (AMX, AVX512-BF16) with fp32
  accumulation, from bf16 copies of the fp32 master weights, re-derived only after the masters changed
  (Adam step, target sync, checkpoint load); the first layer
  (observations, actions) and the last layer (Q values, actions) stay fp32, so Q targets and TD errors are
  never rounded to bf16. `precision='fp32'` runs everything in fp32 (same math as the plain path up to
  summation order);
- one fused Adam kernel per optimiser, one foreach op per target sync.

Only ReLU MLPs of the shape built by `policies.networks.Actor/Critic` are handled (`check_supported`).
"""
import torch
from torch import nn

from policies.td_targets import smoothed_action, td_target  # the trick definitions, written once

BF16 = torch.bfloat16
F32 = torch.float32
relu_backward = torch.ops.aten.threshold_backward.default   # grad * (x > 0) in one kernel


def _linears(module):
    return [m for m in module.net if isinstance(m, nn.Linear)]


def check_supported(agent):
    """The fast path covers ReLU MLP actors/critics (the only kind `policies.networks` builds for DDPG)."""
    for name, m in agent.modules().items():
        hidden_acts = [type(x) for x in m.net if not isinstance(x, (nn.Linear, nn.Tanh))]
        if any(a is not nn.ReLU for a in hidden_acts):
            raise ValueError('fast_path handles ReLU MLPs only; %s has %s (use fast_path: off)' % (
                name, hidden_acts))


class MLPStack:
    """k same-shaped ReLU MLPs evaluated as one batched matmul per layer.

    W[l]: (k, out, in) and b[l]: (k, out) own the fp32 master parameters; each module's Linear parameters are
    re-pointed to views W[l][i], b[l][i]. `dtypes[l]` is the compute dtype of layer l."""

    def __init__(self, modules, dtypes, grads):
        linears = [_linears(m) for m in modules]
        self.k = len(modules)
        self.W, self.b, self.gW, self.gb = [], [], [], []
        for l in range(len(linears[0])):
            W = torch.stack([lin[l].weight.detach() for lin in linears]).contiguous()
            b = torch.stack([lin[l].bias.detach() for lin in linears]).contiguous()
            for i, lin in enumerate(linears):
                lin[l].weight.data = W[i]
                lin[l].bias.data = b[i]
            self.W.append(W)
            self.b.append(b)
            if grads:
                self.gW.append(torch.zeros_like(W))
                self.gb.append(torch.zeros_like(b))
        self.linears = linears
        self.dtypes = dtypes
        self.attach_grads()
        # bf16 copies of the layers that compute in bf16. (A pre-transposed (in, out) copy multiplies ~15 %
        # faster in the forward, but the transposing cast costs more than that saves.)
        self.low = [l for l, d in enumerate(dtypes) if d != F32]
        self.W16 = {l: torch.empty_like(self.W[l], dtype=dtypes[l]) for l in self.low}
        self.b16 = {l: torch.empty_like(self.b[l], dtype=dtypes[l]) for l in self.low}
        self.stale = True     # the bf16 copies lag the masters (see refresh)

    def attach_grads(self):
        if self.gW:
            for l in range(len(self.W)):
                for i, lin in enumerate(self.linears):
                    lin[l].weight.grad = self.gW[l][i]
                    lin[l].bias.grad = self.gb[l][i]

    def params(self):
        return self.W + self.b

    def refresh(self):
        """Re-derive the bf16 copies from the fp32 masters if anything changed the masters since the last
        time (whoever changes them sets `stale`: FastUpdate after its Adam steps and syncs, `invalidate` after
        a checkpoint load). forward() calls it, so no product reads an old copy; backward() follows its
        forward() with no step in between."""
        if not (self.low and self.stale):
            return
        torch._foreach_copy_([self.W16[l] for l in self.low] + [self.b16[l] for l in self.low],
                             [self.W[l] for l in self.low] + [self.b[l] for l in self.low])
        self.stale = False

    def weight(self, l, k):
        W = self.W16[l] if l in self.W16 else self.W[l]
        b = self.b16[l] if l in self.b16 else self.b[l]
        return (W, b) if k == self.k else (W[:k], b[:k])

    def forward(self, x, k=None):
        """x: (B, in) fp32, shared by the k nets -> (pre-activation output (k, B, out) fp32, layer inputs)."""
        k = k or self.k
        self.refresh()      # no-op unless the masters changed since the copies were made
        h = x.unsqueeze(0).expand(k, *x.shape)
        inputs = []
        last = len(self.W) - 1
        for l in range(last + 1):
            dtype = self.dtypes[l]
            if h.dtype != dtype:
                h = h.to(dtype)
            inputs.append(h)
            W, b = self.weight(l, k)
            h = torch.baddbmm(b.unsqueeze(1), h, W.transpose(1, 2))
            if l < last:
                h = h.relu_()
        return h, inputs

    def backward(self, g, inputs, weight_grads=True, input_grad=False):
        """g: d loss / d output (k, B, out) fp32. Writes weight grads into self.gW/gb (if asked) and
        returns d loss / d x (k, B, in) fp32 (if asked). `inputs` are forward()'s layer inputs; a ReLU's
        mask is taken from the next layer's input (relu(z) > 0 iff z > 0, also after rounding to bf16)."""
        k = g.shape[0]
        for l in range(len(self.W) - 1, -1, -1):
            dtype = self.dtypes[l]
            if g.dtype != dtype:
                g = g.to(dtype)
            a = inputs[l]
            if weight_grads:
                gW = self.gW[l] if k == self.k else self.gW[l][:k]
                gb = self.gb[l] if k == self.k else self.gb[l][:k]
                if dtype == F32:
                    torch.bmm(g.transpose(1, 2), a, out=gW)
                else:
                    gW.copy_(torch.bmm(g.transpose(1, 2), a))
                torch.sum(g, 1, dtype=F32, out=gb)
            if l == 0 and not input_grad:
                return None
            W, _ = self.weight(l, k)
            g = torch.bmm(g, W)
            if l > 0:
                g = relu_backward(g, a if a.dtype == g.dtype else a.to(g.dtype), 0)
        return g.float()


class FusedAdam:
    """`torch.optim.Adam(fused=True).step()` without its per-call Python bookkeeping: the same two kernels
    (step counters += 1, then `_fused_adam_`) on the optimiser's own state, so state_dicts, checkpoints and
    resume are unchanged. Falls back to `opt.step()` for the first step (which creates the state) and for
    options it does not cover."""

    def __init__(self, opt):
        self.opt = opt
        self.cache = None

    def _lists(self):
        opt = self.opt
        if self.cache is not None and self.cache[0] is opt.state and self.cache[1] is opt.param_groups:
            return self.cache[2]
        groups = []
        for g in opt.param_groups:
            if g['amsgrad'] or g['maximize'] or g.get('capturable') or g.get('decoupled_weight_decay') \
                    or not g.get('fused'):
                return None
            states = [opt.state.get(p) for p in g['params']]
            if not all(states):
                return None
            groups.append((g, g['params'], [p.grad for p in g['params']], [s['exp_avg'] for s in states],
                           [s['exp_avg_sq'] for s in states], [s['step'] for s in states]))
        self.cache = (opt.state, opt.param_groups, groups)
        return groups

    def step(self):
        groups = self._lists()
        if groups is None:
            self.opt.step()
            return
        for g, params, grads, exp_avgs, exp_avg_sqs, steps in groups:
            torch._foreach_add_(steps, 1)
            torch._fused_adam_(params, grads, exp_avgs, exp_avg_sqs, [], steps, amsgrad=False, lr=g['lr'],
                               beta1=g['betas'][0], beta2=g['betas'][1], weight_decay=g['weight_decay'],
                               eps=g['eps'], maximize=False, grad_scale=None, found_inf=None)


class FastUpdate:
    """Owns the stacked views of one DDPG agent's networks; `update(batch)` == DDPG's plain update."""

    def __init__(self, agent, precision='bf16'):
        check_supported(agent)
        self.agent = agent
        self.precision = precision
        cfg = agent.cfg
        n_layers = len(_linears(agent.actor))
        if precision == 'bf16':
            dtypes = [F32] + [BF16] * (n_layers - 2) + [F32]
        elif precision == 'fp32':
            dtypes = [F32] * n_layers
        else:
            raise ValueError('fast_path precision must be bf16 or fp32, got %r' % precision)
        critics = [agent.critic1] + ([agent.critic2] if agent.critic2 is not None else [])
        critic_targets = [agent.critic1_target] + ([agent.critic2_target] if agent.critic2 is not None else [])
        self.actor = MLPStack([agent.actor], dtypes, grads=True)
        self.critic = MLPStack(critics, dtypes, grads=True)
        self.actor_t = MLPStack([agent.actor_target], dtypes, grads=False)
        self.anchor = MLPStack([agent.anchor], dtypes, grads=False) if agent.anchor is not None else None
        self.critic_t = MLPStack(critic_targets, dtypes, grads=False)
        self.obs_dim = _linears(agent.actor)[0].in_features
        self.actor_adam = FusedAdam(agent.actor_opt)
        self.critic_adam = FusedAdam(agent.critic_opt)
        self.scale = agent.actor.action_scale
        self.bias = agent.actor.action_bias
        self.smoothing_scale = cfg['smoothing_noise'] * agent.scale
        self.smoothing_clip = cfg['smoothing_clip'] * agent.scale

    def reattach(self):
        """After something replaced .grad (e.g. zero_grad(set_to_none=True)), point it at our buffers."""
        self.actor.attach_grads()
        self.critic.attach_grads()

    def actor_forward(self, stack, obs):
        z, inputs = stack.forward(obs)
        u = torch.tanh(z[0])
        return torch.addcmul(self.bias, u, self.scale), u, inputs

    @torch.no_grad()
    def update(self, batch):
        agent, cfg = self.agent, self.agent.cfg
        obs, act, rew, next_obs, done = (batch[k] for k in ('obs', 'act', 'rew', 'next_obs', 'done'))
        B = obs.shape[0]

        # Critic: regress Q(s, a) onto the (smoothed, clipped double-Q) target -- as DDPG.update.
        next_act, _, _ = self.actor_forward(self.actor_t, next_obs)
        if cfg['target_smoothing']:
            noise = torch.randn_like(next_act) * self.smoothing_scale
            next_act = smoothed_action(next_act, noise, self.smoothing_clip, agent.low, agent.high)
        q_next, _ = self.critic_t.forward(torch.cat([next_obs, next_act], dim=-1))
        q_next = q_next.squeeze(-1)
        y = td_target(rew, done, cfg['gamma'], q_next[0], q_next[1] if self.critic.k > 1 else None)
        q, inputs = self.critic.forward(torch.cat([obs, act], dim=-1))
        diff = q.squeeze(-1) - y
        critic_loss = diff.square().mean(1).sum()          # sum over twins of each MSE
        self.critic.backward(diff.mul_(2.0 / B).unsqueeze(-1), inputs)
        self.critic_adam.step()
        self.critic.stale = True
        agent.critic_updates += 1
        agent.last['critic_loss'] = critic_loss
        agent.last['q1'] = q[0, :, 0]

        # Actor: ascend Q1(s, mu(s)), every `policy_delay` critic updates once the critic warm-up is over.
        if agent.critic_updates % cfg['policy_delay'] == 0:
            if agent.critic_updates > cfg['critic_warmup']:
                self.actor_step(obs)
            if cfg['target_sync'] == 'soft':
                self.soft_sync(cfg['tau'])
        if cfg['target_sync'] == 'hard' and agent.critic_updates % cfg['hard_sync_every'] == 0:
            torch._foreach_copy_(self.actor_t.params() + self.critic_t.params(),
                                 self.actor.params() + self.critic.params())
            self.actor_t.stale = self.critic_t.stale = True

    def actor_step(self, obs):
        agent, B = self.agent, obs.shape[0]
        a, u, a_inputs = self.actor_forward(self.actor, obs)
        q1, c_inputs = self.critic.forward(torch.cat([obs, a], dim=-1), k=1)
        q_scale = 1.0 if self.anchor is None else 1.0 / float(q1.abs().mean())
        agent.last['actor_loss'] = -q1.mean() * q_scale
        g_q = torch.full_like(q1, -q_scale / B)             # d(-mean Q1 * q_scale)/dQ1
        g_x = self.critic.backward(g_q, c_inputs, weight_grads=False, input_grad=True)
        g_a = g_x[0, :, self.obs_dim:]
        if self.anchor is not None:                         # + beta mean(((a - a0) / scale)^2)
            beta = agent.anchor_weight()
            d = (a - self.actor_forward(self.anchor, obs)[0]).div_(self.scale)
            agent.last['actor_loss'] = agent.last['actor_loss'] + beta * float(d.square().mean())
            g_a = g_a + d.div_(self.scale).mul_(2.0 * beta / d.numel())
        g_z = (g_a * self.scale).mul_(1.0 - u * u).unsqueeze(0)   # through a = bias + scale * tanh(z)
        self.actor.backward(g_z, a_inputs)
        self.actor_adam.step()
        self.actor.stale = True
        agent.actor_updates += 1

    def soft_sync(self, tau):
        targets = self.actor_t.params() + self.critic_t.params()
        torch._foreach_mul_(targets, 1.0 - tau)             # same ops as ddpg.soft_update, fewer kernels
        torch._foreach_add_(targets, self.actor.params() + self.critic.params(), alpha=tau)
        self.actor_t.stale = self.critic_t.stale = True

    def invalidate(self):
        """The fp32 masters were changed from outside (checkpoint load): re-derive every bf16 copy."""
        for stack in (self.actor, self.critic, self.actor_t, self.critic_t, self.anchor):
            if stack is not None:
                stack.stale = True
