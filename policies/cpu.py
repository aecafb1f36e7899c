"""CPU settings of the training processes and their updates (DDPG/TD3, DQN, A3C): floating point, threads,
memory reuse; written once."""
import contextlib
import ctypes
import platform
import sys

import numpy as np
import torch

for _t in (np.float16, np.float32, np.float64):
    np.finfo(_t)   # numpy caches these; first computed under a flush they warn "smallest subnormal is zero"


@contextlib.contextmanager
def flush_denormals():
    """Flush denormals to zero during a network update; a context manager and a decorator.

    Why: Adam's second-moment estimate of a weight whose gradient stays ~0 (a dead ReLU unit) decays by
    beta2 each step into the denormal range, and x86 arithmetic on denormals is ~100x slower: in TD3 on
    Hopper the fused Adam step took 3x longer because of it. Flushing only drops values below 1.2e-38, far
    under Adam's eps (1e-8) and any weight or activation that matters. Only the update runs flushed: the
    env's physics, exploration and evaluation keep IEEE behaviour, so training sees the same MuJoCo as
    sim_bridge and `detctl eval`. The mode is per thread and torch's intra-op threads inherit it from the
    thread that starts them; those only ever run torch kernels. Costs ~1 us per update."""
    torch.set_flush_denormal(True)
    try:
        yield
    finally:
        torch.set_flush_denormal(False)


_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3   # glibc <malloc.h>


def keep_freed_memory():
    """Make glibc's malloc keep freed blocks for reuse instead of handing them back to the kernel.

    Why: every update allocates and frees the same few-MB tensors (a batch of 32 stacked Atari frames as
    float is 3.6 MB). glibc serves blocks above its mmap threshold with fresh mmaps and trims freed memory
    at the heap's top, so each update page-faulted its buffers in anew: ~2500 faults and 6.5 of 26 ms of
    system time per batch-32 DQN update here (the fast Pong profile). Fixed thresholds (mmap only above
    32 MB, glibc's largest; trim only above 1 GB free) end that: 17 ms, 16 faults. Returns whether it
    applied (glibc only; elsewhere a no-op). The cost: a training process's resident memory stays at its
    peak."""
    if not sys.platform.startswith('linux'):
        return False
    try:
        mallopt = ctypes.CDLL(None).mallopt   # the process's own C library
    except (OSError, AttributeError):
        return False
    return bool(mallopt(_M_MMAP_THRESHOLD, 32 << 20)) and bool(mallopt(_M_TRIM_THRESHOLD, 1 << 30))


def set_training_threads(threads):
    """torch's intra-op thread count for a training process, after `keep_freed_memory`. The threads are
    started here, inside flush_denormals, so they keep flushing (they inherit the mode and only ever run
    torch kernels) while the calling thread flushes only during updates. In a process whose threads already
    exist (started by an earlier parallel op) only the calling thread's updates flush: slower on denormals,
    same results."""
    keep_freed_memory()
    with flush_denormals():
        torch.set_num_threads(int(threads))
        torch.ones(1 << 17).mul_(2.0)   # a parallel region: starts the intra-op threads now


def float_platform():
    """'<cpu vendor>/<SIMD level torch dispatches to>', e.g. 'GenuineIntel/AVX512', 'AuthenticAMD/AVX2'.

    Why: the same actor on the same seed replays bit for bit only where the matmul kernels (chosen by vendor
    and instruction set) round alike; one ulp of difference in an action grows, through the simulator's
    chaos, into a different episode. Exact replays are therefore recorded, and checked, per platform."""
    vendor = ''
    try:
        with open('/proc/cpuinfo') as f:
            vendor = next((line.split(':', 1)[1].strip() for line in f if line.startswith('vendor_id')), '')
    except OSError:
        pass
    return '%s/%s' % (vendor or platform.processor() or platform.machine(), torch.backends.cpu.get_cpu_capability())


def cpu_has_fast_bf16():
    """True where bf16 matmuls run in hardware: AMX tiles, or AVX512-BF16's dot products (AMD Zen 4 and later,
    Intel Cooper Lake and later). Elsewhere torch emulates bf16: a bf16-autocast Nature-CNN update measured ~10x
    slower than fp32 on an AMD AVX2 CPU."""
    amx = getattr(torch.cpu, '_is_amx_tile_supported', lambda: False)()
    avx512_bf16 = getattr(torch.cpu, '_is_avx512_bf16_supported', lambda: False)()
    return bool(amx or avx512_bf16) and torch.backends.mkldnn.is_available()


def warn_slow_bf16(what):
    """An explicit bf16 choice is kept, but said to cost, on a CPU without hardware bf16."""
    if not cpu_has_fast_bf16():
        print('[detctl] warning: %s on a CPU without AMX or AVX512-BF16 (%s): bf16 is emulated here and runs '
              'several times slower than fp32; use auto' % (what, float_platform()), file=sys.stderr)
