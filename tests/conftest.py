"""What the tests share: settings as fixtures, the plotting backend, the hypothesis profiles.

The tests are organised by layer, as the package is: equations/, kernels/, simulation/ (action
types, guidance, the core), config/, scenarios/, adapters/ (PettingZoo, Gymnasium, SB3, RLlib,
rendering, other libraries in compat/), baselines/, project/ (docs, notebooks, release).
"""

import os
from pathlib import Path

os.environ.setdefault("MPLBACKEND", "Agg")

import pytest  # noqa: E402

REPO = Path(__file__).resolve().parent.parent
# Scenarios whose layouts, formations and paths differ, for the checkers on the shipped model's settings.
MODEL_SCENARIOS = ("forest_dense", "u_trap", "v_forest", "forest_6", "train_traps")

# Property-based tests (tests/config/test_properties.py): "ci" by default, bounded for the suite's time
# budget; HYPOTHESIS_PROFILE=thorough for many more examples (docs/reliability.md). The venvs of
# single libraries (make compat) run their smoke tests without hypothesis.
try:
    from hypothesis import HealthCheck, settings
except ImportError:
    settings = None
if settings is not None:
    settings.register_profile(
        "ci", max_examples=100, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow]
    )
    settings.register_profile(
        "thorough", max_examples=2000, deadline=None, suppress_health_check=[HealthCheck.too_slow]
    )
    settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))


@pytest.fixture(scope="session")
def repo_root() -> Path:
    """The repository's root folder."""
    return REPO


@pytest.fixture(scope="session")
def shipped_model() -> str:
    """The path of the shipped policy (skips the test where it is absent)."""
    from baselines.reference_scores import SHIPPED_MODEL

    path = REPO / SHIPPED_MODEL
    if not path.exists():
        pytest.skip("no shipped model")
    return str(path)


@pytest.fixture(scope="session")
def shipped_settings(shipped_model) -> dict:
    """The env settings the shipped model flies with (its JSON's ``env``)."""
    from baselines.sb3_policy import load_meta

    return load_meta(shipped_model)["env"]


@pytest.fixture(scope="session")
def copy_model():
    """``copy(src, dst, **meta_changes)``: a saved model's three files copied to ``dst`` (a .zip
    path), its JSON's top-level keys replaced by ``meta_changes`` (None removes one); returns
    ``dst`` as a string."""
    import json
    import shutil

    from baselines.sb3_policy import meta_path, norm_path

    def copy(src, dst, **meta_changes) -> str:
        src, dst = str(src), str(dst)
        shutil.copy(src, dst)
        shutil.copy(norm_path(src), norm_path(dst))
        with open(meta_path(src)) as f:
            meta = json.load(f)
        meta.update(meta_changes)
        with open(meta_path(dst), "w") as f:
            json.dump({k: v for k, v in meta.items() if v is not None}, f)
        return dst

    return copy


@pytest.fixture(params=MODEL_SCENARIOS)
def model_scenario(request) -> str:
    return request.param


@pytest.fixture(scope="session")
def assert_cell_reproduces():
    """A check that a published reference cell (metric -> mean, low, high) is what a re-run gives:
    to the bit for the scripted baselines; within 1e-6 (relative) for a learned policy, whose
    float32 network gives its last bits by the CPU's matrix kernels (measured: the shipped policy's
    `paper_obstacle` RMSE moved by 1.7e-9 relative between the machine that published it and
    another, every episode's outcome the same)."""
    import numpy as np

    def check(published: dict, got: dict, learned: bool, where=()) -> None:
        tol = 1e-6 if learned else 1e-12
        for m, s in published.items():
            for k in ("mean", "low", "high"):
                a, b = s[k], got[m][k]
                assert (a is None and not np.isfinite(b)) or a == pytest.approx(b, rel=tol, abs=tol), (*where, m, k)

    return check
