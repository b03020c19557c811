"""formation_env: a virtual-leader formation of quadrotors with APF collision avoidance.

Entry points:

* :func:`parallel_env` - PettingZoo ParallelEnv (the default scenario is ``paper_obstacle``).
* :func:`env` - the same as a PettingZoo AEC env, through PettingZoo's conversion.
* :func:`raw_env` - the ParallelEnv class itself.
* :func:`scenario_names` - every named scenario.
* ``gymnasium.make("formation_env/Formation-v0", ...)`` and ``gymnasium.make_vec(...)`` - the
  formation as one agent (registered on import; :mod:`formation_env.vector`).
* :func:`formation_env.sb3.make_vec_env` - an SB3 VecEnv, one slot per (environment, agent).
"""

from __future__ import annotations

from typing import Any

from formation_env.config import FormationConfig, make_config
from formation_env.env import FormationParallelEnv
from formation_env.scenarios import scenario_names
from formation_env.vector import register as _register_gymnasium

_register_gymnasium()

__version__ = "0.2.0"  # the package version: pyproject.toml reads it from here
__all__ = ["FormationConfig", "FormationParallelEnv", "env", "make_config", "parallel_env", "raw_env",
           "scenario_names"]

raw_env = FormationParallelEnv


def parallel_env(scenario: str | None = None, **config: Any) -> FormationParallelEnv:
    """A PettingZoo ParallelEnv of ``scenario`` (default ``"paper_obstacle"``) with ``config`` overrides."""
    return FormationParallelEnv(scenario, **config)


def env(scenario: str | None = None, **config: Any):
    """The same environment as a PettingZoo AEC env (``parallel_to_aec`` with order enforcing)."""
    from pettingzoo.utils.conversions import parallel_to_aec

    return parallel_to_aec(FormationParallelEnv(scenario, **config))
