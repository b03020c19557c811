"""Sense: each agent's observation vector from the true state, and the neighbour scan that the
contact tests share.

The layout is :class:`formation_env.observations.ObservationLayout`'s (its table is in
:mod:`formation_env.observations`): own entries, then the nearest neighbours within the sensing
radius, then the obstacles whose surface is within it, nearest first, empty slots zero, every
value clipped to the observation space.

The neighbour scan of an agent finds three things: the k nearest sensed agents within the
sensing radius (nearest first, ties by lower index), the distance to the nearest sensed agent
at any distance, and how many of higher index touch it. Below
:data:`~formation_env.kernels.records.CELL_LIST_MIN_AGENTS` agents per environment it compares
every pair; from there, each environment's sensed agents are first sorted into a uniform grid
of square cells (:func:`build_cells`, a counting sort), and each agent visits the cells in rings
of growing Chebyshev distance around its own until every agent not yet visited is provably
farther than the sensing radius, the contact distance and the nearest one found. Where one
environment runs on one thread, :func:`pair_scan` first visits each pair of agents in the same or
adjacent cells once, for both agents (half the distances of each agent scanning its own 3 x 3
cells, the same ones), and only an agent whose nearest lies beyond a cell's width scans its
rings. The same distances are computed by the same arithmetic and the k nearest are kept by
(distance, index), whatever the order they come in, so the result is the all-pairs one bit for
bit (``tests/kernels/test_cell_list.py``).
"""

from __future__ import annotations

import numpy as np
from numba import prange

from formation_env.dynamics import PHI, PHI_DOT, PSI, PSI_DOT, THETA, THETA_DOT, VX, VY, VZ, X, Y, Z
from formation_env.kernels.compiling import flat_entries, inline, pick, serial_and_threaded
from formation_env.kernels.records import Formation, Nearest, Sensor, World
from formation_env.observations import (
    NEIGHBOR_DIM,
    NEIGHBOR_POSITION,
    NEIGHBOR_PRESENT,
    NEIGHBOR_VELOCITY,
    OBSTACLE_CENTRE,
    OBSTACLE_DIM,
    OBSTACLE_PRESENT,
    OBSTACLE_RADIUS,
    OWN_DIM,
)

# m: what the floating-point cell index may misplace a position by (far above the rounding of
# coordinates within +-1e6 m), taken off every distance bound of the ring search.
CELL_MARGIN = 1e-6


@inline
def keep_nearest(best_d, best_j, k, d, j):
    """Insert item ``j`` at distance ``d`` into the sorted k nearest (ties: the earlier item first)."""
    if d >= best_d[k - 1]:
        return
    q = k - 1
    while q > 0 and best_d[q - 1] > d:
        best_d[q] = best_d[q - 1]
        best_j[q] = best_j[q - 1]
        q -= 1
    best_d[q] = d
    best_j[q] = j


@inline
def keep_nearest_indexed(best_d, best_j, k, d, j):
    """:func:`keep_nearest` ordered by (distance, index), whatever the order items come in: the
    same k nearest, in the same order, as :func:`keep_nearest` fed in increasing index."""
    if d > best_d[k - 1] or (d == best_d[k - 1] and j > best_j[k - 1]):
        return
    q = k - 1
    while q > 0 and (best_d[q - 1] > d or (best_d[q - 1] == d and best_j[q - 1] > j)):
        best_d[q] = best_d[q - 1]
        best_j[q] = best_j[q - 1]
        q -= 1
    best_d[q] = d
    best_j[q] = j


@inline
def _search_radius(world, sensor):
    """How far (m) an agent's scan must reach for sure: the contact distance, and the sensing
    radius when neighbours are observed."""
    contact = 2.0 * world.quad_radius
    if sensor.num_neighbors > 0 and sensor.sensing_radius > contact:
        return sensor.sensing_radius
    return contact


@inline
def _column_row(x, y, x0, y0, h, nx, ny):
    """The column and row of the cell that holds ``(x, y)``."""
    return min(int((x - x0) / h), nx - 1), min(int((y - y0) / h), ny - 1)


