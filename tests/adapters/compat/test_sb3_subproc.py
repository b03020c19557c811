import math

from compat_helpers import load_example, require

from formation_env.core import METRICS


def test_sb3_ppo_on_a_plain_subprocvecenv_over_the_gymnasium_id():
    require("stable_baselines3")
    out = load_example("sb3_subproc").train(steps=2048, envs=2, episode_seconds=10.0)
    assert out["steps"] >= 2048
    assert out["losses"] and all(math.isfinite(v) for v in out["losses"].values())
    assert len(out["episodes"]) >= 2  # 100-step episodes (or shorter: crashes)
    for m, mon in zip(out["episodes"], out["monitor"]):
        assert set(m) == set(METRICS) and 1 <= m["length"] <= 100
        assert mon["l"] == m["length"] and math.isclose(mon["r"], m["return"], rel_tol=1e-4, abs_tol=1e-4)
