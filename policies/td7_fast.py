"""Fast path for `TD7.train_step`: the same update, written out by hand for a CPU.

A TD7 update at the published sizes (256-wide encoders, actor and twin critics, batch 256) is ~2.6 GFLOP of
small matmuls; the plain autograd update (policies/td7.py) loses ~40 % of a core's fp32 matmul rate to the
autograd graph, concatenations, ELU's slow expm1 kernel and per-op allocations. This module computes the plain
path's quantities (same targets, losses, priorities, clipping range, RNG draws and Adam) with:

- the forward and backward passes of f, g, the actor and the twin critics written out (no autograd graph),
  gradients written straight into preallocated `.grad` buffers, every activation in a reused buffer;
- ELU, AvgL1Norm, ReLU and tanh backward by hand; ELU forward as max(x, 0) + exp(min(x, 0)) - 1 (torch's exp
  is vectorised, its expm1 is not: ~1.5x faster, within ~1 ulp of 1 of expm1);
- no concatenation where a split matmul does: W [h, zs] = W_h h + W_zs zs. The embedding pair [zsa, zs] that
  the critics read is written by the encoders straight into the two halves of one buffer. The fixed g's
  first-layer product with zs is computed once and shared by the critic target and the actor step;
- each twin critic as its own 2-D matmul (a batch-2 bmm measured ~20 % slower than two mm's on this kind of
  CPU), each twin's activations in its own row of a (2, batch, hidden) buffer;
- only the gradients the update needs: no critic weight gradients in the actor step, no input gradients
  into data, into the fixed embeddings zs, or into the first layers;
- one fused Adam kernel per optimiser (fast_update.FusedAdam), one foreach copy per target refresh;
- `threads: 2`: two threads, each op single-threaded, instead of splitting every op in two: the encoder step
  runs beside the critic target (it reads only the learning encoder; the targets read the fixed ones), and
  twin beside twin in the critic and actor steps (the sums over the twins stay on one thread, in twin
  order), so the bytes are the one-thread path's; small ops split over two threads gain little;
- `precision='bf16'` (CPUs with hardware bf16): the hidden->hidden products (f's and g's middle layers, the actor's and
  critics' middle layers) multiply in bf16 from bf16 copies of the fp32 masters, re-derived after anything
  changed the masters; the layers reading observations or actions, and those producing zs, zsa, actions and
  Q values, stay fp32, so embeddings, targets and TD errors are not rounded to bf16.

The networks' parameters stay where policies.sale put them (no re-pointing): checkpoints, the served policy
and the explorer's numpy views see the same tensors as on the plain path.
"""
import queue
import threading
import weakref

import torch

from policies.fast_update import BF16, F32, FusedAdam
from policies.lap import LAPReplay, lap_huber, lap_priority

_elu_backward = torch.ops.aten.elu_backward.grad_input
_relu_backward = torch.ops.aten.threshold_backward.grad_input
EPS = 1e-8   # policies.sale.avg_l1_norm's floor


class Workspace:
    """Named fp32 buffers, allocated on first use and reused by every later update."""

    def __init__(self):
        self.bufs = {}
        self.lock = threading.Lock()

    def __call__(self, name, *shape):
        t = self.bufs.get(name)
        if t is None or t.shape != shape:
            with self.lock:   # both twins' threads may ask for their shared (2, ...) buffer first at once
                t = self.bufs.get(name)
                if t is None or t.shape != shape:
                    t = self.bufs[name] = torch.empty(shape)
        return t


class Bf16Copies:
    """bf16 copies of fp32 master parameters, re-derived when a master changed: its version counter moved
    (copy_, load_state_dict, target refresh) or `mark` was called (the fused Adam kernel does not bump it)."""

    def __init__(self):
        self.copies = {}   # id(master) -> [master, copy, version seen]

    def view(self, master, w):
        """The bf16 view of `w` (a view into `master`) with `w`'s shape, strides and offset."""
        entry = self.copies.get(id(master))
        if entry is None:
            entry = self.copies[id(master)] = [master, torch.empty_like(master, dtype=BF16), -1]
        return entry[1].as_strided(w.size(), w.stride(), w.storage_offset() - master.storage_offset())

    def mark(self, params):
        for p in params:
            entry = self.copies.get(id(p))
            if entry is not None:
                entry[2] = -1

    def refresh(self):
        for entry in self.copies.values():
            master, copy, seen = entry
            if master._version != seen or seen < 0:
                copy.copy_(master.detach())
                entry[2] = master._version


