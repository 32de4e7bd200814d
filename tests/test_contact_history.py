"""The per-contact history table (sph_service/contact/history.py) against a plain
dict-of-dicts reference keyed by grain ids, through contacts appearing and
disappearing, random permutations of the grains and an overflow with regrowth."""

import numpy as np
import pytest

from sph_service.engine.effects import contact_history as h


def _random_contacts(rng, ids, n_pairs):
    """A symmetric contact set: n_pairs random grain pairs plus some wall contacts."""
    pairs = set()
    while len(pairs) < n_pairs:
        a, b = rng.choice(ids, 2, replace=False)
        pairs.add((int(min(a, b)), int(max(a, b))))
    per = {int(g): set() for g in ids}
    for a, b in pairs:
        per[a].add(b)
        per[b].add(a)
    for g in rng.choice(ids, 3, replace=False):
        per[int(g)].add(h.wall_key(int(rng.integers(0, 3))))
    return per


def _step(table, ids, per, step, ref):
    """Every grain touches its contacts, adds a value depending on (owner, key, step)
    to the springs, prunes; the reference does the same on dicts."""
    keys, count, spring, roll, stamp = table.arrays()
    for i in range(len(ids)):
        gid = int(ids[i])
        seen = 0
        for key in sorted(per[gid]):
            seen += 1
            s = h.touch(keys, count, spring, roll, stamp, table.need, i, key, step)
            inc = np.array([gid + 1e-3 * key, step, -gid], float)
            if s >= 0:
                spring[i, s] += inc
                roll[i, s, 2] += 0.5 * step
        h.prune(keys, count, spring, roll, stamp, table.need, i, step, seen)
    for gid in ref.keys() | per.keys():
        old = ref.get(gid, {})
        new = {}
        for key in per.get(gid, ()):
            sp, ro = old.get(key, (np.zeros(3), np.zeros(3)))
            new[key] = (sp + np.array([gid + 1e-3 * key, step, -gid], float), ro + np.array([0, 0, 0.5 * step]))
        ref[gid] = new


def _assert_equal(table, ids, ref):
    for i, gid in enumerate(ids):
        c = int(table.count[i])
        got = {int(table.keys[i, s]): (table.spring[i, s], table.roll[i, s]) for s in range(c)}
        want = ref.get(int(gid), {})
        assert set(got) == set(want), (gid, got.keys(), want.keys())
        for key in want:
            np.testing.assert_array_equal(got[key][0], want[key][0])
            np.testing.assert_array_equal(got[key][1], want[key][1])


def test_table_matches_reference_through_rebuilds_and_permutations():
    rng = np.random.default_rng(3)
    n = 40
    ids = np.arange(100, 100 + n)  # ids are not array indices
    table = h.ContactTable.empty(n, n + 3)  # room for any contact set (overflow: next test)
    ref = {}
    per = _random_contacts(rng, ids, 60)
    for step in range(30):
        if step % 5 == 0:  # pairs appear and disappear: keep half, draw new ones
            fresh = _random_contacts(rng, ids, 30)
            per = {g: {k for k in per[g] if rng.random() < 0.5 or k < 0} | fresh[g] for g in per}
            for g in list(per):  # keep the set symmetric
                for k in per[g]:
                    if k >= 0:
                        per[k].add(g)
        if step % 7 == 3:  # the grains are permuted into "cell order"
            order = rng.permutation(n)
            ids = ids[order]
            table = table.permuted(order)
        _step(table, ids, per, step, ref)
        assert not table.overflowed
        _assert_equal(table, ids, ref)


def test_overflow_is_reported_and_growth_keeps_the_history():
    rng = np.random.default_rng(4)
    n = 10
    ids = np.arange(n)
    table = h.ContactTable.empty(n, 2)
    per = {g: set() for g in range(n)}
    for g in range(1, 6):  # grain 0 touches 5 grains: overflows capacity 2
        per[0].add(g)
        per[g].add(0)
    ref = {}
    _step(table, ids, per, 0, ref)
    assert table.overflowed and int(table.need[0]) == 5  # exact: prune is told how many it saw
    assert table.count[0] == 2  # the two it holds survive
    kept = {int(k): table.spring[0, s].copy() for s, k in enumerate(table.keys[0, :2])}
    table = table.grown()
    assert table.capacity >= 5 and not table.overflowed
    for key, sp in kept.items():
        s = h.find(table.keys, table.count, 0, key)
        np.testing.assert_array_equal(table.spring[0, s], sp)
    # after growing, the next step holds every contact
    table.need[0] = 0
    keys, count, spring, roll, stamp = table.arrays()
    for key in per[0]:
        assert h.touch(keys, count, spring, roll, stamp, table.need, 0, key, 1) >= 0
    assert table.count[0] == 5 and not table.overflowed


def test_keys_and_energy():
    assert h.wall_key(0) == -1 and h.bottom_key(0) == -1 - h.MAX_WALLS
    with pytest.raises(ValueError, match="wall index"):
        h.wall_key(h.MAX_WALLS)
    t = h.ContactTable.empty(2, 3)
    keys, count, spring, roll, stamp = t.arrays()
    s = h.touch(keys, count, spring, roll, stamp, t.need, 0, 1, 0)
    spring[0, s] = (1e-3, 0, 0)
    s = h.touch(keys, count, spring, roll, stamp, t.need, 1, 0, 0)
    spring[1, s] = (-1e-3, 0, 0)
    # one pair stored twice: k_t |xi|^2 / 2 once
    assert t.spring_energy(2e4, 0.0) == pytest.approx(0.5 * 2e4 * 1e-6)  # round-off: measured 0


def test_boundary_key_ranges_are_disjoint_and_the_mirror_key_names_the_ghosts_grain():
    """Own-ghost, bottom and other-grain-ghost keys lie in disjoint negative ranges
    (no grain id, wall and bottom index combination maps two contacts to one key), the
    compiled mirror_key gives a grain's own ghost its wall's key and another grain's
    ghost the (wall, id) key, and bad indices are refused naming the field."""
    walls = range(h.MAX_WALLS)
    own = {h.wall_key(w) for w in walls}
    bottom = {h.bottom_key(b) for b in (0, 1, 7, 10**6)} | {h.bottom_key(-h.GHOST_KEY0 - 2 - h.MAX_WALLS)}
    ghost = {h.ghost_key(w, g) for w in walls for g in (0, 1, 5, 10**9)}
    assert len(own) == h.MAX_WALLS and len(ghost) == 4 * h.MAX_WALLS
    assert max(own | bottom | ghost) < 0 and not (own & bottom) and not (own & ghost) and not (bottom & ghost)
    assert all(h.is_bottom_key(k) for k in bottom) and not any(h.is_bottom_key(k) for k in own | ghost)
    assert not h.is_bottom_key(np.array([3, 0])).any()
    ids = np.array([40, 12, 7], np.int64)
    assert h.mirror_key(2, 1, 1, ids) == h.wall_key(2)  # grain 1's own ghost in wall 2
    assert h.mirror_key(2, 0, 1, ids) == h.ghost_key(2, 40)  # grain 0's ghost, seen by grain 1
    assert h.mirror_key(2, 2, 1, ids) != h.mirror_key(2, 0, 1, ids)
    with pytest.raises(ValueError, match="grain id"):
        h.ghost_key(0, -1)
    with pytest.raises(ValueError, match="bottom particle index"):
        h.bottom_key(-h.GHOST_KEY0)
