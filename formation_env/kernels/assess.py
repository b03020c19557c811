"""Assess: the rest of an agent step after the physics, one environment per iteration (or, for
fewer environments than threads, one agent per iteration: :func:`_assess_by_agent`): sense,
contacts and crashes, rewards, episode bookkeeping."""

from __future__ import annotations

import numba
import numpy as np
from numba import prange

from formation_env.kernels.bookkeeping import close_env, record_agent
from formation_env.kernels.compiling import PARALLEL_THRESHOLD, flat_entries, inline, pick, serial_and_threaded
from formation_env.kernels.contacts import end_flags
from formation_env.kernels.records import (
    ENV_ROWS,
    EVENT_AGENT,
    EVENT_CRASH,
    EVENT_OBSTACLE,
    EVENT_OUT_OF_BOUNDS,
    EVENT_ROWS,
    EVENT_TERMINATED,
    FLAG_AGENT,
    FLAG_CRASH,
    FLAG_OBSTACLE,
    FLAG_OUT_OF_BOUNDS,
    FLAGS_COLLIDED,
    FLAGS_CRASHED,
    REAL_CLEARANCE,
    REAL_REWARD,
    REAL_ROWS,
    REAL_SLOT_ERROR,
    REAL_TERMS,
    AgentOutputs,
    Episode,
    Formation,
    Nearest,
    Rules,
    Sensor,
    World,
)
from formation_env.kernels.sense import build_cells, cells_and_pairs, observe_agent
from formation_env.rewards import NUM_TERMS, reward_terms

_reward_terms = inline(reward_terms)


@inline
def _mean_square_action(actions, i):
    """The mean squared action of agent ``i``, clipped to [-1, 1] as the integrator flies it."""
    a_sq = 0.0
    for c in range(actions.shape[1]):
        a = min(max(actions[i, c], -1.0), 1.0)
        a_sq += a * a
    return a_sq / actions.shape[1]


@inline
def _out_of_episode(obs, real, events, i):
    """Agent ``i`` was out of the episode already: it observes nothing, earns nothing."""
    obs[i, :] = 0.0
    for c in range(REAL_ROWS):
        real[c, i] = 0.0
    for c in range(EVENT_ROWS):
        events[c, i] = False
    real[REAL_SLOT_ERROR, i] = np.inf
    real[REAL_CLEARANCE, i] = np.inf


@inline
def _write_events(events, i, f):
    events[EVENT_TERMINATED, i] = f != 0
    events[EVENT_OBSTACLE, i] = (f & FLAG_OBSTACLE) != 0
    events[EVENT_AGENT, i] = (f & FLAG_AGENT) != 0
    events[EVENT_CRASH, i] = (f & FLAG_CRASH) != 0
    events[EVENT_OUT_OF_BOUNDS, i] = (f & FLAG_OUT_OF_BOUNDS) != 0


@inline
def _reward(real, i, slot_error, f, action_sq, clearance, weights):
    """Write agent ``i``'s reward terms and their sum (in TERMS order) into ``real``; return the sum."""
    t = _reward_terms(
        True, slot_error, (f & FLAGS_COLLIDED) != 0, (f & FLAGS_CRASHED) != 0, action_sq, clearance, weights
    )
    total = t[0]
    for c in range(NUM_TERMS):
        real[REAL_TERMS + c, i] = t[c]
        if c > 0:
            total += t[c]
    real[REAL_REWARD, i] = total
    return total


@inline
def _assess_agent(
    i, env, slot, state, sensed, actions, min_clearance, min_z, formation, world, sensor, rules, nearest, grid, paired,
    obs, real, events,
):  # fmt: skip
    """Sense, test and reward agent ``i`` (the ``slot``-th of env ``env``, which flew the step):
    its observation, events, slot error, clearance and reward terms into ``obs``, ``real`` and
    ``events`` (an ``AgentOutputs``' arrays). Returns ``(end flags, slot error, touching pairs of
    higher index, reward)`` for the episode's bookkeeping."""
    contact = 2.0 * world.quad_radius
    err, closest, touching = observe_agent(
        obs[i], i, env, slot, state, sensed, formation, world, sensor, nearest, grid, paired
    )
    f = end_flags(state, i, min_clearance[i], min_z[i], closest, contact, rules.bounds)
    _write_events(events, i, f)
    clearance = min(min_clearance[i], closest - contact)
    real[REAL_SLOT_ERROR, i] = err
    real[REAL_CLEARANCE, i] = clearance
    reward = _reward(real, i, err, f, _mean_square_action(actions, i), clearance, rules.weights)
    return f, err, touching, reward