@inline
def _cell_of(x, y, x0, y0, h, nx, ny):
    ci, cj = _column_row(x, y, x0, y0, h, nx, ny)
    return cj * nx + ci


@inline
def _last_ring(ci, cj, nx, ny):
    """The Chebyshev distance from cell ``(ci, cj)`` to the grid's farthest cell."""
    return max(ci, nx - 1 - ci, cj, ny - 1 - cj)


@inline
def build_cells(env, first, state, sensed, world, sensor, nearest):
    """Sort env ``env``'s sensed agents (agents ``first`` on) into square cells of side ``h`` over
    their bounding box, ``x0, y0`` its corner, ``nx`` by ``ny`` cells (at most the cell list's
    capacity: ``h`` is the search radius plus twice CELL_MARGIN, doubled until they fit), into
    ``nearest.cell_start[env]``, ``nearest.cell_items`` and their positions ``nearest.cell_points``. Returns ``(x0, y0, h, nx, ny)``;
    ``nx = 0``: no cell list (none allocated, no agent sensed, or a position not finite), every
    pair is compared."""
    start = nearest.cell_start
    if start.shape[0] == 0:
        return 0.0, 0.0, 1.0, 0, 0
    x0, y0, x1, y1 = np.inf, np.inf, -np.inf, -np.inf
    count = 0
    for j in range(first, first + world.agents_per_env):
        if sensed[j]:
            x, y = state[j, X], state[j, Y]
            if not (np.isfinite(x) and np.isfinite(y)):
                return 0.0, 0.0, 1.0, 0, 0
            x0, y0, x1, y1 = min(x0, x), min(y0, y), max(x1, x), max(y1, y)
            count += 1
    if count == 0:
        return 0.0, 0.0, 1.0, 0, 0
    cap = start.shape[1] - 1
    h = _search_radius(world, sensor) + 2.0 * CELL_MARGIN
    while (np.floor((x1 - x0) / h) + 1.0) * (np.floor((y1 - y0) / h) + 1.0) > cap:
        h *= 2.0  # counted in floating point: far-flung agents would overflow an integer product
    nx = int((x1 - x0) / h) + 1
    ny = int((y1 - y0) / h) + 1
    row = start[env]
    items = nearest.cell_items
    for c in range(nx * ny + 1):
        row[c] = 0
    for j in range(first, first + world.agents_per_env):
        if sensed[j]:
            row[_cell_of(state[j, X], state[j, Y], x0, y0, h, nx, ny) + 1] += 1
    for c in range(nx * ny):
        row[c + 1] += row[c]
    points = nearest.cell_points
    for j in range(first, first + world.agents_per_env):  # in increasing index within a cell
        if sensed[j]:
            c = _cell_of(state[j, X], state[j, Y], x0, y0, h, nx, ny)
            q = first + row[c]
            items[q] = j
            points[q, 0], points[q, 1], points[q, 2] = state[j, X], state[j, Y], state[j, Z]
            row[c] += 1
    for c in range(nx * ny, 0, -1):  # the write positions back to the cells' starts
        row[c] = row[c - 1]
    row[0] = 0
    return x0, y0, h, nx, ny


# The relative margin by which a squared distance may exceed the square of a bound and its root
# still meet the bound: a correctly rounded root meets ``d <= r`` up to half an ulp of ``r`` past it.
SQUARE_MARGIN = 1e-12


@inline
def _reach2(world, sensor):
    """The squared distance beyond which a candidate is neither within contact nor within the
    sensing radius (with SQUARE_MARGIN to spare): its root need not be taken."""
    reach = max(2.0 * world.quad_radius, sensor.sensing_radius if sensor.num_neighbors > 0 else 0.0)
    return reach * reach * (1.0 + SQUARE_MARGIN)


