"""grd_viz.fast.perf: freed activation buffers are reused, not handed back to the OS each update."""

import subprocess
import sys

import pytest

PROBE = """
import resource, sys
import torch
torch.set_num_threads(1)
if sys.argv[1] == "on":
    from grd_viz.fast.perf import keep_freed_memory
    assert keep_freed_memory()
def faults():
    return resource.getrusage(resource.RUSAGE_SELF).ru_minflt
w = torch.randn(256, 256)
def step():  # an update's pattern: a few live multi-MB activations, all freed at the end
    xs = [torch.randn(n, 256) for n in (4352, 4000, 4352, 4000, 256)]
    return sum(((x @ w).relu()).sum() for x in xs)
for _ in range(5):
    step()
before = faults()
for _ in range(50):
    step()
print((faults() - before) / 50)
"""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc malloc settings")
def test_keep_freed_memory_stops_page_faults_on_every_allocation():
    def run(mode):
        out = subprocess.run([sys.executable, "-c", PROBE, mode], capture_output=True, text=True, check=True)
        return float(out.stdout.strip().splitlines()[-1])

    off, on = run("off"), run("on")   # page faults per step
    if off <= 300:  # glibc's dynamic mmap threshold already kept the blocks: nothing to show here
        pytest.skip(f"malloc's defaults took {off:.0f} page faults per step here: no faulting to stop")
    assert on < off / 10              # kept: the next step reuses them
