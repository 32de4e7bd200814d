"""Mirror-ghost contacts keyed per ghost (issue 12, docs/contact.md secs. 8, 15).

A grain close to a wall can see, across the same wall, its own mirror ghost and a
neighbour's (s_i + s_j < H for the two grains' distances s to the wall, at a small
lateral distance). The contact table keys a grain's own ghost by its wall and another
grain's ghost by (wall, that grain's id), so the two contacts keep one spring and
one rolling torque each. The configuration here: two grains next to a horizontal
mirror wall (a floor, no bottom row, gravity off), A at s = 0.1 d and B at s = 0.3 d,
0.8 d apart along the wall, so that each sees both ghosts within H = d (A-B 0.82 d,
A-ghost(B) and B-ghost(A) 0.89 d, the own ghosts 0.2 d and 0.6 d).
"""

from __future__ import annotations

import numpy as np

from sph_service.engine import stepper as st
from sph_service.engine.effects import contact_history as h
from sph_service.engine.simulation import Meta, Simulation
from sph_service.testing.contact_pass_reference import engine_contact_reference, table_of
from sph_service.testing.reference import forces_reference

from .test_contact_engine import full_sim

#: the floor's row in walls[] (the only wall)
FLOOR = 0
ID_A, ID_B = 0, 1


def two_grains_at_a_floor():
    """Grains A (id 0) and B (id 1) next to a mirror floor, with velocities and spins,
    gravity and relaxation off (the FULL contact effects, analytic derivative)."""
    ref = full_sim("analytic", mu=0.5, mu_w=0.4, mu_r=0.1, e=0.7)
    d = ref.params[st.P_D]
    params = ref.params.copy()
    params[st.P_GATE_INDEX] = -1
    params[st.P_RELAX_UNTIL] = -1.0
    walls = np.array([[1.0, 0.0, 0.0, -1e300, 1.0]])  # the vertical axis, at 0, at rest
    meta = Meta(name="two_grains", dim=2, grain_diameter=d, gravity=np.zeros(2), wall_names=("floor",),
                gate_index=-1, pipeline=ref.meta.pipeline)  # fmt: skip
    x = np.array([[0.0, 0.1 * d], [0.8 * d, 0.3 * d]])
    v = np.array([[0.05, -0.1], [-0.02, 0.08]])
    sim = Simulation(ref.spec, params, meta, x, v, walls, np.zeros((0, 2)), np.zeros(1), np.ones(1, dtype=np.int64),
                     np.array([-5.0, 0.0]), np.array([5.0, 0.5]), np.float64)  # fmt: skip
    sim.omega[:, 0] = (20.0, -15.0)
    return sim


def slot(sim, gid, key):
    i = int(np.nonzero(sim.ids == gid)[0][0])
    s = h.find(sim.c_keys, sim.c_count, i, key)
    assert s >= 0, (gid, key)
    return i, s


#: (grain id, key) -> stored (xi [m], M_z [N m]) of the six contacts, put in after the first
#: pass: of the order of a step's increment v_t dt and k_r omega dt (the grains' pressure
#: kick gives them ~1 m/s in the step), below the Coulomb and rolling caps (sticking, tested)
STORED = {
    (ID_A, h.wall_key(FLOOR)): ((2e-4, 0.0), 0.03),
    (ID_A, h.ghost_key(FLOOR, ID_B)): ((-1e-5, 0.0), -0.02),
    (ID_A, ID_B): ((-0.6e-5, 0.8e-5), 0.01),
    (ID_B, h.wall_key(FLOOR)): ((-1.5e-4, 0.0), 0.015),
    (ID_B, h.ghost_key(FLOOR, ID_A)): ((0.5e-5, 0.0), -0.01),
    (ID_B, ID_A): ((0.6e-5, -0.8e-5), -0.01),
}


def prepared(scaled=None, scale=1.0):
    """The two grains after a first force pass (their six contacts in the table, zero
    springs) with the stored springs of STORED put in; the contact ``scaled`` (a key
    of STORED) with its spring and rolling torque times ``scale``."""
    sim = two_grains_at_a_floor()
    sim.initialise()
    got = {(int(sim.ids[i]), int(sim.c_keys[i, s])) for i in range(sim.n) for s in range(int(sim.c_count[i]))}
    assert got == set(STORED)  # each grain: the other, its own ghost and the other's ghost
    for (gid, key), (xi, mr) in STORED.items():
        i, s = slot(sim, gid, key)
        f = scale if (gid, key) == scaled else 1.0
        sim.c_spring[i, s, :2] = np.array(xi) * f
        sim.c_roll[i, s, 2] = mr * f
    return sim