@inline
def _consider(i, j, px, py, pz, xj, yj, zj, closest2, touch, contact, reach2, k_nb, radius, best_d, best_j):
    """Agent ``j`` at ``(xj, yj, zj)`` seen from agent ``i`` at ``(px, py, pz)``: the least
    squared distance and the count of touching agents of higher index updated (returned), and
    ``j`` kept among the k nearest within ``radius`` by (distance, index), so that every pair and
    the cell list, which visit the agents in different orders, keep the same ones in the same
    order. The root is taken only within ``reach2`` (:func:`_reach2`): the root of the least
    square is the least root (a correctly rounded root is monotone), so the nearest distance is
    the same to the bit."""
    dx = xj - px
    dy = yj - py
    dz = zj - pz
    d2 = dx * dx + dy * dy + dz * dz
    if d2 < closest2:
        closest2 = d2
    if d2 <= reach2:
        d = np.sqrt(d2)
        if j > i and d < contact:
            touch += 1
        if k_nb > 0 and d <= radius:
            keep_nearest_indexed(best_d, best_j, k_nb, d, j)
    return closest2, touch


@inline
def _scan_cell(
    i, px, py, pz, c, first, points, row, items, closest2, touch, contact, reach2, k_nb, radius, best_d, best_j
):
    """Agent ``i``'s scan of the agents of cell ``c``: returns the updated ``(closest2, touch)``."""
    for q in range(first + row[c], first + row[c + 1]):
        j = items[q]
        if j != i:
            closest2, touch = _consider(
                i, j, px, py, pz, points[q, 0], points[q, 1], points[q, 2], closest2, touch, contact, reach2, k_nb,
                radius, best_d, best_j,
            )  # fmt: skip
    return closest2, touch


@inline
def _pair(i, j, d2, contact, reach2, k_nb, radius, best_ds, best_js, closest2s, touching):
    """Agents ``i`` and ``j`` at squared distance ``d2``, for both: the least squared distance,
    the touching count of the lower index, each kept among the other's k nearest by :func:`_consider`'s
    rules and arithmetic (the same distance: the coordinate differences are negatives of each other)."""
    if d2 < closest2s[i]:
        closest2s[i] = d2
    if d2 < closest2s[j]:
        closest2s[j] = d2
    if d2 <= reach2:
        d = np.sqrt(d2)
        if d < contact:
            touching[min(i, j)] += 1
        if k_nb > 0 and d <= radius:
            keep_nearest_indexed(best_ds[i], best_js[i], k_nb, d, j)
            keep_nearest_indexed(best_ds[j], best_js[j], k_nb, d, i)


@inline
def _pair_span(i, px, py, pz, start, stop, items, points, contact, reach2, k_nb, radius, best_ds, best_js, closest2s, touching):  # fmt: skip
    """Agent ``i`` at ``(px, py, pz)`` paired with the cell list's items ``start`` to ``stop``."""
    for q in range(start, stop):
        dx = points[q, 0] - px
        dy = points[q, 1] - py
        dz = points[q, 2] - pz
        _pair(i, items[q], dx * dx + dy * dy + dz * dz, contact, reach2, k_nb, radius, best_ds, best_js, closest2s, touching)  # fmt: skip


