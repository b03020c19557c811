"""Slot assignment in the core: each agent observes the error to its assigned slot, the info
reports the slot, and a reversed start forms up without a collision where fixed slots collide."""

import numpy as np
import pytest

import formation_env
from baselines import PDPolicy
from formation_env import formation as F
from formation_env.core import FormationCore
from formation_env.scenarios import make_config


def reversed_start(n=8, spacing=1.5, gap=4.0):
    """Abreast starts ``gap`` m behind a line formation, in the reverse order across the path."""
    g = F.formation_offsets("line", n, spacing)
    return tuple(map(tuple, (g[::-1] + np.array([-gap, 0.0])).tolist()))


def test_each_agent_observes_the_error_to_its_assigned_slot():
    cfg = make_config("paper_open", num_agents=8, formation="line", start=reversed_start(), slot_assignment="hungarian")
    core = FormationCore(cfg, num_envs=3)
    obs = core.reset(seeds=[0, 1, 2])
    for e in range(3):
        np.testing.assert_array_equal(core.slot_of[e], np.arange(8)[::-1])  # the reversal undone
    lead = cfg.path.position(0.0)
    target = lead + cfg.offsets()[core.slot_of, :2]  # (B, N, 2) from the config's own offsets
    np.testing.assert_allclose(obs[..., :2], target - core.state[..., :2], atol=1e-5)
    r = core.step(np.zeros((3, 8, 3)))
    lead = cfg.path.position(cfg.agent_dt)
    np.testing.assert_allclose(r.obs[..., :2], lead + cfg.offsets()[core.slot_of, :2] - core.state[..., :2], atol=1e-5)
    np.testing.assert_allclose(
        r.slot_error, np.linalg.norm(core.slots()[0] - core.state[..., :3], axis=-1), rtol=1e-12, atol=1e-12
    )


def test_fixed_assignment_and_an_identity_match_give_the_same_bits():
    cfgs = [make_config("forest", slot_assignment=a, start="slots") for a in ("fixed", "hungarian")]
    runs = []
    for cfg in cfgs:
        core = FormationCore(cfg, num_envs=4)
        out = [core.reset(seeds=[0, 1, 2, 3])]
        rng = np.random.default_rng(0)
        for _ in range(5):
            out.append(core.step(rng.uniform(-1, 1, (4, 3, 3))).obs)
        runs.append((core.slot_of.copy(), out))
    np.testing.assert_array_equal(runs[1][0], np.tile(np.arange(3), (4, 1)))  # starts on the slots: identity
    for a, b in zip(runs[0][1], runs[1][1]):
        assert a.tobytes() == b.tobytes()


@pytest.mark.parametrize("assignment,collides", [("fixed", True), ("hungarian", False)])
def test_reversed_start_forms_up_without_collisions_only_with_the_assignment(assignment, collides):
    env = formation_env.parallel_env(
        "paper_open", num_agents=8, formation="line", start=reversed_start(), slot_assignment=assignment
    )
    obs, infos = env.reset(seed=0)
    # The info reports the slot with an assignment (and has no "slot" key with fixed slots).
    slots = [infos[a].get("slot", -1) for a in env.possible_agents]
    assert slots == (list(range(8))[::-1] if assignment == "hungarian" else [-1] * 8)
    policy = PDPolicy(env)
    hit = False
    for _ in range(120):
        obs, _, _, _, infos = env.step(policy(obs))
        hit |= any(i["agent_collision"] for i in infos.values())
        assert all(infos[a].get("slot", -1) == slots[int(a.split("_")[1])] for a in infos)
        if not env.agents:
            break
    assert hit == collides


def _best_total(positions, slots, live):
    """The least total squared distance of the live quadrotors to any slots (brute force)."""
    import itertools

    who = np.flatnonzero(live)
    return min(
        float(((positions[who] - slots[list(p)]) ** 2).sum())
        for p in itertools.permutations(range(len(slots)), len(who))
    )