@inline
def _book_agent(alive, flags, last_error, acc, i, env, f, err, touching, min_clearance, flying, squared_error):
    """Agent ``i``'s step into the episode's arrays (:func:`record_agent`); returns the env's count
    of agents still flying and the sum of their squared slot errors, updated."""
    if record_agent(alive, flags, last_error, acc, i, env, f, err, touching, min_clearance):
        return flying + 1, squared_error + err * err
    return flying, squared_error


def _assess(
    state, sensed, actions, min_clearance, min_z, formation, world, sensor, rules, episode, nearest, out, env_flags
):
    """Sense, test, reward and book one agent step, one environment per iteration.

    ``state`` (n, 12) after the physics; ``sensed`` (n,) the agents that flew in the step (they are
    sensed, tested and rewarded); ``actions`` (n, A) the agents' own; ``min_clearance``, ``min_z``
    (n,) from :func:`formation_env.kernels.integrate.advance`; the records of
    :mod:`formation_env.kernels.records`. Writes ``out`` (an ``AgentOutputs``) and ``env_flags``
    (ENV_ROWS, B); updates ``episode`` in place.
    """
    # The records' arrays as locals: the threaded loop below must see them as plain arrays.
    obs, real, events = out
    alive, flags, last_error, acc, steps, goal_time = episode
    # Written as a row (1, B): the threaded loop drops writes to a 1-d array at its own index
    # (numba's parfor dead-code removal does not see that the array is the record's).
    goal_row = goal_time.reshape(1, -1)
    agents = world.agents_per_env
    n_env = state.shape[0] // agents
    best_ds, best_js = nearest.neighbor_distance, nearest.neighbor_index  # plain arrays for pair_scan
    closest2s, touching_counts = nearest.pair_closest2, nearest.pair_touching
    for env in prange(n_env):
        first = env * agents
        step_return = 0.0
        flying = 0  # agents still in the episode after this step, and their squared slot errors
        squared_error = 0.0
        grid, paired = cells_and_pairs(
            env, first, state, sensed, world, sensor, nearest, best_ds, best_js, closest2s, touching_counts
        )
        for i in range(first, first + agents):
            if not sensed[i]:
                _out_of_episode(obs, real, events, i)
                last_error[i] = np.nan
                continue
            f, err, touching, reward = _assess_agent(
                i, env, i - first, state, sensed, actions, min_clearance, min_z, formation, world, sensor, rules,
                nearest, grid, paired, obs, real, events,
            )  # fmt: skip
            step_return += reward
            flying, squared_error = _book_agent(
                alive, flags, last_error, acc, i, env, f, err, touching, min_clearance[i], flying, squared_error
            )
        close_env(acc, steps, goal_row, env, env_flags, step_return, agents, flying, squared_error, rules)


