"""numba's thread pool started ahead of torch's thread count (formation_env.threads): the pool's
start sets OpenMP's thread count of the process, so a training process starts it first and then
sets torch's. Each case runs in a fresh interpreter: the pool starts once per process."""

import subprocess
import sys

import pytest

pytest.importorskip("torch")

SCRIPT = """
import numba, torch
from formation_env import threads
try:
    numba.threading_layer()
    print("started at import")
except ValueError:  # numba: "Threading layer is not initialized."
    pass
threads.start_numba_threads()
torch.set_num_threads(1)
print(numba.threading_layer(), torch.get_num_threads())
"""


def test_the_pool_starts_before_torch_sets_its_threads():
    out = subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    layer, torch_threads = out.stdout.split()
    # Started by the call, not before: no later compilation or launch starts it again.
    assert layer in ("tbb", "omp", "workqueue") and torch_threads == "1"


CORE = """
import numba, torch
import formation_env
from formation_env.core import FormationCore
torch.set_num_threads(1)
core = FormationCore(formation_env.make_config("paper_open"), 256)  # 768 agents: the threaded kernels
print(numba.threading_layer())
core.reset(seeds=range(256))
core.step(core.action.from_setpoint(0.0 * core.state[..., :3], core.observe(), core.config))
print(torch.get_num_threads())
"""


def test_a_batch_on_the_threaded_kernels_starts_the_pool_keeping_torchs_count():
    """The core starts the pool when it is built (an RLlib env runner or a script has set
    torch's threads before): built, it has started; stepped, torch's count is the one set."""
    out = subprocess.run([sys.executable, "-c", CORE], capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr
    layer, torch_threads = out.stdout.split()
    assert layer in ("tbb", "omp", "workqueue") and torch_threads == "1"