def test_rematching_in_flight_takes_the_best_slots_where_the_quadrotors_are():
    # Six quadrotors thrown about by random setpoints in a grid 0.6 m apart (collisions lose some):
    # every third agent step the live ones are matched afresh, optimal against brute force, to
    # the slots where they are then, and hold that match in between; the step's observation
    # and slot error are to the new slots.
    every, n, b = 3, 6, 2
    cfg = make_config(
        "paper_open", num_agents=n, formation="grid", formation_spacing=0.6, start="slots",
        slot_assignment="hungarian", slot_reassign_every=every,
    )  # fmt: skip
    core = FormationCore(cfg, num_envs=b)
    core.reset(seeds=[4, 5])
    rng = np.random.default_rng(0)
    offsets = cfg.offsets()[:, :2]
    changes = lost = 0
    for _ in range(30):
        before, flew = core.slot_of.copy(), core.alive.copy()
        r = core.step(rng.uniform(-1, 1, (b, n, 3)))
        lead = cfg.path.position(core.time()[0])
        for e in range(b):
            if core.steps[e] % every or not flew[e].any():
                np.testing.assert_array_equal(core.slot_of[e], before[e])
                continue
            slots = lead + offsets
            mine = ((core.state[e, :, :2] - slots[core.slot_of[e]]) ** 2).sum(axis=-1)
            assert mine[flew[e]].sum() == pytest.approx(_best_total(core.state[e, :, :2], slots, flew[e]), rel=1e-12)
            assert sorted(core.slot_of[e].tolist()) == list(range(n))
            changes += not np.array_equal(core.slot_of[e], before[e])
        seen = r.active
        target = lead + offsets[core.slot_of]
        np.testing.assert_allclose(r.obs[..., :2][seen], (target - core.state[..., :2])[seen], atol=1e-5)
        np.testing.assert_allclose(
            r.slot_error[seen], np.linalg.norm(core.slots()[0] - core.state[..., :3], axis=-1)[seen], rtol=1e-12
        )
        lost += int((~core.alive & flew).sum())
        if r.done.any():
            core.reset(mask=r.done)
    assert changes >= 3 and lost >= 1  # the matching did change, and with quadrotors lost


def test_rematching_keeps_the_match_of_a_formation_that_holds_together():
    # Quadrotors holding still while the slots move on together: each re-match is the reset's
    # (the least squared distances do not change under a common translation), to the bit.
    runs = []
    for every in (0, 1):
        cfg = make_config("swarm_64_rings", slot_reassign_every=every)
        core = FormationCore(cfg, num_envs=2)
        out = [core.reset(seeds=[0, 1])]
        for _ in range(10):
            out.append(core.step(np.zeros((2, 64, 3))).obs)
        runs.append((core.slot_of.copy(), out))
    np.testing.assert_array_equal(runs[0][0], runs[1][0])
    assert all(a.tobytes() == b.tobytes() for a, b in zip(runs[0][1], runs[1][1]))


def test_the_info_reports_the_slots_of_the_latest_match():
    # The random setpoints re-match the slots (the first test); each step's info has that match.
    env = formation_env.parallel_env(
        "paper_open", num_agents=6, formation="grid", formation_spacing=0.6, start="slots",
        slot_assignment="hungarian", slot_reassign_every=1,
    )  # fmt: skip
    env.reset(seed=3)
    rng = np.random.default_rng(1)
    reported = set()
    for _ in range(20):
        _, _, _, _, infos = env.step({a: rng.uniform(-1, 1, 3) for a in env.agents})
        slot_of = env.unwrapped.core.slot_of[0]
        assert all(infos[a]["slot"] == slot_of[int(a.split("_")[1])] for a in infos)
        reported.add(tuple(infos[a]["slot"] for a in sorted(infos)))
        if not env.agents:
            break
    assert len(reported) > 1  # the match changed in flight, and the info followed it
