"""policies.cpu.keep_freed_memory: after it, a training process reuses freed tensor memory instead of
faulting fresh pages in on every update (what cost a third of a DQN update's time)."""
import subprocess
import sys

import pytest

CHILD = r'''
import ctypes, json, resource, torch
from policies.cpu import _M_MMAP_THRESHOLD, _M_TRIM_THRESHOLD, keep_freed_memory
def faults(cycles=40):
    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    for i in range(cycles):   # an update's pattern: a few MB-sized buffers allocated, written and freed
        a = torch.empty(900_000 + 4096 * (i % 7)).fill_(1.0)
        b = torch.empty(230_000).fill_(2.0)
        c = (a[:230_000] * b).sum()
        del a, b, c
    return resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before
def hand_back():   # glibc's fixed start-up thresholds (128 KiB): every freed MB-sized buffer goes to the kernel
    mallopt = ctypes.CDLL(None).mallopt
    return bool(mallopt(_M_MMAP_THRESHOLD, 128 << 10)) and bool(mallopt(_M_TRIM_THRESHOLD, 128 << 10))
default = (faults(5), faults())[1]   # glibc as a process starts (adaptive thresholds): for the message only
rounds = {}
for name, apply in (('hand_back', hand_back), ('keep', keep_freed_memory)):   # kept memory would serve both
    assert apply(), name
    faults(5)   # settle: the first cycles after a switch fault the heap in
    rounds[name] = [faults() for _ in range(3)]
print(json.dumps(dict(rounds, default=default)))
'''


@pytest.mark.skipif(not sys.platform.startswith('linux'), reason='glibc malloc tuning: Linux only')
def test_freed_update_buffers_are_reused_without_page_faults():
    """The mechanism, not a machine's figure: in one process, the same allocation pattern faults its pages in
    anew when glibc hands freed buffers back and hardly at all after keep_freed_memory. Faults from elsewhere
    (the kernel, a busy machine) only add, so the fewest of three rounds is compared, by a wide factor. The
    figure for a real update is benchmarks/bench_malloc_reuse.py's."""
    import json
    for _ in range(3):   # a child whose hand-back rounds fault nothing measured no control (seen once in CI): again
        out = subprocess.run([sys.executable, '-c', CHILD], capture_output=True, text=True, timeout=120)
        assert out.returncode == 0, out.stderr
        rounds = json.loads(out.stdout)
        if min(rounds['hand_back']) >= 40:
            break
    # The pattern does fault when memory goes back: at least once per cycle. How many pages one fault maps
    # is the kernel's (4 KiB, or 2 MiB where transparent huge pages are on), so no page count is asserted.
    assert min(rounds['hand_back']) >= 40, rounds
    assert min(rounds['keep']) * 20 < min(rounds['hand_back']), rounds
