"""The cell list of the neighbour search against comparing every pair: the same neighbours, in
the same order, the same contacts and clearances, bit for bit (formation_env.kernels.sense)."""

import numpy as np
import pytest

from formation_env import kernels
from formation_env.core import FormationCore
from formation_env.kernels.records import CELL_LIST_MIN_AGENTS, Formation, World, nearest_scratch
from formation_env.observations import ObservationLayout
from formation_env.scenarios import make_config
from formation_env.simulate import sensor_of


def crowd(rng, b, n):
    """States of ``b`` environments of ``n`` agents: lattice points (many equal distances: ties),
    jittered ones, a far-off straggler, one environment spread over 5 km (the cells grow to fit
    the list), some agents not sensed."""
    s = np.zeros((b, n, 12))
    side = int(np.ceil(np.sqrt(n)))
    lattice = np.stack([np.arange(n) % side, np.arange(n) // side], -1) * 0.75
    s[:, :, :2] = lattice
    s[:, :, 2] = 1.0
    s[1, :, :3] += rng.normal(scale=0.3, size=(n, 3))
    s[1, 0, :2] = (400.0, -300.0)  # alone: its nearest neighbour is 400 m away
    s[2, :, 0] = rng.uniform(0.0, 5000.0, n)
    s[:, :, 3:6] = rng.normal(size=(b, n, 3))
    sensed = rng.random((b, n)) < 0.9
    return s.reshape(b * n, 12), sensed.reshape(-1)


@pytest.mark.parametrize("k,radius", [(6, 2.0), (0, 2.0), (1, 0.5), (12, 6.0)])
def test_sensing_with_cells_equals_every_pair(k, radius):
    rng = np.random.default_rng(k)
    b, n = 3, 150
    state, sensed = crowd(rng, b, n)
    layout = ObservationLayout(k, 2, radius)
    formation = Formation(rng.normal(size=(b, 4)), rng.normal(size=(b * n, 2)))
    world = World(n, np.zeros((b, 0, 3)), np.zeros((b, 0), bool), 0.15)
    out = []
    for cells in (True, False):
        scratch = nearest_scratch(b * n, k, 2, n, cells=cells)
        assert (scratch.cell_start.shape[0] > 0) == cells
        obs, err = kernels.sense(state, sensed, formation, world, sensor_of(layout, 1.0), scratch)
        out.append((obs, err, scratch.neighbor_index.copy()))
    assert out[0][0].tobytes() == out[1][0].tobytes()
    assert out[0][1].tobytes() == out[1][1].tobytes()
    if k:
        np.testing.assert_array_equal(out[0][2][sensed], out[1][2][sensed])  # the same neighbours, same order


def _run(cfg, b, cells, steps=25):
    core = FormationCore(cfg, b)
    n = cfg.num_agents
    core._nearest = nearest_scratch(b * n, core.layout.num_neighbors, core.layout.num_obstacles, n, cells=cells)
    rng = np.random.default_rng(1)
    chunks = [core.reset(seeds=list(range(b))).tobytes()]
    for _ in range(steps):
        r = core.step(rng.uniform(-1, 1, (b, n, core.action_dim)))
        chunks += [a.tobytes() for a in (r.obs, r.real, r.events, core.state)]
        if r.done.any():
            chunks.append(repr(core.episode_metrics_of(np.flatnonzero(r.done))).encode())
            core.reset(mask=r.done)
    return chunks


@pytest.mark.parametrize("b", [1, 4])  # 4 x 128 agents: the threaded loop
def test_steps_with_cells_equal_every_pair(b):
    # A tight grid (0.5 m) flown with random setpoints: contacts, ends and neighbours change every step.
    cfg = make_config("swarm_64_forest", num_agents=128, formation_spacing=0.5, start_noise=0.05)
    a, p = _run(cfg, b, True), _run(cfg, b, False)
    assert len(a) == len(p) and all(x == y for x, y in zip(a, p))


def test_threads_over_agents_give_the_bits_of_threads_over_environments(monkeypatch):
    # One environment of 600 on two threads: the threaded step runs its threads over agents
    # (each agent scanning its own cells); with that loop turned off, over environments (the
    # pair scan first). Every output and the episodes' ends must be the same.
    import importlib

    assess = importlib.import_module("formation_env.kernels.assess")  # the module, not the function
    cfg = make_config("swarm_64_forest", num_agents=600, formation_spacing=0.5, start_noise=0.05)
    monkeypatch.setattr(assess.numba, "get_num_threads", lambda: 2)  # the choice as on two threads
    assert assess.threads_over_agents(600, 600) and not assess.threads_over_agents(3 * 1024, 1024)
    by_agent = _run(cfg, 1, True, steps=15)
    monkeypatch.setattr(assess, "ENVS_PER_THREAD", 0)
    assert not assess.threads_over_agents(600, 600)
    by_env = _run(cfg, 1, True, steps=15)
    assert len(by_agent) == len(by_env) and all(x == y for x, y in zip(by_agent, by_env))


def test_the_search_is_chosen_by_agents_per_environment():
    assert nearest_scratch(3 * 1000, 2, 4, 3).cell_start.shape[0] == 0  # every pair for 3
    assert nearest_scratch(CELL_LIST_MIN_AGENTS * 2, 6, 4, CELL_LIST_MIN_AGENTS).cell_start.shape[0] == 2
    core = FormationCore(make_config("paper_obstacle"), 8)
    assert core._nearest.cell_start.shape[0] == 0  # the paper's default: every pair, as before


def test_clearance_to_a_far_neighbour_with_cells_equals_every_pair():
    # A straggler 47 m from the rest: its clearance (to the nearest quadrotor's surface) is found
    # by rings of cells far beyond the sensing radius, and must be the all-pairs one.
    grid = np.stack([np.arange(80) % 9, np.arange(80) // 9], -1).astype(float)
    start = grid - grid.mean(axis=0)
    start[-1] += (40.0, 25.0)
    cfg = make_config("paper_open", num_agents=80, formation="grid", formation_spacing=1.0, start=start)
    out = []
    for cells in (True, False):
        core = FormationCore(cfg, 1)
        core._nearest = nearest_scratch(80, core.layout.num_neighbors, core.layout.num_obstacles, 80, cells=cells)
        core.reset(seeds=[0])
        r = core.step(np.zeros((1, 80, 3)))
        out.append(r.real.copy())
    assert out[0].tobytes() == out[1].tobytes()
    assert 40.0 < out[0][1][0, -1] < 55.0  # REAL_CLEARANCE of the straggler: it is real, not inf