class Dense:
    """y = x @ W + b over an (in, out) view W of a master weight (nn.Linear's weight.t() or one twin's slab,
    possibly a block of its input rows), with gradient views gW, gb into the preallocated .grad buffers.
    `low`: the bf16 view of W to multiply with, or None (fp32)."""

    def __init__(self, W, b, gW=None, gb=None, low=None):
        self.W, self.b, self.gW, self.low = W, b, gW, low
        self.gb = gb.view(-1) if gb is not None else None

    def forward(self, x, out):
        if self.low is None:
            return torch.addmm(self.b, x, self.W, out=out) if self.b is not None else torch.mm(x, self.W, out=out)
        y = torch.mm(x.to(BF16), self.low)
        return torch.add(self.b, y, out=out) if self.b is not None else out.copy_(y)

    def accumulate(self, x, out):
        """out += x @ W (the other block of a split input)."""
        if self.low is None:
            return torch.addmm(out, x, self.W, out=out)   # measured ~10 % faster than out.addmm_
        return out.add_(torch.mm(x.to(BF16), self.low))

    def grad_weight(self, x, g):
        """gW = x^T g, gb = sum_rows g (written, not accumulated)."""
        if self.low is None:
            if self.gW.stride(0) == 1:   # nn.Linear's (out, in) gradient: g^T x measured ~7 % faster into it
                torch.mm(g.t(), x, out=self.gW.t())
            else:
                torch.mm(x.t(), g, out=self.gW)
        else:
            self.gW.copy_(torch.mm(x.to(BF16).t(), g.to(BF16)))
        if self.gb is not None:
            torch.sum(g, 0, out=self.gb)

    def grad_input(self, g, out, accumulate=False):
        """out (+)= g @ W^T."""
        if self.low is None:
            return torch.addmm(out, g, self.W.t(), out=out) if accumulate else torch.mm(g, self.W.t(), out=out)
        y = torch.mm(g.to(BF16), self.low.t())
        return out.add_(y) if accumulate else out.copy_(y)


def _linear(lin, low=None, cols=None, bias=True):
    """Dense for an nn.Linear, optionally for the input columns `cols` only (a split input)."""
    W = lin.weight if cols is None else lin.weight[:, cols]
    gW = None if lin.weight.grad is None else (lin.weight.grad if cols is None else lin.weight.grad[:, cols])
    b = lin.bias if bias else None
    gb = lin.bias.grad if bias else None
    return Dense(W.detach().t(), None if b is None else b.detach(), None if gW is None else gW.t(), gb,
                 None if low is None else low.view(lin.weight, W.detach().t()))


def elu_(x, tmp):
    """x <- elu(x) = max(x, 0) + exp(min(x, 0)) - 1, in place (tmp: scratch of x's shape)."""
    torch.clamp_max(x, 0.0, out=tmp).exp_().sub_(1.0)
    return x.clamp_min_(0.0).add_(tmp)


def elu_backward_(g, y):
    """g <- d elu / dx * g, from the ELU's output y."""
    return _elu_backward(g, 1.0, 1, 1, True, y, grad_input=g)


def avg_l1_norm_forward(x, out, tmp):
    """out <- policies.sale.avg_l1_norm(x) over the last dim; -> (scale m, active) for the backward, where
    active marks the rows whose mean |x| was at or above the floor (the clamp passes gradient there)."""
    m = torch.abs(x, out=tmp).mean(-1, keepdim=True)
    active = (m >= EPS).to(F32)
    m.clamp_min_(EPS)
    torch.div(x, m, out=out)
    return m, active


