import math

from compat_helpers import load_example, require

from formation_env.core import METRICS


def test_agilerl_ippo_trains_on_the_fixed_agent_set_with_finite_losses():
    require("agilerl")
    out = load_example("agilerl_ippo").train(steps=2000, learn_step=500, episode_seconds=10.0)
    assert out["steps"] == 2000
    assert out["losses"] and all(math.isfinite(v) for v in out["losses"])  # no NaN padding, no NaN loss
    assert len(out["episodes"]) >= 10
    for m in out["episodes"]:
        assert set(m) == set(METRICS) and 1 <= m["length"] <= 100
