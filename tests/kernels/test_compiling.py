"""How kernels are compiled: without reference counting a kernel cannot allocate, so the flag
that makes sensing fast cannot hide a leak; every kernel's cache follows the files it inlines;
the step's compiled input test; and the threads' start (OpenMP waiting passively)."""

import ast
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from numba.core.errors import TypingError

from formation_env.kernels import compiling
from formation_env.kernels.compiling import kernel
from formation_env.kernels.inputs import step_inputs_ok


def allocating(n):
    return np.empty(n).sum()


def summing(a):
    total = 0.0
    for x in a:
        total += x
    return total


def test_a_kernel_without_reference_counting_refuses_to_allocate():
    assert kernel(summing)(np.arange(4.0)) == 6.0
    with pytest.raises(TypingError):
        kernel(allocating)(3)
    assert kernel(allocating, allocates=True)(0) == 0.0


def test_step_inputs_ok_tests_every_step_count_and_every_action_entry():
    a = np.zeros((2, 3, 4))
    steps = np.array([5, 9])
    assert step_inputs_ok(a, steps, 10)
    assert not step_inputs_ok(a, steps, 9)  # the second environment is at its episode's end
    for bad in (np.nan, np.inf, -np.inf):
        for idx in np.ndindex(a.shape):
            b = a.copy()
            b[idx] = bad
            assert not step_inputs_ok(b, steps, 10), (bad, idx)


def test_the_cache_digest_covers_every_file_the_kernels_compile_from(tmp_path):
    """numba's cache watches only a kernel's own file; the digest in every kernel's cached name
    must change with any file the kernels inline from, and the list of those files be complete."""
    package = Path(compiling.__file__).resolve().parent.parent
    copy = tmp_path / "formation_env"
    shutil.copytree(package / "kernels", copy / "kernels", ignore=shutil.ignore_patterns("__pycache__"))
    for name in compiling._INLINED_MODULES:
        shutil.copy(package / name, copy / name)
    assert compiling.sources_digest(copy) == compiling.SOURCES_DIGEST
    for edited in ["dynamics.py", "kernels/sense.py", *compiling._INLINED_MODULES]:
        before = compiling.sources_digest(copy)
        with open(copy / edited, "a") as f:
            f.write("\n# an edit\n")
        assert compiling.sources_digest(copy) != before, edited
    imported = set()
    for path in (package / "kernels").glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("formation_env."):
                imported.add(node.module.split(".")[1])
    assert imported - {"kernels"} <= {name.removesuffix(".py") for name in compiling._INLINED_MODULES}


def test_the_first_threaded_loop_starts_the_threads_waiting_passively(monkeypatch):
    seen = []
    monkeypatch.setattr(compiling.numba, "get_num_threads", lambda: seen.append(os.environ.get("OMP_WAIT_POLICY")))
    monkeypatch.setitem(compiling._threads, "started", False)
    monkeypatch.delenv("OMP_WAIT_POLICY", raising=False)
    serial, threaded = object(), object()
    assert compiling.pick(serial, threaded, compiling.PARALLEL_THRESHOLD - 1) is serial and seen == []
    assert compiling.pick(serial, threaded, compiling.PARALLEL_THRESHOLD) is threaded
    assert seen == ["PASSIVE"] and "OMP_WAIT_POLICY" not in os.environ  # set for the start only
    compiling.pick(serial, threaded, compiling.PARALLEL_THRESHOLD)
    assert seen == ["PASSIVE"]  # once
    monkeypatch.setitem(compiling._threads, "started", False)
    monkeypatch.setenv("OMP_WAIT_POLICY", "ACTIVE")  # the user's choice stands
    compiling.pick(serial, threaded, compiling.PARALLEL_THRESHOLD)
    assert seen == ["PASSIVE", "ACTIVE"] and os.environ["OMP_WAIT_POLICY"] == "ACTIVE"


SCRIPT = """
import numpy as np, numba, formation_env
from formation_env.core import FormationCore
core = FormationCore(formation_env.make_config("paper_open"), 200)  # 600 agents: the threaded loops
core.reset(seeds=list(range(200)))
core.step(np.zeros((200, 3, core.action_dim)))
print("layer", numba.threading_layer())
"""


def test_openmp_reads_the_passive_policy_in_a_fresh_process():
    env = {k: v for k, v in os.environ.items() if k != "OMP_WAIT_POLICY"}
    env["OMP_DISPLAY_ENV"] = "VERBOSE"  # GNU OpenMP prints the settings it read, at its start
    run = subprocess.run([sys.executable, "-c", SCRIPT], env=env, capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr[-2000:]
    if "layer omp" not in run.stdout:
        pytest.skip(f"numba's threading layer is not OpenMP here: {run.stdout.strip()}")
    # Unset, GNU OpenMP also shows 'PASSIVE' but spins 300,000 times before it sleeps: the count tells.
    assert "OMP_WAIT_POLICY = 'PASSIVE'" in run.stderr and "GOMP_SPINCOUNT = '0'" in run.stderr
