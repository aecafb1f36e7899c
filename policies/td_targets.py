"""The TD target maths of the DDPG family, written once: the plain update (policies/ddpg.py) and the hand-fused
one (policies/fast_update.py) both import it."""
import torch


def td_target(rew, done, gamma, q1_next, q2_next=None):
    """y = r + gamma * (1 - done) * Q'(s', a')   (min over twins when q2_next is given)."""
    q_next = q1_next if q2_next is None else torch.min(q1_next, q2_next)
    return rew + gamma * (1.0 - done) * q_next


def smoothed_action(next_act, noise, noise_clip, low, high):
    """Target policy smoothing: clipped noise added to the target action, then clipped to the box."""
    return (next_act + noise.clamp(-noise_clip, noise_clip)).clamp(low, high)


@torch.no_grad()
def soft_update(target, source, tau):
    for t, s in zip(target.parameters(), source.parameters()):
        t.mul_(1.0 - tau).add_(s, alpha=tau)


@torch.no_grad()
def hard_update(target, source):
    for t, s in zip(target.parameters(), source.parameters()):
        t.copy_(s)
