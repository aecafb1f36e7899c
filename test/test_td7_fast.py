"""TD7's fast update path (policies/td7_fast.py) computes the plain autograd update (policies/td7.py).

Tolerances: fast_path=fp32 differs from the plain path in summation order and in ELU's exp(x) - 1 for expm1(x)
(measured <= 2e-6 relative on every loss, gradient and parameter over the updates below); rtol 1e-5 is 10^5 below
what a wrong mask, transpose, missing term or skipped gradient gives (~1). fast_path=bf16 multiplies the hidden
layers in bf16 (8-bit mantissa): losses within 2e-2, gradients within 2e-1 relative in Frobenius norm, as for
TD3's fast path (test_fast_update.py)."""
import os

import numpy as np
import pytest
import torch

from policies import td7
from policies.actor import load_actor
from policies.config import check_config, load_config
from policies.cpu import cpu_has_fast_bf16
from policies.ddpg import resolve_fast_path
from policies.lap import LAPReplay

OBS, ACT = 11, 3
RTOL = 1e-5
# deliberately unequal widths, so a transposed or mis-split weight cannot line up by accident
SIZES = dict(zs_dim=24, enc_hidden=32, actor_hidden=40, critic_hidden=48, batch_size=64)


def _agent(fast_path, **over):
    hp = check_config(td7.TD7Config, dict(SIZES, target_update_every=3, fast_path=fast_path, **over))
    torch.manual_seed(0)
    return td7.TD7(OBS, ACT, -np.ones(ACT), np.ones(ACT), hp)


def _buffer(prioritized=True):
    buf = LAPReplay(500, OBS, ACT, seed=1, prioritized=prioritized)
    rng = np.random.default_rng(0)
    for _ in range(300):
        buf.add(rng.normal(size=OBS), rng.uniform(-1, 1, ACT), rng.normal() * 3, rng.normal(size=OBS),
                rng.random() < 0.1)
    return buf


def _rel(a, b):
    return float((a - b).norm() / b.norm().clamp_min(1e-12))


def _close(a, b, rtol):
    return abs(a - b) <= rtol * max(abs(b), 1e-6)


def _grads(agent):
    out = {}
    for name in ('actor', 'critic', 'encoder'):
        module = getattr(agent, name)
        if module is not None:
            out.update({'%s.%s' % (name, k): p.grad for k, p in module.named_parameters() if p.grad is not None})
    return out


def _compare(plain, fast, buf_plain, buf_fast, rtol, grad_rtol):
    lp, lf = plain.losses(), fast.losses()
    assert lp.keys() == lf.keys()
    for k in lp:
        assert _close(lf[k], lp[k], rtol), (k, lf[k], lp[k])
    gp, gf = _grads(plain), _grads(fast)   # the plain path has no actor gradients before its first actor step
    assert gp and gp.keys() <= gf.keys()
    for k in gp:
        assert _rel(gf[k], gp[k]) <= grad_rtol, (k, _rel(gf[k], gp[k]))
    tp, tf = plain.tensors(), fast.tensors()
    assert tp.keys() == tf.keys()
    for k in tp:
        assert _rel(tf[k], tp[k]) <= rtol, (k, _rel(tf[k], tp[k]))
    for k in ('q_low', 'q_high', 'seen_low', 'seen_high'):
        a, b = getattr(fast, k), getattr(plain, k)
        assert a == b or _close(a, b, rtol), (k, a, b)
    assert fast.updates == plain.updates
    leaves_p, leaves_f = buf_plain.tree.leaves(buf_plain.size), buf_fast.tree.leaves(buf_fast.size)
    assert np.allclose(leaves_f, leaves_p, rtol=rtol, atol=0), np.abs(leaves_f - leaves_p).max()
    assert _close(buf_fast.max_priority, buf_plain.max_priority, rtol)


def _step_both(plain, fast, buf_plain, buf_fast, seed):
    torch.manual_seed(seed)   # the target smoothing noise draw
    plain.train_step(buf_plain)
    torch.manual_seed(seed)
    fast.train_step(buf_fast)


@pytest.mark.parametrize('flags', [{}, {'sale': False}, {'lap': False}, {'value_clipping': False}],
                         ids=['all', 'sale_off', 'lap_off', 'value_clipping_off'])
def test_fp32_fast_path_equals_the_plain_update(flags):
    """7 updates: actor steps at 2, 4, 6; target refreshes (and with them the clipping range) at 3 and 6."""
    plain, fast = _agent('off', **flags), _agent('fp32', **flags)
    assert plain.fast is None and fast.fast is not None
    buf_plain, buf_fast = _buffer(flags.get('lap', True)), _buffer(flags.get('lap', True))
    for step in range(7):
        _step_both(plain, fast, buf_plain, buf_fast, 100 + step)
        _compare(plain, fast, buf_plain, buf_fast, RTOL, RTOL)
    assert plain.q_low < plain.q_high   # the range was refreshed from real targets, so clipping was exercised
    assert ('encoder_loss' in fast.losses()) == flags.get('sale', True) and 'actor_loss' in fast.losses()


