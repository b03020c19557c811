import math

import numpy as np
from compat_helpers import load_example, require

import formation_env
from formation_env.core import METRICS
from formation_env.wrappers import FlatInfo


def test_torchrl_mappo_trains_on_the_fixed_agent_set_with_the_metrics_in_the_data():
    require("torchrl")
    out = load_example("torchrl_mappo").train(frames=2000, frames_per_batch=1000, episode_seconds=10.0)
    assert out["losses"] and all(math.isfinite(v) for v in out["losses"])
    assert len(out["episodes"]) >= 10  # 100-step episodes (fewer steps when every quadrotor crashed)
    for m in out["episodes"]:
        assert set(m) == set(METRICS) and 1 <= m["length"] <= 100


def test_torchrl_info_spec_holds_every_step_key_and_placeholders_are_zero():
    require("torchrl")
    import torch
    from torchrl.envs import PettingZooWrapper

    env = PettingZooWrapper(
        FlatInfo(
            formation_env.parallel_env(
                "paper_open", action_type="thrust_torque", agent_set="fixed", episode_seconds=1.0
            )
        ),
        done_on_any=False,
        use_mask=False,
        seed=0,
    )
    info_keys = set(env.observation_spec["quad", "info"].keys())
    assert {"active", "reward_terms/crash", "slot_error", "formation_episode/success"} <= info_keys
    td = env.reset()
    steps = []
    for _ in range(50):  # quad_1 drops (zero thrust), the others hover; 1 s of 20 ms steps
        a = np.zeros((3, 4), np.float32)
        a[1, 0] = -1.0
        td.set(("quad", "action"), torch.as_tensor(a))
        td = env.step(td)
        steps.append(td["next"].clone())
        td = td["next"]
        if bool(td["done"]):
            break
    assert len(steps) == 50 and bool(steps[-1]["done"])
    active = np.array([s["quad", "info", "active"].numpy().reshape(-1) for s in steps])
    crash = int(np.argmin(active[:, 1]))  # the first step quad_1 is a placeholder
    assert 10 < crash < 49 and active[:, [0, 2]].all() and not active[crash:, 1].any()
    assert all(float(s["quad", "reward"][1, 0]) == 0.0 and not s["quad", "observation"][1].any() for s in steps[crash:])
    assert float(steps[-1]["quad", "info", "formation_episode/crashes"][0]) == 1.0
    assert float(steps[-2]["quad", "info", "formation_episode/crashes"][0]) == 0.0  # only at the end