def test_own_and_neighbour_ghost_of_one_wall_keep_separate_springs_and_match_the_reference():
    """One step with stored springs on all five contacts: the compiled pass (the step's
    force pass, dt > 0, so springs are incremented by v_t dt) equals the plain reference
    (O(N^2), a dict table keyed the same way) at the pass's state -- the half-kicked
    velocities and spins -- for the accelerations, angular accelerations and every
    stored spring and rolling torque, to round-off (rtol 1e-9, as
    test_contact_engine.test_contact_pass_matches_reference). The dashpot's end-of-step
    rate reads the accelerations of the step's other forces (a_sph and the springs')."""
    sim = prepared()
    before = table_of(sim)
    v0, w0, a0, al0 = sim.v.copy(), sim.omega.copy(), sim.a.copy(), sim.alpha.copy()
    sim.advance_to(1.0, max_steps=1)
    dt = sim.time
    assert dt > 0.0
    v_end, w_end = sim.v.copy(), sim.omega.copy()
    sim.v[:] = v0 + 0.5 * dt * a0  # the pass's velocities: after the first half kick
    sim.omega[:] = w0 + 0.5 * dt * al0
    rho, p, a_sph = forces_reference(sim)
    a_c, alpha, after, _ = engine_contact_reference(sim, before, dt, a_sph)
    sim.v[:], sim.omega[:] = v_end, w_end
    np.testing.assert_allclose(sim.rho, rho, rtol=1e-12)
    scale = np.abs(a_sph).max()
    np.testing.assert_allclose(sim.a, a_sph + a_c, rtol=1e-9, atol=1e-9 * scale)
    np.testing.assert_allclose(sim.alpha, alpha, rtol=1e-9, atol=1e-9 * np.abs(alpha).max())
    got = table_of(sim)
    assert set(got) == {ID_A, ID_B}
    for gid, row in after.items():
        assert set(got[gid]) == set(row) == {k for g, k in STORED if g == gid}
        for key, (xi, mr) in row.items():
            np.testing.assert_allclose(got[gid][key][0], xi, rtol=1e-9, atol=1e-18)
            np.testing.assert_allclose(got[gid][key][1], mr, rtol=1e-9, atol=1e-18)
    # the springs moved in the step (not only rotated), and the two ghosts' differ
    for gid in (ID_A, ID_B):
        own, other = h.wall_key(FLOOR), h.ghost_key(FLOOR, ID_B if gid == ID_A else ID_A)
        assert not np.allclose(got[gid][own][0], before[gid][own][0], rtol=1e-3, atol=0)
        assert not np.allclose(got[gid][own][0], got[gid][other][0], rtol=1e-3, atol=0)


def test_the_two_ghost_springs_evolve_independently():
    """Each ghost contact's spring and rolling torque after the step are what its own
    law makes of its own stored state. Halving the stored spring and torque of one of
    A's two ghost contacts (its own ghost's, then B's ghost's) leaves the other's new
    values bit for bit as they were (the step's kick uses the forces of the pass
    before, with zero springs, so the step's pass sees the same positions and
    velocities), and changes its own new values by exactly half its stored ones
    (a sticking spring, xi' = xi rotated + v_t dt, and a rolling torque below its cap,
    M' = M - k_r omega_r dt, are linear in the stored state; rtol 1e-9: round-off of
    values ~ 1e-4 m against increments of the same order)."""
    own, cross = (ID_A, h.wall_key(FLOOR)), (ID_A, h.ghost_key(FLOOR, ID_B))

    def stepped(scaled=None):
        sim = prepared(scaled, 0.5)
        sim.advance_to(1.0, max_steps=1)
        return table_of(sim)[ID_A]

    base = stepped()
    for changed, other in ((own, cross), (cross, own)):
        row = stepped(changed)
        for k in (0, 1):  # spring xi, rolling torque M
            np.testing.assert_array_equal(row[other[1]][k], base[other[1]][k])
            stored = np.zeros(3)
            stored[:2] = STORED[changed][0]
            if k == 1:
                stored = np.array([0.0, 0.0, STORED[changed][1]])
            delta = base[changed[1]][k] - row[changed[1]][k]
            np.testing.assert_allclose(np.linalg.norm(delta), 0.5 * np.linalg.norm(stored), rtol=1e-9)
