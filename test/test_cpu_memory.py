"""policies.cpu.keep_freed_memory: after it, a training process reuses freed tensor memory instead of
faulting fresh pages in on every update (what cost a third of a DQN update's time)."""
import subprocess
import sys

import pytest

CHILD = r'''
import resource, torch
from policies.cpu import keep_freed_memory
def faults(cycles=40):
    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    for i in range(cycles):   # an update's pattern: a few MB-sized buffers allocated, written and freed
        a = torch.empty(900_000 + 4096 * (i % 7)).fill_(1.0)
        b = torch.empty(230_000).fill_(2.0)
        c = (a[:230_000] * b).sum()
        del a, b, c
    return resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before
print(keep_freed_memory(), faults(5), faults())
'''


@pytest.mark.skipif(not sys.platform.startswith('linux'), reason='glibc malloc tuning: Linux only')
def test_freed_update_buffers_are_reused_without_page_faults():
    out = subprocess.run([sys.executable, '-c', CHILD], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    applied, _warm, faults = out.stdout.split()
    assert applied == 'True'
    pages_written = 40 * (900_000 + 230_000) * 4 // 4096   # ~44k pages if each cycle's memory were fresh
    # without keep_freed_memory glibc faults ~900 of them in again here (its trims); with it, ~10
    assert int(faults) < pages_written // 200, out.stdout
