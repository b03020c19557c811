"""Slot assignment: optimal (brute force over permutations), translation-invariant, and paths
that keep apart where the fixed ones cross (formation.assign_slots, docs/swarms.md)."""

import itertools

import numpy as np
import pytest

from formation_env import formation as F


def _cost(s, g, perm):
    return float(((s - g[perm]) ** 2).sum())


@pytest.mark.parametrize("n", [1, 2, 3, 4, 5, 6, 7])
def test_assignment_is_optimal_by_brute_force(n):
    rng = np.random.default_rng(n)
    for _ in range(10):
        s, g = rng.uniform(-5, 5, (n, 2)), rng.uniform(-5, 5, (n, 2))
        perm = F.assign_slots(s, g)
        assert sorted(perm.tolist()) == list(range(n))  # a matching: each slot once
        best = min(_cost(s, g, np.array(p)) for p in itertools.permutations(range(n)))
        assert _cost(s, g, perm) == pytest.approx(best, rel=1e-12, abs=1e-12)


@pytest.mark.parametrize("n,lost", [(3, 1), (5, 2), (6, 1), (6, 5)])
def test_live_quadrotors_take_the_best_slots_by_brute_force(n, lost):
    # Quadrotors lost in flight: the live ones are matched to any slots (every injective map
    # tried), the lost ones get the slots left over in increasing order.
    rng = np.random.default_rng(10 * n + lost)
    for _ in range(10):
        s, g = rng.uniform(-5, 5, (n, 2)), rng.uniform(-5, 5, (n, 2))
        live = np.ones(n, dtype=bool)
        live[rng.choice(n, lost, replace=False)] = False
        perm = F.assign_slots(s, g, live)
        assert sorted(perm.tolist()) == list(range(n))
        who = np.flatnonzero(live)
        best = min(_cost(s[who], g, np.array(p)) for p in itertools.permutations(range(n), len(who)))
        assert _cost(s[who], g, perm[who]) == pytest.approx(best, rel=1e-12, abs=1e-12)
        left = sorted(set(range(n)) - set(perm[who].tolist()))
        assert perm[~live].tolist() == left
    s = rng.uniform(-5, 5, (n, 2))
    np.testing.assert_array_equal(F.assign_slots(s, g, np.ones(n, bool)), F.assign_slots(s, g))


def test_assignment_does_not_change_when_the_slots_move_together():
    rng = np.random.default_rng(3)
    s, g = rng.uniform(-5, 5, (40, 2)), rng.uniform(-5, 5, (40, 2))
    perm = F.assign_slots(s, g)
    for d in ([12.0, 0.0], [-3.0, 7.5]):
        np.testing.assert_array_equal(F.assign_slots(s, g + np.array(d)), perm)


def _segments_cross(p1, p2, q1, q2):
    """Whether segments p1-p2 and q1-q2 intersect properly (orientation test, Cormen et al.
    "Introduction to Algorithms", section 33.1)."""

    def orient(a, b, c):
        return np.sign((b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]))

    return orient(p1, p2, q1) * orient(p1, p2, q2) < 0 and orient(q1, q2, p1) * orient(q1, q2, p2) < 0


def reversed_line(n=8, spacing=1.5, gap=4.0):
    """Slots abreast, starts abreast ``gap`` m behind them in the reverse order across the path."""
    g = F.formation_offsets("line", n, spacing)
    s = g[::-1] + np.array([-gap, 0.0])
    s[:, 1] += 0.05 * np.arange(n)  # no exact symmetry: the fixed paths cross at distinct points
    return s, g


def test_assigned_paths_do_not_cross_where_the_fixed_ones_do():
    s, g = reversed_line()
    n = len(s)
    fixed, assigned = np.arange(n), F.assign_slots(s, g)
    pairs = list(itertools.combinations(range(n), 2))
    assert sum(_segments_cross(s[i], g[fixed[i]], s[j], g[fixed[j]]) for i, j in pairs) == n * (n - 1) // 2
    assert not any(_segments_cross(s[i], g[assigned[i]], s[j], g[assigned[j]]) for i, j in pairs)
    # Flown together, x(a) = (1 - a) s + a g: the assigned pairs keep at least min(start gap,
    # slot gap) / sqrt(2) (the bound in assign_slots' docstring); the fixed ones meet.
    a = np.linspace(0.0, 1.0, 1001)[:, None, None]
    for perm, keeps in ((assigned, True), (fixed, False)):
        x = (1 - a) * s[None] + a * g[perm][None]
        for i, j in pairs:
            d = np.linalg.norm(x[:, i] - x[:, j], axis=-1).min()
            bound = min(np.linalg.norm(s[i] - s[j]), np.linalg.norm(g[perm[i]] - g[perm[j]])) / np.sqrt(2)
            if keeps:
                assert d >= bound - 1e-9
        if not keeps:
            assert d < 0.1  # the last pair (the two outermost) meets mid-way


def test_separation_bound_on_random_layouts():
    rng = np.random.default_rng(11)
    a = np.linspace(0.0, 1.0, 401)[:, None, None]
    for _ in range(5):
        s, g = rng.uniform(-10, 10, (30, 2)), rng.uniform(-10, 10, (30, 2)) + [15.0, 0.0]
        perm = F.assign_slots(s, g)
        x = (1 - a) * s[None] + a * g[perm][None]
        d = np.linalg.norm(x[:, :, None] - x[:, None, :], axis=-1).min(axis=0)
        bound = np.minimum(
            np.linalg.norm(s[:, None] - s[None], axis=-1), np.linalg.norm(g[perm][:, None] - g[perm][None], axis=-1)
        ) / np.sqrt(2)
        assert np.all(d + 1e-9 >= bound)
