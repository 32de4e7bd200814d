"""The plain contact pass (sph_service/contact/pass_reference.py) on a small free 2D
cluster: momentum and angular momentum conserved, the history table's two copies of
every pair exact opposites, tangential and rolling work never positive beyond what
the springs store."""

import math

import numpy as np

from sph_service.engine.effects import contact_history as h
from sph_service.testing.contact_pass_reference import advance
from sph_service.engine.effects.dashpot_calibration import equivalent_normal_stiffness, zeta_from_restitution

D = 0.016
M = 2600.0 * D * D
I = M * D * D / 8


def _cluster(seed):
    rng = np.random.default_rng(seed)
    pts = [(i + 0.5 * (j % 2), j * math.sqrt(3) / 2) for j in range(3) for i in range(3)]
    x = np.zeros((9, 3))
    x[:, :2] = np.array(pts) * D * 0.97  # 3 % overlap: every neighbour pair in contact
    u = np.zeros((9, 3))
    u[:, :2] = rng.normal(size=(9, 2)) * 0.05
    w = np.zeros((9, 3))
    w[:, 2] = rng.normal(size=9) * 20.0
    ids = rng.permutation(9) + 1000
    return x, u, w, ids


def _params():
    k_eq = equivalent_normal_stiffness(M, D, 20.0, 2)
    k_t = k_eq / 3
    k_r = 2.25 * 0.1**2 * (D / 4) ** 2 * k_eq
    return {
        "m": M, "I": I, "H": D, "d": D, "k_t": k_t, "gamma_t": 0.3 * 2 * math.sqrt(k_t * M / 3),
        "mu_f": 0.3, "k_r": k_r, "mu_r": 0.1, "c_r": 0.3 * 2 * math.sqrt(0.1875 * M * D * D * k_r),
        "p": 1.0, "zeta": zeta_from_restitution(0.7, 1.0),
    }  # fmt: skip


def test_free_cluster_invariants():
    """200 steps of a 9-grain cluster bonded by a linear pair force F_n = k_eq (0.97 d - r)
    (rest length 0.97 d inside the support, so the contacts stay; the caps use |F_n|):
    total momentum and angular momentum sum x x (m u) + I w constant to 1e-12 of their
    scale (every pair's forces and torques cancel exactly), the stored copies
    (i, j) and (j, i) exact opposites, and per step the tangential + rolling work is
    <= the decrease of the spring energy (round-off 1e-12)."""
    prm = _params()
    k_eq = equivalent_normal_stiffness(M, D, 20.0, 2)
    x, u, w, ids = _cluster(5)
    table = h.ContactTable.empty(9, 8)
    dt = 0.2 * D / 20.0

    def momenta():
        p = M * u.sum(axis=0)
        L = (M * np.cross(x, u)).sum(axis=0) + I * w.sum(axis=0)
        return p, L

    p0, L0 = momenta()
    e_prev = 0.0
    pair_counts, energies = [], []
    for block in range(40):
        works = advance(x, u, w, ids, table, lambda r: k_eq * (0.97 * D - r), prm, dt, 5, step0=5 * block)
        e_now = table.spring_energy(prm["k_t"], prm["k_r"])
        pair_counts.append(_check_copies(table, ids))
        energies.append(e_now)
        assert sum(wt + wr for wt, wr in works) + (e_now - e_prev) <= 1e-9 * max(e_now, e_prev, 1e-30) + 1e-18
        e_prev = e_now
    p1, L1 = momenta()
    scale_p = M * np.abs(u).sum()
    scale_L = (M * np.abs(np.cross(x, u))).sum() + I * np.abs(w).sum()
    # round-off: measured 1.4e-16 and 3.2e-16 of the scales (2026-12-18) over 200 steps
    assert np.abs(p1 - p0).max() < 1e-12 * scale_p
    assert np.abs(L1 - L0).max() < 1e-12 * scale_L
    assert min(pair_counts) == 2 * 16  # all 16 lattice contacts, stored twice, throughout
    assert max(energies) > 0.0  # and their springs were loaded


def _check_copies(table, ids):
    """Every stored (i, j) has its (j, i) twin, exactly opposite; returns the count."""
    index = {int(g): i for i, g in enumerate(ids)}
    pairs = 0
    for i in range(len(ids)):
        for s in range(int(table.count[i])):
            j = index[int(table.keys[i, s])]
            s2 = h.find(table.keys, table.count, j, int(ids[i]))
            assert s2 >= 0
            np.testing.assert_array_equal(table.spring[j, s2], -table.spring[i, s])
            np.testing.assert_array_equal(table.roll[j, s2], -table.roll[i, s])
            pairs += 1
    return pairs
