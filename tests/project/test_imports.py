"""Every module of the package and of the baselines imports (a moved name fails here, not in a
user's first command); modules of optional extras may refuse only with an error naming the extra."""

import importlib
import pkgutil

import pytest

import baselines
import formation_env

OPTIONAL = {"formation_env.rllib": "ray", "baselines.train_rllib": "ray", "baselines.rllib_policy": "torch"}


def _modules():
    for package in (formation_env, baselines):
        yield package.__name__
        for info in pkgutil.walk_packages(package.__path__, package.__name__ + "."):
            yield info.name


@pytest.mark.parametrize("name", sorted(_modules()))
def test_module_imports(name):
    try:
        importlib.import_module(name)
    except ImportError as e:
        missing = OPTIONAL.get(name)
        if missing is None or missing not in str(e):
            raise
