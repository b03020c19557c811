import math

from compat_helpers import load_example, require

from formation_env.core import METRICS


def test_tianshou_ppo_on_the_gymnasium_env():
    require("tianshou")
    out = load_example("tianshou_ppo").train(steps=2048, envs=4, episode_seconds=10.0)
    assert out["losses"] and all(math.isfinite(v) for v in out["losses"])
    assert len(out["episodes"]) >= 10  # 100-step episodes or shorter (a crash ends the joint episode)
    for m in out["episodes"]:
        assert set(m) == set(METRICS) and 1 <= m["length"] <= 100