def _assert_same_bytes(one, two, buf_one, buf_two):
    assert one.losses() == two.losses()
    g1, g2 = _grads(one), _grads(two)
    assert g1.keys() == g2.keys() and all(torch.equal(g1[k], g2[k]) for k in g1)
    t1, t2 = one.tensors(), two.tensors()
    assert all(torch.equal(t1[k], t2[k]) for k in t1)
    assert np.array_equal(buf_one.tree.leaves(buf_one.size), buf_two.tree.leaves(buf_two.size))
    assert (one.q_low, one.q_high, one.seen_low, one.seen_high) == (two.q_low, two.q_high, two.seen_low,
                                                                    two.seen_high)


@pytest.fixture
def torch_threads():
    """The two-thread path sets the process's intra-op count to 1; the other tests get theirs back."""
    threads = torch.get_num_threads()
    yield
    torch.set_num_threads(threads)


@pytest.mark.parametrize('precision,flags', [
    ('fp32', {}), ('fp32', {'sale': False}), ('fp32', {'lap': False}),
    pytest.param('bf16', {}, marks=pytest.mark.skipif(not cpu_has_fast_bf16(), reason='bf16 emulated on this CPU')),
], ids=['fp32', 'fp32_sale_off', 'fp32_lap_off', 'bf16'])
def test_two_thread_fast_path_gives_the_one_thread_bytes(precision, flags, torch_threads):
    """threads: 2 runs the encoder step beside the critic target and twin beside twin, each op single-threaded:
    losses, gradients, parameters and priorities equal the one-thread fast path's bit for bit (7 updates:
    actor steps, target refreshes)."""
    one, two = _agent(precision, **flags), _agent(precision, threads=2, **flags)
    assert one.fast.helper is None and two.fast.helper is not None
    buf_one, buf_two = _buffer(flags.get('lap', True)), _buffer(flags.get('lap', True))
    for step in range(7):
        _step_both(one, two, buf_one, buf_two, 100 + step)
        _assert_same_bytes(one, two, buf_one, buf_two)


@pytest.mark.parametrize('fails', ['helper', 'here'])
def test_two_thread_fast_path_after_an_error_in_either_half(fails, torch_threads):
    """An error in either half reaches the caller once both halves have stopped, so the next update starts in
    step. Where the targets (this thread's half) fail, the encoder step before them is complete in both paths,
    so the bytes stay the one-thread path's; where the encoder step fails, the targets have run here only."""
    one, two = _agent('fp32'), _agent('fp32', threads=2)
    buf_one, buf_two = _buffer(), _buffer()
    _step_both(one, two, buf_one, buf_two, 100)
    name = {'helper': 'encoder_adam', 'here': 'actor_target'}[fails]   # used by the encoder step / the targets
    for agent, buf in ((one, buf_one), (two, buf_two)):
        kept = getattr(agent.fast, name)
        setattr(agent.fast, name, None)
        with pytest.raises(AttributeError):
            agent.train_step(buf)
        setattr(agent.fast, name, kept)
    assert two.fast.helper.results.empty() and two.fast.helper.jobs.empty()
    for step in range(3):
        _step_both(one, two, buf_one, buf_two, 200 + step)
        if fails == 'here':
            _assert_same_bytes(one, two, buf_one, buf_two)
    assert two.fast.helper.results.empty()


def test_fast_path_keeps_names_and_live_views():
    """Checkpoint names are the plain path's; the live policy, the explorer's numpy views and the optimisers
    see the parameters the fast path updates."""
    plain, fast = _agent('off'), _agent('fp32')
    assert plain.tensors().keys() == fast.tensors().keys()
    buf = _buffer()
    before = fast.current_policy.actor.l1.weight.clone()
    for _ in range(4):
        fast.train_step(buf)
    assert fast.current_policy.actor is fast.actor
    assert not torch.equal(fast.current_policy.actor.l1.weight, before)
    obs = np.linspace(-1, 1, OBS)
    with torch.no_grad():
        want = fast.current_policy(torch.as_tensor(obs, dtype=torch.float32).unsqueeze(0))[0].numpy()
    assert np.allclose(fast.explorer.act(obs), want, atol=1e-5)
    opt_params = [p for g in fast.actor_opt.param_groups for p in g['params']]
    assert all(a is b for a, b in zip(opt_params, fast.actor.parameters()))