@inline
def pair_scan(first, world, sensor, nearest, grid, best_ds, best_js, closest2s, touching):
    """Each pair of env's sensed agents (agents ``first`` on) in the same or adjacent cells of
    ``grid`` (:func:`build_cells`), once: into every agent's k nearest (``best_ds``, ``best_js``,
    the rows of ``nearest.neighbor_distance`` and ``neighbor_index``), least squared distance
    (``closest2s``) and count of touching agents of higher index (``touching``), the arrays of
    ``nearest`` passed as plain arrays (a threaded loop drops writes to a record's arrays).

    Half the distances of scanning each agent's 3 x 3 cells, the same ones: the cells are at
    least as wide as the search radius, so the k nearest and the contacts are all found, and the
    least distance is exact when it is within a cell's width (:func:`_neighbors` scans the rings
    of an agent for which it is not)."""
    row = nearest.cell_start[first // world.agents_per_env]
    items, points = nearest.cell_items, nearest.cell_points
    nx, ny = grid[3], grid[4]
    k_nb = sensor.num_neighbors
    radius = sensor.sensing_radius
    contact = 2.0 * world.quad_radius
    reach2 = _reach2(world, sensor)
    for q in range(first + row[0], first + row[nx * ny]):
        i = items[q]
        best_ds[i, :] = np.inf
        best_js[i, :] = -1
        closest2s[i] = np.inf
        touching[i] = 0
    for b in range(ny):
        for a in range(nx):
            c = b * nx + a
            for q in range(first + row[c], first + row[c + 1]):
                i = items[q]
                px, py, pz = points[q, 0], points[q, 1], points[q, 2]
                # The rest of its own cell, the next cell of its row, three cells of the next row.
                _pair_span(i, px, py, pz, q + 1, first + row[c + 1], items, points, contact, reach2, k_nb, radius, best_ds, best_js, closest2s, touching)  # fmt: skip
                if a + 1 < nx:
                    _pair_span(i, px, py, pz, first + row[c + 1], first + row[c + 2], items, points, contact, reach2, k_nb, radius, best_ds, best_js, closest2s, touching)  # fmt: skip
                if b + 1 < ny:
                    up = (b + 1) * nx
                    _pair_span(i, px, py, pz, first + row[up + max(a - 1, 0)], first + row[up + min(a + 1, nx - 1) + 1], items, points, contact, reach2, k_nb, radius, best_ds, best_js, closest2s, touching)  # fmt: skip


@inline
def cells_and_pairs(env, first, state, sensed, world, sensor, nearest, best_ds, best_js, closest2s, touching):
    """Environment ``env``'s cell list (:func:`build_cells`) and, where it has cells, its pairs
    (:func:`pair_scan`, into the plain arrays of ``nearest`` given). Returns ``(grid, paired)``."""
    grid = build_cells(env, first, state, sensed, world, sensor, nearest)
    paired = grid[3] > 0
    if paired:
        pair_scan(first, world, sensor, nearest, grid, best_ds, best_js, closest2s, touching)
    return grid, paired


@inline
def _clip(v, low, high, c):
    return min(max(v, low[c]), high[c])


@inline
def _own(o, i, env, state, formation, sensor):
    """Agent ``i``'s own entries of ``o`` (slot error to its slot, ``formation.offsets[i]``,
    velocities, attitude, rates, altitude); the rest of ``o`` zeroed. Returns the slot error (m)."""
    low, high = sensor.low, sensor.high
    px, py, pz = state[i, X], state[i, Y], state[i, Z]
    leader = formation.leader
    ex = leader[env, 0] + formation.offsets[i, 0] - px
    ey = leader[env, 1] + formation.offsets[i, 1] - py
    ez = sensor.altitude - pz
    own = (
        ex,
        ey,
        ez,
        state[i, VX],
        state[i, VY],
        state[i, VZ],
        leader[env, 2],
        leader[env, 3],
        0.0,
        state[i, PHI],
        state[i, THETA],
        state[i, PSI],
        state[i, PHI_DOT],
        state[i, THETA_DOT],
        state[i, PSI_DOT],
        pz,
    )
    for c in range(OWN_DIM):
        o[c] = _clip(own[c], low, high, c)
    for c in range(OWN_DIM, o.shape[0]):
        o[c] = 0.0
    return np.sqrt(ex * ex + ey * ey + ez * ez)


@inline
def _every_pair(i, px, py, pz, first, state, sensed, world, sensor, best_d, best_j):
    """Agent ``i`` against every other sensed agent of its environment (:func:`_neighbors`)."""
    contact = 2.0 * world.quad_radius
    reach2 = _reach2(world, sensor)
    closest2 = np.inf
    touch = 0
    for j in range(first, first + world.agents_per_env):
        if j != i and sensed[j]:
            closest2, touch = _consider(
                i, j, px, py, pz, state[j, X], state[j, Y], state[j, Z], closest2, touch, contact, reach2,
                sensor.num_neighbors, sensor.sensing_radius, best_d, best_j,
            )  # fmt: skip
    return closest2, touch


@inline
def _rings(i, px, py, pz, first, world, sensor, nearest, grid, best_d, best_j):
    """Agent ``i``'s scan of its environment's cell list ``grid`` (:func:`_neighbors`), its k
    nearest into ``best_d`` and ``best_j``. Returns ``(least squared distance, touching count)``."""
    x0, y0, h, nx, ny = grid
    contact = 2.0 * world.quad_radius
    reach2 = _reach2(world, sensor)
    k_nb = sensor.num_neighbors
    closest2 = np.inf
    touch = 0
    # Rings of cells at Chebyshev distance r from the agent's own: an agent in a cell not
    # yet visited after ring r is at least r h - CELL_MARGIN away (in x or in y).
    row = nearest.cell_start[first // world.agents_per_env]
    items, points = nearest.cell_items, nearest.cell_points
    radius = sensor.sensing_radius
    need = _search_radius(world, sensor)
    ci, cj = _column_row(px, py, x0, y0, h, nx, ny)
    last = _last_ring(ci, cj, nx, ny)
    r = 0
    while True:
        for b in range(max(cj - r, 0), min(cj + r, ny - 1) + 1):
            if b == cj - r or b == cj + r:  # a full row of the ring
                for a in range(max(ci - r, 0), min(ci + r, nx - 1) + 1):
                    closest2, touch = _scan_cell(
                        i, px, py, pz, b * nx + a, first, points, row, items, closest2, touch, contact, reach2, k_nb,
                        radius, best_d, best_j,
                    )  # fmt: skip
            else:  # its two ends
                if ci - r >= 0:
                    closest2, touch = _scan_cell(
                        i, px, py, pz, b * nx + ci - r, first, points, row, items, closest2, touch, contact, reach2, k_nb,
                        radius, best_d, best_j,
                    )  # fmt: skip
                if ci + r <= nx - 1:
                    closest2, touch = _scan_cell(
                        i, px, py, pz, b * nx + ci + r, first, points, row, items, closest2, touch, contact, reach2, k_nb,
                        radius, best_d, best_j,
                    )  # fmt: skip
        bound = r * h - CELL_MARGIN
        if r >= last or (bound > need and np.sqrt(closest2) <= bound):
            break
        r += 1
    return closest2, touch


@inline
def _neighbors(o, i, first, state, sensed, world, sensor, nearest, grid, paired):
    """The k nearest sensed agents of agent ``i``'s environment (agents ``first`` on) within the
    sensing radius, nearest first (ties: lower index first), into ``o``. Returns ``(distance to
    the nearest sensed quadrotor's centre, how many of higher index lie within contact)``.
    ``grid``: the environment's cell list from :func:`build_cells` (``nx = 0``: every pair);
    ``paired``: :func:`pair_scan` has run over it, and its results stand where they are exact."""
    low, high = sensor.low, sensor.high
    k_nb = sensor.num_neighbors
    px, py, pz = state[i, X], state[i, Y], state[i, Z]
    best_d = nearest.neighbor_distance[i]
    best_j = nearest.neighbor_index[i]
    x0, y0, h, nx, ny = grid
    if paired:
        # Exact when every cell is adjacent to the agent's, or the nearest is within a cell's
        # width (the rings would stop after the adjacent cells).
        ci, cj = _column_row(px, py, x0, y0, h, nx, ny)
        paired = _last_ring(ci, cj, nx, ny) <= 1 or np.sqrt(nearest.pair_closest2[i]) <= h - CELL_MARGIN
    if paired:
        closest2, touch = nearest.pair_closest2[i], nearest.pair_touching[i]
    else:
        best_d[:] = np.inf
        best_j[:] = -1
        if nx == 0:
            closest2, touch = _every_pair(i, px, py, pz, first, state, sensed, world, sensor, best_d, best_j)
        else:
            closest2, touch = _rings(i, px, py, pz, first, world, sensor, nearest, grid, best_d, best_j)
    for q in range(k_nb):
        j = best_j[q]
        if j < 0:
            break
        c0 = OWN_DIM + NEIGHBOR_DIM * q
        for c in range(3):
            p, v = c0 + NEIGHBOR_POSITION + c, c0 + NEIGHBOR_VELOCITY + c
            o[p] = _clip(state[j, X + c] - state[i, X + c], low, high, p)
            o[v] = _clip(state[j, VX + c] - state[i, VX + c], low, high, v)
        o[c0 + NEIGHBOR_PRESENT] = 1.0
    return np.sqrt(closest2), touch


@inline
def _obstacles(o, i, env, state, world, sensor, nearest):
    """The k obstacles of env ``env`` whose surface is nearest agent ``i`` within the sensing
    radius, nearest surface first, into ``o``."""
    low, high = sensor.low, sensor.high
    k_ob = sensor.num_obstacles
    px, py = state[i, X], state[i, Y]
    obstacles, mask = world.obstacles, world.obstacle_mask
    best_s = nearest.obstacle_distance[i]
    best_o = nearest.obstacle_index[i]
    best_s[:] = np.inf
    best_o[:] = -1
    for j in range(obstacles.shape[1]):
        if not mask[env, j]:
            continue
        dx = obstacles[env, j, 0] - px
        dy = obstacles[env, j, 1] - py
        s = np.sqrt(dx * dx + dy * dy) - obstacles[env, j, 2]
        if s <= sensor.sensing_radius:
            keep_nearest(best_s, best_o, k_ob, s, j)
    base_ob = OWN_DIM + NEIGHBOR_DIM * sensor.num_neighbors
    for q in range(k_ob):
        j = best_o[q]
        if j < 0:
            break
        c0 = base_ob + OBSTACLE_DIM * q
        x, r = c0 + OBSTACLE_CENTRE, c0 + OBSTACLE_RADIUS
        o[x] = _clip(obstacles[env, j, 0] - px, low, high, x)
        o[x + 1] = _clip(obstacles[env, j, 1] - py, low, high, x + 1)
        o[r] = _clip(obstacles[env, j, 2], low, high, r)
        o[c0 + OBSTACLE_PRESENT] = 1.0


@inline
def observe_agent(o, i, env, slot, state, sensed, formation, world, sensor, nearest, grid, paired):
    """Write agent ``i``'s observation (the ``slot``-th agent of env ``env``) into ``o`` (D,);
    ``grid`` the environment's cell list (:func:`build_cells`), ``paired`` whether
    :func:`pair_scan` has run over it.

    Returns ``(slot error (m), distance to the nearest sensed quadrotor's centre (m), how many
    sensed quadrotors of higher index lie within contact distance)``: the neighbour scan is
    shared with the contact tests.
    """
    err = _own(o, i, env, state, formation, sensor)
    closest, touch = _neighbors(o, i, i - slot, state, sensed, world, sensor, nearest, grid, paired)
    if sensor.num_obstacles > 0:
        _obstacles(o, i, env, state, world, sensor, nearest)
    return err, closest, touch


def _sense(state, sensed, formation, world, sensor, nearest, obs, slot_error):
    """Observations ``obs`` (n, D) and slot errors ``slot_error`` (n,) of the agents ``sensed``
    (n,); the others get zeros and an infinite error, and nobody sees them."""
    n_env = state.shape[0] // world.agents_per_env
    best_ds, best_js = nearest.neighbor_distance, nearest.neighbor_index  # plain arrays for pair_scan
    closest2s, touching = nearest.pair_closest2, nearest.pair_touching
    for env in prange(n_env):
        first = env * world.agents_per_env
        grid, paired = cells_and_pairs(
            env, first, state, sensed, world, sensor, nearest, best_ds, best_js, closest2s, touching
        )
        for i in range(first, first + world.agents_per_env):
            if sensed[i]:
                slot_error[i] = observe_agent(
                    obs[i], i, env, i - first, state, sensed, formation, world, sensor, nearest, grid, paired
                )[0]
            else:
                obs[i, :] = 0.0
                slot_error[i] = np.inf


_sense_serial, _sense_threaded = serial_and_threaded(_sense)
_sense_serial_entry, _sense_threaded_entry = flat_entries(
    _sense_serial,
    _sense_threaded,
    "state",
    "sensed",
    Formation,
    World,
    Sensor,
    Nearest,
    "obs",
    "slot_error",
    namespace=globals(),
)


def sense(state, sensed, formation, world, sensor, nearest):
    """:func:`_sense` into new arrays: returns ``(obs (n, D) float32, slot_error (n,))``."""
    n = state.shape[0]
    obs = np.empty((n, sensor.low.shape[0]), dtype=np.float32)
    slot_error = np.empty(n)
    pick(_sense_serial_entry, _sense_threaded_entry, n)(
        state, sensed, *formation, *world, *sensor, *nearest, obs, slot_error
    )
    return obs, slot_error