def avg_l1_norm_backward(g, y, m, active, out, tmp):
    """out <- d avg_l1_norm / dx * g, from its output y:  (g - sign(y) * active * mean(g * y)) / m."""
    s = torch.mul(g, y, out=tmp).mean(-1, keepdim=True).mul_(active)
    torch.addcmul(g, torch.sign(y, out=tmp), s, value=-1.0, out=out)
    return out.div_(m)


class EncoderPass:
    """f and g of one policies.sale.Encoder, forward and backward over workspace buffers."""

    def __init__(self, encoder, ws, low=None):
        f, g = encoder.state, encoder.state_action
        self.ws = ws
        self.zs_dim, self.hidden = f.zs3.out_features, f.zs1.out_features
        self.f = [_linear(f.zs1), _linear(f.zs2, low), _linear(f.zs3)]
        self.g_zs = _linear(g.zsa1, low, cols=slice(0, self.zs_dim))
        self.g_act = _linear(g.zsa1, cols=slice(self.zs_dim, None), bias=False)
        self.g = [_linear(g.zsa2, low), _linear(g.zsa3)]

    def f_forward(self, tag, x, out):
        """out <- zs = f(x); -> what f_backward needs."""
        ws, rows, H = self.ws, x.shape[0], self.hidden
        tmp = ws(tag + 'f.tmp', rows, H)
        a1 = elu_(self.f[0].forward(x, ws(tag + 'f.a1', rows, H)), tmp)
        a2 = elu_(self.f[1].forward(a1, ws(tag + 'f.a2', rows, H)), tmp)
        p3 = self.f[2].forward(a2, ws(tag + 'f.p3', rows, self.zs_dim))
        m, active = avg_l1_norm_forward(p3, out, ws(tag + 'f.ztmp', rows, self.zs_dim))
        return x, a1, a2, out, m, active

    def f_backward(self, tag, acts, g_zs, rows):
        """Weight gradients of f from d loss / d zs of the first `rows` rows of the forward."""
        x, a1, a2, zs, m, active = (t[:rows] for t in acts)
        ws, H = self.ws, self.hidden
        g = avg_l1_norm_backward(g_zs, zs, m, active, ws(tag + 'f.g3', rows, self.zs_dim),
                                 ws(tag + 'f.gtmp', rows, self.zs_dim))
        self.f[2].grad_weight(a2, g)
        g = elu_backward_(self.f[2].grad_input(g, ws(tag + 'f.g2', rows, H)), a2)
        self.f[1].grad_weight(a1, g)
        g = elu_backward_(self.f[1].grad_input(g, ws(tag + 'f.g1', rows, H)), a1)
        self.f[0].grad_weight(x, g)

    def g_first(self, zs, out):
        """out <- zs @ W_zs + b of g's first layer (the part that does not read the action)."""
        return self.g_zs.forward(zs, out)

    def g_forward(self, tag, first, act, out):
        """out <- zsa = g(zs, act), given g_first(zs); -> what g_backward needs."""
        ws, rows, H = self.ws, act.shape[0], self.hidden
        tmp = ws(tag + 'g.tmp', rows, H)
        c1 = elu_(torch.addmm(first, act, self.g_act.W, out=ws(tag + 'g.c1', rows, H)), tmp)
        c2 = elu_(self.g[0].forward(c1, ws(tag + 'g.c2', rows, H)), tmp)
        self.g[1].forward(c2, out)
        return c1, c2

    def g_backward(self, tag, acts, zs, act, g_zsa, weights, wrt):
        """Backward of g from d loss / d zsa: weight gradients if `weights`; returns d loss / d `wrt`
        ('zs' or 'act')."""
        c1, c2 = acts
        ws, rows, H = self.ws, g_zsa.shape[0], self.hidden
        if weights:
            self.g[1].grad_weight(c2, g_zsa)
        g = elu_backward_(self.g[1].grad_input(g_zsa, ws(tag + 'g.g2', rows, H)), c2)
        if weights:
            self.g[0].grad_weight(c1, g)
        g = elu_backward_(self.g[0].grad_input(g, ws(tag + 'g.g1', rows, H)), c1)
        if weights:
            self.g_zs.grad_weight(zs, g)
            self.g_act.grad_weight(act, g)
        if wrt == 'zs':
            return self.g_zs.grad_input(g, ws(tag + 'g.gzs', rows, self.zs_dim))
        return self.g_act.grad_input(g, ws(tag + 'g.gact', rows, act.shape[1]))


