"""formation_env: a virtual-leader formation of quadrotors with APF collision avoidance.

Entry points:

* :func:`parallel_env` - PettingZoo ParallelEnv (the default scenario is ``paper_obstacle``).
* :func:`env` - the same as a PettingZoo AEC env, through PettingZoo's conversion.
* :func:`raw_env` - the ParallelEnv class itself.
* :func:`scenario_names` - every named scenario.
* ``gymnasium.make("formation_env/Formation-v0", ...)`` and ``gymnasium.make_vec(...)`` - the
  formation as one agent (registered on import; :mod:`formation_env.vector`).
* :func:`formation_env.sb3.make_vec_env` - an SB3 VecEnv, one slot per (environment, agent).

Bad inputs raise the errors of :mod:`formation_env.validation` (see ``docs/reliability.md``):
:class:`ConfigError` (a ValueError; :class:`ConfigTypeError` also a TypeError), :class:`ActionError`,
:class:`SeedError`, all :class:`InputError`; :class:`ResetNeeded` (a RuntimeError) for a step
before ``reset`` or past the end of an episode.
"""

from __future__ import annotations

from typing import Any

from formation_env.config import FormationConfig
from formation_env.env import FormationParallelEnv
from formation_env.scenarios import make_config, scenario_names
from formation_env.validation import (
    ActionError,
    ActionTypeError,
    ConfigError,
    ConfigTypeError,
    InputError,
    ResetNeeded,
    SeedError,
    SeedTypeError,
)
from formation_env.vector import register as _register_gymnasium

_register_gymnasium()

__version__ = "0.2.0"  # the package version: pyproject.toml reads it from here
__all__ = [
    "ActionError",
    "ActionTypeError",
    "ConfigError",
    "ConfigTypeError",
    "FormationConfig",
    "FormationParallelEnv",
    "InputError",
    "ResetNeeded",
    "SeedError",
    "SeedTypeError",
    "env",
    "make_config",
    "parallel_env",
    "raw_env",
    "scenario_names",
]

raw_env = FormationParallelEnv


def parallel_env(scenario: str | None = None, **config: Any) -> FormationParallelEnv:
    """A PettingZoo ParallelEnv of ``scenario`` (default ``"paper_obstacle"``) with ``config`` overrides."""
    return FormationParallelEnv(scenario, **config)


def env(scenario: str | None = None, **config: Any):
    """The same environment as a PettingZoo AEC env (``parallel_to_aec`` with order enforcing)."""
    from pettingzoo.utils.conversions import parallel_to_aec

    return parallel_to_aec(FormationParallelEnv(scenario, **config))
