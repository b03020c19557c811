"""Smoke tests of the recipes in examples/, one library each.

A test whose library is not installed in the running environment is skipped, unless the
library is named in ``FORMATION_COMPAT_REQUIRE`` (comma-separated import names, as ``make test``
and ``make compat`` set it): then it fails, so that CI cannot pass on a skip.
"""

from __future__ import annotations

import importlib
import importlib.util
import os
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[3] / "examples"


def require(module: str):
    """Import ``module`` or skip (fail where FORMATION_COMPAT_REQUIRE names it)."""
    required = {m.strip() for m in os.environ.get("FORMATION_COMPAT_REQUIRE", "").split(",") if m.strip()}
    try:
        return importlib.import_module(module)
    except ImportError as e:
        if module in required:
            pytest.fail(f"{module} is required here (FORMATION_COMPAT_REQUIRE) but cannot be imported: {e}")
        pytest.skip(f"{module} is not installed in this environment ({e}); `make compat` runs this test")


def load_example(name: str):
    """The module examples/<name>.py."""
    path = EXAMPLES / f"{name}.py"
    spec = importlib.util.spec_from_file_location(f"examples_{name}", path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod
    spec.loader.exec_module(mod)
    return mod
