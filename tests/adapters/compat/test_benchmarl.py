import math

from compat_helpers import load_example, require

from formation_env.core import METRICS


def test_benchmarl_mappo_on_a_custom_task_with_the_fixed_agent_set(tmp_path):
    require("benchmarl")
    out = load_example("benchmarl_mappo").train(
        frames=2000, frames_per_batch=1000, episode_seconds=10.0, out=str(tmp_path)
    )
    assert out["losses"] and all(math.isfinite(v) for v in out["losses"])
    assert len(out["episodes"]) >= 10
    for m in out["episodes"]:
        assert set(m) == set(METRICS) and 1 <= m["length"] <= 100
