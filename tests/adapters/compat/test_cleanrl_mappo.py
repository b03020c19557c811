import math

from compat_helpers import load_example

from formation_env.core import METRICS


def test_cleanrl_style_mappo_with_a_centralised_critic_on_env_state():
    out = load_example("cleanrl_mappo").train(steps=2048, envs=4, rollout=128, episode_seconds=10.0)
    assert out["steps"] == 2048
    assert out["losses"] and all(math.isfinite(v) for v in out["losses"])
    assert len(out["episodes"]) >= 16  # 4 envs x 512 steps of 100-step episodes
    for m in out["episodes"]:
        assert set(m) == set(METRICS) and 1 <= m["length"] <= 100