class ActorPass:
    """policies.sale.SaleActor: l0 -> AvgL1Norm -> [., zs] -> l1 relu -> l2 relu -> l3 tanh."""

    def __init__(self, actor, ws, low=None):
        self.ws = ws
        self.hidden = actor.l0.out_features
        self.l0 = _linear(actor.l0)
        sale = actor.l1.in_features > self.hidden
        self.l1 = _linear(actor.l1, low, cols=slice(0, self.hidden) if sale else None)
        self.l1_zs = _linear(actor.l1, low, cols=slice(self.hidden, None), bias=False) if sale else None
        self.l2 = _linear(actor.l2, low)
        self.l3 = _linear(actor.l3)
        self.act_dim = actor.l3.out_features

    def forward(self, tag, obs, zs):
        """-> (pi = tanh(...), what backward needs)."""
        ws, rows, H = self.ws, obs.shape[0], self.hidden
        p0 = self.l0.forward(obs, ws(tag + 'pi.p0', rows, H))
        h0 = ws(tag + 'pi.h0', rows, H)
        m, active = avg_l1_norm_forward(p0, h0, ws(tag + 'pi.tmp', rows, H))
        r1 = self.l1.forward(h0, ws(tag + 'pi.r1', rows, H))
        if self.l1_zs is not None:
            self.l1_zs.accumulate(zs, r1)
        r1.relu_()
        r2 = self.l2.forward(r1, ws(tag + 'pi.r2', rows, H)).relu_()
        pi = self.l3.forward(r2, ws(tag + 'pi.out', rows, self.act_dim)).tanh_()
        return pi, (obs, zs, h0, m, active, r1, r2, pi)

    def backward(self, tag, acts, g_pi):
        """Weight gradients from d loss / d pi."""
        obs, zs, h0, m, active, r1, r2, pi = acts
        ws, rows, H = self.ws, obs.shape[0], self.hidden
        g = g_pi.mul_(1.0 - pi * pi)
        self.l3.grad_weight(r2, g)
        g = self.l3.grad_input(g, ws(tag + 'pi.g2', rows, H))
        g = _relu_backward(g, r2, 0, grad_input=g)
        self.l2.grad_weight(r1, g)
        g = self.l2.grad_input(g, ws(tag + 'pi.g1', rows, H))
        g = _relu_backward(g, r1, 0, grad_input=g)
        self.l1.grad_weight(h0, g)
        if self.l1_zs is not None:
            self.l1_zs.grad_weight(zs, g)
        g = self.l1.grad_input(g, ws(tag + 'pi.g0', rows, H))
        g = avg_l1_norm_backward(g, h0, m, active, g, ws(tag + 'pi.tmp', rows, H))
        self.l0.grad_weight(obs, g)