def _assess_by_agent(
    state, sensed, actions, min_clearance, min_z, formation, world, sensor, rules, episode, nearest, out, env_flags,
    grids, tally,
):  # fmt: skip
    """:func:`_assess` with its threads over agents, for batches of fewer environments than
    threads (one environment per thread would leave threads idle): the cell lists one
    environment per iteration (into ``grids`` (5, B)), then each agent's sensing (each scanning
    its own cells: a pair scan would run one environment on one thread), tests and rewards one
    agent per iteration (its end flags and touching pairs into ``tally`` (2, n)), then the
    bookkeeping one environment per iteration, in agent order. The same arithmetic in the same
    order: the same bits as :func:`_assess`."""
    obs, real, events = out
    alive, flags, last_error, acc, steps, goal_time = episode
    goal_row = goal_time.reshape(1, -1)
    agents = world.agents_per_env
    n_env = state.shape[0] // agents
    for env in prange(n_env):
        x0, y0, h, nx, ny = build_cells(env, env * agents, state, sensed, world, sensor, nearest)
        grids[0, env], grids[1, env], grids[2, env], grids[3, env], grids[4, env] = x0, y0, h, nx, ny
    for i in prange(state.shape[0]):
        env = i // agents
        if not sensed[i]:
            _out_of_episode(obs, real, events, i)
            continue
        grid = (grids[0, env], grids[1, env], grids[2, env], int(grids[3, env]), int(grids[4, env]))
        f, _, touching, _ = _assess_agent(
            i, env, i - env * agents, state, sensed, actions, min_clearance, min_z, formation, world, sensor, rules,
            nearest, grid, False, obs, real, events,
        )  # fmt: skip
        tally[0, i] = f
        tally[1, i] = touching
    for env in prange(n_env):
        first = env * agents
        step_return = 0.0
        flying = 0
        squared_error = 0.0
        for i in range(first, first + agents):
            if not sensed[i]:
                last_error[i] = np.nan
                continue
            step_return += real[REAL_REWARD, i]
            flying, squared_error = _book_agent(
                alive, flags, last_error, acc, i, env, tally[0, i], real[REAL_SLOT_ERROR, i], tally[1, i],
                min_clearance[i], flying, squared_error,
            )  # fmt: skip
        close_env(acc, steps, goal_row, env, env_flags, step_return, agents, flying, squared_error, rules)


# The parameters both loops take, in order: the records' fields go flat (flat_entries).
_PARTS = (
    "state",
    "sensed",
    "actions",
    "min_clearance",
    "min_z",
    Formation,
    World,
    Sensor,
    Rules,
    Episode,
    Nearest,
    AgentOutputs,
    "env_flags",
)
_assess_serial, _assess_threaded = serial_and_threaded(_assess)
_assess_serial_entry, _assess_threaded_entry = flat_entries(
    _assess_serial, _assess_threaded, *_PARTS, namespace=globals()
)
_assess_by_agent_serial, _assess_by_agent_threaded = serial_and_threaded(_assess_by_agent)
_assess_by_agent_serial_entry, _assess_by_agent_threaded_entry = flat_entries(
    _assess_by_agent_serial, _assess_by_agent_threaded, *_PARTS, "grids", "tally", namespace=globals()
)

# Threads go over agents when a batch has fewer environments than this many per thread: one
# environment of 4,096 quadrotors on two threads leaves one idle. Measured on two threads,
# alternating in one process (docs/benchmarks.md): 1 x 4,096 cost 590 ns per agent step over
# agents, 666 over environments; 3 x 1,024 costs less over environments (576 against 632, the
# pair scans), so only fewer environments than threads go over agents.
ENVS_PER_THREAD = 1


def threads_over_agents(n: int, agents_per_env: int) -> bool:
    """Whether a threaded step of ``n`` agents runs :func:`_assess_by_agent`."""
    return n >= PARALLEL_THRESHOLD and n // agents_per_env < ENVS_PER_THREAD * numba.get_num_threads()


def assess(state, sensed, actions, min_clearance, min_z, formation, world, sensor, rules, episode, nearest):
    """Run :func:`_assess` through the serial or the threaded loop (or :func:`_assess_by_agent`,
    see :func:`threads_over_agents`) into new arrays; returns ``(AgentOutputs, env_flags
    (ENV_ROWS, B) bool)``."""
    n = state.shape[0]
    out = AgentOutputs(
        np.empty((n, sensor.low.shape[0]), dtype=np.float32),
        np.empty((REAL_ROWS, n)),
        np.empty((EVENT_ROWS, n), dtype=np.bool_),
    )
    n_env = n // world.agents_per_env
    env_flags = np.empty((ENV_ROWS, n_env), dtype=np.bool_)
    args = (
        state,
        sensed,
        actions,
        min_clearance,
        min_z,
        *formation,
        *world,
        *sensor,
        *rules,
        *episode,
        *nearest,
        *out,
        env_flags,
    )
    if threads_over_agents(n, world.agents_per_env):
        pick(_assess_by_agent_serial_entry, _assess_by_agent_threaded_entry, n)(
            *args, np.empty((5, n_env)), np.empty((2, n), dtype=np.int64)
        )
    else:
        pick(_assess_serial_entry, _assess_threaded_entry, n)(*args)
    return out, env_flags