def test_fast_path_resolution():
    assert resolve_fast_path('auto', [256, 256, 256, 256]) == ('bf16' if cpu_has_fast_bf16() else 'fp32')
    assert resolve_fast_path('auto', [16, 256]) == 'fp32'       # a small layer: bf16 would not pay
    assert _agent('auto').fast is not None and _agent('off').fast is None
    assert load_config('td7', 'Hopper-v5')['fast_path'] == 'auto'
    assert load_config('td7', 'Hopper-v5', sets=['fast_path=off'])['fast_path'] == 'off'
    with pytest.raises(Exception, match='fast_path'):
        load_config('td7', 'Hopper-v5', sets=['fast_path=fast'])


@pytest.mark.skipif(not cpu_has_fast_bf16(), reason='bf16 runs emulated (slow) on this CPU')
def test_bf16_fast_path_tracks_the_plain_update():
    plain, fast = _agent('off'), _agent('bf16')
    buf_plain, buf_fast = _buffer(), _buffer()
    for step in range(4):
        _step_both(plain, fast, buf_plain, buf_fast, 100 + step)
        lp, lf = plain.losses(), fast.losses()
        assert all(np.isfinite(v) for v in lf.values())
        for k in lp:
            assert _close(lf[k], lp[k], 2e-2), (k, lf[k], lp[k])
        gp, gf = _grads(plain), _grads(fast)
        for k in gp:
            assert _rel(gf[k], gp[k]) <= 2e-1, (k, _rel(gf[k], gp[k]))
        # same start for the next step: the bf16 copies must follow a load of the fp32 masters
        fast.load_tensors(plain.tensors(), 'plain')
        buf_fast.tree.nodes[:] = buf_plain.tree.nodes
        buf_fast.max_priority = buf_plain.max_priority


def _tiny_cfg(run_dir, **over):
    cfg = load_config('td7', 'InvertedPendulum-v5', sets=[
        'total_steps=700', 'learning_starts=300', 'zs_dim=16', 'enc_hidden=16', 'actor_hidden=16',
        'critic_hidden=16', 'batch_size=32', 'eval_every=350', 'eval_episodes=1', 'checkpoint_every=300',
        'target_update_every=50', 'tensorboard=false', 'progress=false', 'policy_checkpoints=false'])
    cfg.update(run_dir=run_dir, **over)
    return cfg


def _restored(path, fast_path):
    """A TD7 agent of the given update path with the checkpoint at `path` restored into it, and its buffer."""
    tensors_cfg = _tiny_cfg('', fast_path=fast_path)
    hp = check_config(td7.TD7Config, tensors_cfg)
    env = td7.make_env(hp.env_id, hp.env_kwargs)
    agent = td7.TD7(4, 1, env.action_space.low.astype(np.float64), env.action_space.high.astype(np.float64), hp)
    rule = td7.CheckpointRule()
    buf = LAPReplay(hp.total_steps, 4, 1, seed=hp.seed + 1)
    td7.restore(path, agent, rule, np.random.default_rng(0), env, buf)
    return agent, buf


@pytest.mark.parametrize('saved_by,resumed_by', [('fp32', 'off'), ('off', 'fp32')])
def test_resume_across_fast_and_plain(tmp_path, saved_by, resumed_by):
    """A checkpoint written under one update path resumes under the other: every tensor, the optimiser state
    and the counters come back, the next update agrees with the saving path's, and the run finishes."""
    paused = td7.train(_tiny_cfg(str(tmp_path / 'run'), fast_path=saved_by, pause_at=450))
    agent_saved, buf_saved = _restored(paused, saved_by)
    agent_other, buf_other = _restored(paused, resumed_by)
    assert agent_saved.updates == agent_other.updates > 0
    assert (agent_saved.fast is None) == (saved_by == 'off') and (agent_other.fast is None) == (resumed_by == 'off')
    ts, to = agent_saved.tensors(), agent_other.tensors()
    assert ts.keys() == to.keys() and all(torch.equal(ts[k], to[k]) for k in ts)
    steps = [s['step'] for s in agent_other.critic_opt.state.values()]
    assert steps and all(int(s) == agent_other.updates for s in steps)
    plain, fast = (agent_saved, agent_other) if saved_by == 'off' else (agent_other, agent_saved)
    buf_plain, buf_fast = (buf_saved, buf_other) if saved_by == 'off' else (buf_other, buf_saved)
    for step in range(3):
        _step_both(plain, fast, buf_plain, buf_fast, 7 + step)
    _compare(plain, fast, buf_plain, buf_fast, RTOL, 1e-4)
    final = td7.train(_tiny_cfg(str(tmp_path / 'run'), fast_path=resumed_by, resume=paused))
    assert os.path.basename(final) == 'final'
    actor = load_actor(final)
    assert np.all(np.isfinite(actor.act(np.zeros(4))))