class CriticPass:
    """policies.sale.TwinCritic: per twin k, [s, a] W0 -> AvgL1Norm -> [., zsa, zs] W1 elu -> W2 elu -> W3."""

    def __init__(self, critic, ws, obs_dim, low=None):
        self.ws = ws
        W, b = [w.detach() for w in critic.weights], [x.detach() for x in critic.biases]
        gW = [w.grad for w in critic.weights]
        gb = [x.grad for x in critic.biases]
        grad = lambda t, *ix: None if t is None else t[ix]
        lo = lambda l, w: None if low is None else low.view(critic.weights[l], w)
        self.hidden = H = W[0].shape[2]
        self.emb_dim = W[1].shape[1] - H
        self.obs_dim = obs_dim
        self.l0, self.l0_act, self.l1, self.l1_emb, self.l1_zsa, self.l2, self.l3 = ([] for _ in range(7))
        for k in range(2):
            self.l0.append(Dense(W[0][k], b[0][k], grad(gW[0], k), grad(gb[0], k)))
            self.l0_act.append(Dense(W[0][k, obs_dim:], None))        # d Q / d action only
            self.l1.append(Dense(W[1][k, :H], b[1][k], grad(gW[1], k, slice(0, H)), grad(gb[1], k),
                                 lo(1, W[1][k, :H])))
            if self.emb_dim:
                self.l1_emb.append(Dense(W[1][k, H:], None, grad(gW[1], k, slice(H, None)), None,
                                         lo(1, W[1][k, H:])))
                zsa = W[1][k, H:H + self.emb_dim // 2]                # d Q / d zsa only (zs is fixed)
                self.l1_zsa.append(Dense(zsa, None, low=lo(1, zsa)))
            self.l2.append(Dense(W[2][k], b[2][k], grad(gW[2], k), grad(gb[2], k), lo(2, W[2][k])))
            self.l3.append(Dense(W[3][k], b[3][k], grad(gW[3], k), grad(gb[3], k)))

    def forward_twin(self, tag, k, x, emb):
        """-> (twin k's Q (rows, 1), what backward_twin needs), from x = [s, a] (rows, obs+act) and emb = [zsa,
        zs] or None. Q is row k of the (2, rows, 1) buffer `tag`q.out; the twins share no buffer row, so the
        two can run on two threads at once."""
        ws, rows, H = self.ws, x.shape[0], self.hidden
        p0, h0, e1, e2, tmp = (ws(tag + 'q.' + n, 2, rows, H)[k] for n in ('p0', 'h0', 'e1', 'e2', 'tmp'))
        m, active = avg_l1_norm_forward(self.l0[k].forward(x, p0), h0, tmp)
        self.l1[k].forward(h0, e1)
        if emb is not None:
            self.l1_emb[k].accumulate(emb, e1)
        elu_(e1, tmp)
        elu_(self.l2[k].forward(e1, e2), tmp)
        q = self.l3[k].forward(e2, ws(tag + 'q.out', 2, rows, 1)[k])
        return q, (x, emb, h0, m, active, e1, e2)

    def backward_twin(self, tag, k, acts, g_q, weights=True):
        """From d loss / d Q_k (rows, 1): twin k's weight gradients if `weights`; leaves d loss / d (layer 1's
        output) in row k of `tag`q.g1 and d loss / d (layer 0's output) in row k of `tag`q.g0 for input_grads."""
        x, emb, h0, m, active, e1, e2 = acts
        ws, rows, H = self.ws, x.shape[0], self.hidden
        g2, g1, g0, tmp = (ws(tag + 'q.' + n, 2, rows, H)[k] for n in ('g2', 'g1', 'g0', 'tmp'))
        if weights:
            self.l3[k].grad_weight(e2, g_q)
        elu_backward_(self.l3[k].grad_input(g_q, g2), e2)
        if weights:
            self.l2[k].grad_weight(e1, g2)
        elu_backward_(self.l2[k].grad_input(g2, g1), e1)
        if weights:
            self.l1[k].grad_weight(h0, g1)
            if emb is not None:
                self.l1_emb[k].grad_weight(emb, g1)
        self.l1[k].grad_input(g1, g2)       # g2 reused: d loss / d h0
        avg_l1_norm_backward(g2, h0, m, active, g0, tmp)
        if weights:
            self.l0[k].grad_weight(x, g0)

    def input_grads(self, tag, rows, act_dim, zsa):
        """(d loss / d action (rows, act_dim), d loss / d zsa (rows, zs_dim) if `zsa` else None), summed over
        the twins in twin order, after backward_twin of both."""
        ws, H = self.ws, self.hidden
        g1, g0 = ws(tag + 'q.g1', 2, rows, H), ws(tag + 'q.g0', 2, rows, H)
        g_zsa = ws(tag + 'q.gzsa', rows, self.emb_dim // 2) if zsa else None
        g_act = ws(tag + 'q.gact', rows, act_dim)
        for k in range(2):
            if g_zsa is not None:
                self.l1_zsa[k].grad_input(g1[k], g_zsa, accumulate=k > 0)
            self.l0_act[k].grad_input(g0[k], g_act, accumulate=k > 0)
        return g_act, g_zsa

    def forward(self, tag, x, emb):
        """Both twins' Q (2, rows, 1), forward only (the critic target)."""
        for k in range(2):
            self.forward_twin(tag, k, x, emb)
        return self.ws(tag + 'q.out', 2, x.shape[0], 1)


class HelperThread:
    """A second thread for the half of an update that does not depend on the other half: `start(fn)`, then
    `wait()` for its result (an exception there is raised here). Its ops run single-threaded, in no-grad mode
    and flushing denormals, like the calling thread's during an update; the two never write the same buffer."""

    def __init__(self):
        self.jobs, self.results = queue.SimpleQueue(), queue.SimpleQueue()
        threading.Thread(target=self._serve, name='td7-update-half', daemon=True).start()

    def _serve(self):
        torch.set_num_threads(1)         # per thread: without it this thread's ops ran on two (and slower)
        torch.set_flush_denormal(True)   # per thread too; this one only ever runs update halves
        with torch.no_grad():
            while True:
                fn = self.jobs.get()
                if fn is None:
                    return
                try:
                    self.results.put((None, fn()))
                except BaseException as e:   # handed to the waiting thread
                    self.results.put((e, None))
                fn = None   # holds the update (and its agent) until the next job otherwise

    def start(self, fn):
        self.jobs.put(fn)

    def wait(self, reraise=True):
        error, out = self.results.get()
        if error is not None and reraise:
            raise error
        return out

    def stop(self):
        self.jobs.put(None)


def _attach_grads(module):
    for p in module.parameters():
        p.grad = torch.zeros_like(p)
    return list(module.parameters())


class TD7FastUpdate:
    """`train_step(buffer)` == policies.td7.TD7.train_step for the agent it was built on."""

    def __init__(self, agent, precision='fp32', two_threads=False):
        if precision not in ('fp32', 'bf16'):
            raise ValueError('fast_path precision must be bf16 or fp32, got %r' % precision)
        self.agent = agent
        self.precision = precision
        # two_threads: the encoder step beside the critic target, and twin beside twin, each op single-threaded:
        # the same bytes as one thread (nothing is split inside an op, no sum changes order)
        self.helper = None
        if two_threads:
            torch.set_num_threads(1)
            self.helper = HelperThread()
            weakref.finalize(self, self.helper.stop)
        self.ws = ws = Workspace()
        self.low = low = Bf16Copies() if precision == 'bf16' else None
        self.actor_params = _attach_grads(agent.actor)
        self.critic_params = _attach_grads(agent.critic)
        self.encoder_params = _attach_grads(agent.encoder) if agent.encoder is not None else []
        self.obs_dim = agent.actor.l0.in_features
        self.actor = ActorPass(agent.actor, ws, low)
        self.actor_target = ActorPass(agent.actor_target, ws, low)
        self.critic = CriticPass(agent.critic, ws, self.obs_dim, low)
        self.critic_target = CriticPass(agent.critic_target, ws, self.obs_dim, low)
        self.sale = agent.encoder is not None
        if self.sale:
            self.encoder = EncoderPass(agent.encoder, ws, low)
            self.fixed = EncoderPass(agent.fixed_encoder, ws, low)
            self.fixed_target = EncoderPass(agent.fixed_encoder_target, ws, low)
            self.zs_dim = self.encoder.zs_dim
        self.actor_adam = FusedAdam(agent.actor_opt)
        self.critic_adam = FusedAdam(agent.critic_opt)
        self.encoder_adam = FusedAdam(agent.encoder_opt) if self.sale else None
        # target refresh, in the plain path's order: every network one generation on
        self.refresh_pairs = [(list(agent.actor_target.parameters()), self.actor_params),
                              (list(agent.critic_target.parameters()), self.critic_params)]
        if self.sale:
            self.refresh_pairs += [(list(agent.fixed_encoder_target.parameters()),
                                    list(agent.fixed_encoder.parameters())),
                                   (list(agent.fixed_encoder.parameters()), self.encoder_params)]

    def _beside(self, on_helper, here):
        """-> here(), run on this thread while on_helper() runs on the helper thread (one after the other
        without one). The helper is waited for even when here() raises, so the next update starts in step."""
        if self.helper is None:
            on_helper()
            return here()
        self.helper.start(on_helper)
        try:
            out = here()
        except BaseException:
            self.helper.wait(reraise=False)
            raise
        self.helper.wait()
        return out

    def _encoder_step(self, obs, act, next_obs):
        """SALE: g(f(s), a) regresses onto f(s') of the learning encoder; f runs once over [s; s']. Reads and
        writes only the learning encoder and its buffers, so it can run beside the critic target."""
        enc, ws, Z, B = self.encoder, self.ws, self.zs_dim, obs.shape[0]
        x2 = ws('enc.x', 2 * B, obs.shape[1])
        x2[:B].copy_(obs)
        x2[B:].copy_(next_obs)
        zs2 = ws('enc.zs', 2 * B, Z)
        f_acts = enc.f_forward('enc.', x2, zs2)
        zs_e, next_zs = zs2[:B], zs2[B:]
        zsa = ws('enc.zsa', B, Z)
        g_acts = enc.g_forward('enc.', enc.g_first(zs_e, ws('enc.first', B, enc.hidden)), act, zsa)
        diff = torch.sub(zsa, next_zs, out=ws('enc.diff', B, Z))
        self.agent.last['encoder_loss'] = diff.square().mean()
        g_zs = enc.g_backward('enc.', g_acts, zs_e, act, diff.mul_(2.0 / diff.numel()), True, 'zs')
        enc.f_backward('enc.', f_acts, g_zs, B)
        self.encoder_adam.step()

    def _critic_target(self, obs, act, rew, next_obs, done):
        """y from the target networks and the fixed target encoder: smoothed target action, min over the twin
        targets, clipped; the clipping range seen so far widened by it. -> (y, emb, zs, the fixed g's
        first-layer product with zs), emb = [zsa, zs] of the fixed encoder at (s, a)."""
        agent, hp, ws = self.agent, self.agent.hp, self.ws
        B, obs_dim, act_dim = obs.shape[0], obs.shape[1], act.shape[1]
        # the embeddings actor and critics read: [zsa, zs] pairs in one buffer each, from the fixed encoders
        emb = emb_next = zs = zs_next = fixed_first = None
        if self.sale:
            Z = self.zs_dim
            emb, emb_next = ws('emb', B, 2 * Z), ws('emb.next', B, 2 * Z)
            self.fixed_target.f_forward('ft.', next_obs, emb_next[:, Z:])
            self.fixed.f_forward('fx.', obs, emb[:, Z:])
            zs, zs_next = emb[:, Z:], emb_next[:, Z:]
        next_act, _ = self.actor_target.forward('t.', next_obs, zs_next)
        noise = ws('noise', B, act_dim).normal_()    # the plain path's torch.randn_like(act)
        noise.mul_(hp.target_noise).clamp_(-hp.target_noise_clip, hp.target_noise_clip)
        next_act.add_(noise).clamp_(-1.0, 1.0)
        if self.sale:
            ft = self.fixed_target
            ft.g_forward('ft.', ft.g_first(zs_next, ws('ft.first', B, ft.hidden)), next_act, emb_next[:, :Z])
        x_next = ws('x.next', B, obs_dim + act_dim)
        x_next[:, :obs_dim].copy_(next_obs)
        x_next[:, obs_dim:].copy_(next_act)
        q_next = self.critic_target.forward('t.', x_next, emb_next)
        q_next = torch.minimum(q_next[0, :, 0], q_next[1, :, 0])
        if hp.value_clipping:
            q_next.clamp_(agent.q_low, agent.q_high)
        y = rew + hp.gamma * (1.0 - done) * q_next
        lo, hi = torch.aminmax(y)
        agent.seen_low = min(agent.seen_low, float(lo))
        agent.seen_high = max(agent.seen_high, float(hi))
        if self.sale:
            fx = self.fixed
            fixed_first = fx.g_first(zs, ws('fx.first', B, fx.hidden))   # shared with the actor step
            fx.g_forward('fx.', fixed_first, act, emb[:, :Z])
        return y, emb, zs, fixed_first

    @torch.no_grad()
    def train_step(self, buffer):
        agent, hp, ws, low = self.agent, self.agent.hp, self.ws, self.low
        if low is not None:
            low.refresh()    # masters changed since the last update (Adam, target refresh, checkpoint load)
        batch = buffer.sample(hp.batch_size)
        obs, act, rew, next_obs, done = (batch[k] for k in LAPReplay.FIELDS)
        agent.updates += 1
        B, obs_dim, act_dim = obs.shape[0], obs.shape[1], act.shape[1]
        Z = self.zs_dim if self.sale else 0
        targets = lambda: self._critic_target(obs, act, rew, next_obs, done)
        if self.sale:   # the encoder step reads and writes only the learning encoder; the targets the fixed ones
            y, emb, zs, fixed_first = self._beside(lambda: self._encoder_step(obs, act, next_obs), targets)
        else:
            y, emb, zs, fixed_first = targets()

        # Critic: LAP Huber (or squared) loss; d loss / d Q = clamp(Q - y, +-min_priority) / B (or (Q - y) / B).
        x = ws('x', B, obs_dim + act_dim)
        x[:, :obs_dim].copy_(obs)
        x[:, obs_dim:].copy_(act)
        td, td_abs = ws('td', 2, B), ws('td.abs', 2, B)

        def critic_twin(k):
            q, acts = self.critic.forward_twin('c.', k, x, emb)
            torch.sub(q[:, 0], y, out=td[k])
            torch.abs(td[k], out=td_abs[k])
            g_q = (td[k].clamp_(-hp.lap_min_priority, hp.lap_min_priority) if hp.lap else td[k]).mul_(1.0 / B)
            self.critic.backward_twin('c.', k, acts, g_q.unsqueeze(-1))
        self._beside(lambda: critic_twin(1), lambda: critic_twin(0))
        critic_loss = (lap_huber(td_abs.t(), hp.lap_min_priority) if hp.lap
                       else 0.5 * td_abs.t().pow(2).sum(dim=1).mean())
        self.critic_adam.step()
        buffer.update_priority(lap_priority(td_abs.t(), hp.lap_min_priority, hp.lap_alpha))
        agent.last['critic_loss'] = critic_loss
        agent.last['q1'] = ws('c.q.out', 2, B, 1)[0, :, 0].clone()

        # Actor: ascend the mean of both critics at (s, pi(s, zs)); no critic weight gradients.
        if agent.updates % hp.policy_delay == 0:
            if low is not None:
                low.mark(self.critic_params)
                low.refresh()
            pi, a_acts = self.actor.forward('a.', obs, zs)
            if self.sale:
                pi_acts = self.fixed.g_forward('a.', fixed_first, pi, emb[:, :Z])   # emb = [zsa(s, pi), zs]
            x[:, obs_dim:].copy_(pi)
            g_q = ws('a.gq', 2, B, 1).fill_(-1.0 / (2 * B))

            def actor_twin(k):
                _, acts = self.critic.forward_twin('a.', k, x, emb)
                self.critic.backward_twin('a.', k, acts, g_q[k], weights=False)
            self._beside(lambda: actor_twin(1), lambda: actor_twin(0))
            agent.last['actor_loss'] = -ws('a.q.out', 2, B, 1).mean()
            g_pi, g_zsa = self.critic.input_grads('a.', B, act_dim, zsa=self.sale)
            if self.sale:
                g_pi.add_(self.fixed.g_backward('a.', pi_acts, zs, pi, g_zsa, False, 'act'))
            self.actor.backward('a.', a_acts, g_pi)
            self.actor_adam.step()

        # Target refresh: every network one generation on, the clipping range and LAP's max priority with them.
        if agent.updates % hp.target_update_every == 0:
            for dst, src in self.refresh_pairs:
                torch._foreach_copy_(dst, src)
            buffer.reset_max_priority()
            agent.q_low, agent.q_high = agent.seen_low, agent.seen_high
        if low is not None:
            low.mark(self.encoder_params + self.critic_params + self.actor_params)
