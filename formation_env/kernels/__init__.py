"""The compiled step, in named parts (numba, batch-first over ``n = B N`` agents):

* :mod:`~formation_env.kernels.integrate` - RK4 over eqs. 1-6 with the PD cascade (eqs. 7-16);
  Kutta's RK3 for rotor-level airframes;
* :mod:`~formation_env.kernels.sense` - the observation vectors and the neighbour scan;
* :mod:`~formation_env.kernels.contacts` - collision, crash and bounds tests;
* :mod:`~formation_env.kernels.assess` - the pass after the physics (per environment, or per
  agent for fewer environments than threads): sense,
  contacts, the reward terms of :func:`formation_env.rewards.reward_terms`, and
  :mod:`~formation_env.kernels.bookkeeping` (who is still flying, the episode accumulators, the
  time to goal, done);
* :mod:`~formation_env.kernels.records` - the named records between them and the constants that
  name their rows and bits.

Every kernel has a serial and a threaded variant from one source
(:mod:`~formation_env.kernels.compiling`); they give the same bits.
"""

from formation_env.kernels.assess import assess
from formation_env.kernels.compiling import PARALLEL_THRESHOLD
from formation_env.kernels.integrate import BLOCK, advance, advance_rotors
from formation_env.kernels.sense import sense

__all__ = ["BLOCK", "PARALLEL_THRESHOLD", "advance", "advance_rotors", "assess", "sense"]
