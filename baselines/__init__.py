"""Baseline agents for formation_env, acting through the same interface as learned policies.

* :class:`APFPDPolicy` - the paper's policy: APF artificial-point search feeding the PD cascade.
* :class:`APFLOSPolicy` - not the paper's: APF + PD whose setpoint keeps a clear line of sight.
* :class:`PDPolicy` - formation tracking without avoidance (the paper's Figs. 8 and 9).
* :class:`RandomPolicy` - uniform random actions.

Each maps observations to actions: ``policy(obs_dict) -> action_dict`` for a PettingZoo env, or
``policy.act(obs_array)`` for any batch ``(..., D) -> (..., A)``.
"""

from baselines.apf_los import APFLOSPolicy
from baselines.apf_pd import APFPDPolicy
from baselines.common import Policy
from baselines.pd import PDPolicy
from baselines.random_policy import RandomPolicy
from baselines.registry import make_policy, policy_names

__all__ = ["APFLOSPolicy", "APFPDPolicy", "PDPolicy", "Policy", "RandomPolicy", "make_policy", "policy_names"]
