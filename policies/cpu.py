"""CPU floating-point settings of the training code (DDPG/TD3, DQN, A3C, the online learner), written once."""
import contextlib

import numpy as np
import torch


@contextlib.contextmanager
def flush_denormals():
    """Flush denormals to zero while training; a context manager and a decorator.

    Why: Adam's second-moment estimate of a weight whose gradient stays ~0 (a dead ReLU unit) decays by
    beta2 each step into the denormal range, and x86 arithmetic on denormals is ~100x slower: in TD3 on
    Hopper the fused Adam step took 3x longer because of it. Flushing only drops values below 1.2e-38, far
    under Adam's eps (1e-8) and any weight or activation that matters. Entered before a trainer sets its
    thread count, so the intra-op threads it starts inherit the mode. Restored on exit, so serving code in
    the same process (`detctl eval`, the served numpy forward) keeps IEEE behaviour."""
    for t in (np.float16, np.float32, np.float64):
        np.finfo(t)   # numpy caches these; computed under the flush they warn "smallest subnormal is zero"
    torch.set_flush_denormal(True)
    try:
        yield
    finally:
        torch.set_flush_denormal(False)
