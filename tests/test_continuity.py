"""Density by continuity with exact pair increments (docs/model.md finding 5).

The compiled passes against the pair-by-pair reference (union of old and new
neighbours, ghosts matched by source and wall), the kernel W_c they integrate, and
the energy behaviour that is the reason for the option.
"""

import numpy as np
import pytest

from sph_service.engine import kernels as K
from sph_service.engine import stepper as st
from sph_service.engine.continuity import kernel_wc
from sph_service.testing.reference import (
    continuity_density_reference,
    continuity_kernel_reference,
    forces_reference,
    kdk_step_reference,
)

from ._scenes import cluster, sim_of

CASES = [(kind, deriv) for kind in K.KERNELS for deriv in ("analytic", "composite") if kind == "composite" or deriv == "analytic"]


@pytest.mark.parametrize("kind,deriv", CASES)
@pytest.mark.parametrize("dim", [1, 2, 3])
@pytest.mark.parametrize("k", [1.0, 1.3])
def test_wc_is_the_kernel_of_the_chosen_derivative(kind, deriv, dim, k):
    """W_c(q) = -int_q^R dW/dq' dq' (closed form against Gauss-Legendre quadrature of
    kernel_df, 1e-12), and W_c = W where dW/dr is W's own derivative (round-off: measured
    1.3e-15 and 0, 2026-12-18; room for the quadrature's own round-off on another platform)."""
    kk, dv = K.KERNELS[kind], K.DERIVATIVES[deriv]
    R = K.SUPPORT[kk]
    for q in np.linspace(0.0, 1.1 * R, 23):
        got = kernel_wc.py_func(kk, dv, dim, q, 1.0 / k)
        ref = continuity_kernel_reference(kk, dv, dim, q, 1.0 / k)
        assert got == pytest.approx(ref, rel=1e-12, abs=1e-12)
        if deriv == "analytic" and kind != "muller":
            assert got == pytest.approx(K.kernel_f.py_func(kk, dim, q), rel=1e-12, abs=1e-12)


def test_composite_wc_closed_form_at_h_equal_d():
    """h = d, 2D: W_c = (3 B_2 / (4 h^2)) (1 - q)(2 - q); at 3 % overlap (q = 0.97) it is
    about 3.6 W (docs/model.md 5; 3.63 to 3 digits, a closed form)."""
    b = K.COMPOSITE_B[1]
    q = np.linspace(0.0, 1.0, 11)
    got = np.array([kernel_wc.py_func(K.COMPOSITE, K.DERIV_COMPOSITE, 2, x, 1.0) for x in q])
    np.testing.assert_allclose(got, 0.75 * b * (1 - q) * (2 - q), rtol=1e-13, atol=1e-15)  # round-off: measured 2e-16
    near = 0.97
    w = K.kernel_f.py_func(K.COMPOSITE, 2, near)
    ratio = kernel_wc.py_func(K.COMPOSITE, K.DERIV_COMPOSITE, 2, near, 1.0) / w
    assert ratio == pytest.approx(3.63, abs=5e-3)


def _collapse(deriv="composite", **over):
    return sim_of("paper_collapse", kernel__derivative=deriv, integrator__density="continuity",
                  geometry__layers=4, geometry__per_layer=5, geometry__jitter=0.15,
                  geometry__channel_length=0.2, **over)  # fmt: skip


def by_id(ids, arr):
    out = np.empty_like(arr)
    out[ids] = arr
    return out


@pytest.mark.parametrize("deriv,kernel", [("composite", {}), ("analytic", {}),
                                          ("analytic", {"kernel__kind": "wendland_c2", "kernel__smoothing_scale": 1.3})])
def test_steps_match_reference_with_pairs_crossing_the_support(deriv, kernel):
    """Three steps, each against the reference. c_s = 0.5 m/s and random
    speeds of 0.3 m/s (C_u = 0.6) move grains ~0.1 d a step: pairs enter and leave the support
    (and ghosts appear and vanish) within a step, which the reference books pair by pair.
    With Wendland C2 (support 2h, ~18 pairs a grain: the wide kernels' pair arrays, vs_pysph's
    tank): the passes take 1 / rho_j once per grain, not per pair (continuity.py), round-off
    against the reference's W_c / rho_j, inside the 1e-12."""
    sim = _collapse(deriv, **kernel)
    rng = np.random.default_rng(3)
    sim.x[:] *= 1 - 0.03
    sim.initialise()
    sim.params[st.P_C] = 0.5
    sim.params[st.P_CU] = 0.6
    sim.v[:] = rng.normal(0.0, 0.3, sim.v.shape)
    sim.refresh_forces()
    H = sim.params[st.P_SUPPORT]
    crossings = 0
    for _ in range(3):
        ids0 = sim.ids.copy()
        x0 = sim.x.copy()
        x, v, rho, p, a, dt = kdk_step_reference(sim)
        d_old = np.linalg.norm(x0[:, None] - x0[None], axis=-1) <= H
        d_new = np.linalg.norm(x[:, None] - x[None], axis=-1) <= H
        crossings += int((d_old != d_new).sum())
        sim.advance_to(1e3, max_steps=1)
        # round-off against the reference (another summation order): measured 5e-16 (rho),
        # 0 (x), 5e-16 of the largest a (2026-12-18; a's bound was 1e-8 until then)
        np.testing.assert_allclose(by_id(sim.ids, sim.rho), by_id(ids0, rho), rtol=1e-12)
        np.testing.assert_allclose(by_id(sim.ids, sim.x), by_id(ids0, x), rtol=1e-13)
        np.testing.assert_allclose(by_id(sim.ids, sim.a), by_id(ids0, a), rtol=1e-12, atol=1e-12 * np.abs(a).max())
    assert crossings > 20


@pytest.mark.parametrize("kernel", [{}, {"kernel__kind": "wendland_c2", "kernel__smoothing_scale": 1.3}])
def test_fused_sums_match_the_continuity_passes(kernel):
    """The stepper sums S^new in its density pass (pairs.pair_sums, over the whole list)
    and the next step's old sum T in its force pass (forces.grain_forces), pair after
    pair: the passes continuity_density and continuity_memory over the step's compact
    list give the same values to round-off (their four partial sums; ~6-20 positive
    terms a grain: a few ulp, 1e-13 allowed; measured 6.6e-16 for T on vs_pysph's tank).
    A step without a list rebuild, walls and the bottom row on, grains moving."""
    from sph_service.engine.continuity import continuity_density_serial, continuity_memory_serial

    sim = _collapse("analytic", **kernel)
    rng = np.random.default_rng(4)
    sim.x[:] *= 1 - 0.03
    sim.initialise()
    sim.v[:] = rng.normal(0.0, 0.05, sim.v.shape)
    sim.refresh_forces()
    sim.advance_to(1e3, max_steps=3)  # (the compact arrays at their width: the step's own stay in sim)
    for _ in range(20):  # the first step without a list rebuild
        rho0, brho0, t0 = sim.rho.copy(), sim.brho.copy(), sim.cont_t.copy()
        builds = sim.list_rebuilds
        sim.advance_to(1e3, max_steps=1)
        if sim.list_rebuilds == builds:
            break
    assert sim.list_rebuilds == builds and sim._near_n.max() <= sim._near.shape[1] and sim.n_fixed > 0
    n, m, h, dim = sim.n, sim.params[st.P_MASS], sim.params[st.P_H], sim.dim
    n_b = int(sim.status[3])
    assert n_b > sim.n_fixed  # ghosts of the walls too
    rho, p, rs, irs, ps, tmp = (np.zeros(n) for _ in range(6))
    rho[:] = rho0
    continuity_density_serial(n, m, dim, sim.params[st.P_RHO0], sim.params[st.P_C] ** 2, sim.params[st.P_GAMMA], h,
                              rho, p, t0, rs, irs, ps, tmp, sim.order, sim._near, sim._near_n, sim._nbr_w, brho0,
                              sim.bsrc, sim.n_fixed, n_b)  # fmt: skip
    np.testing.assert_allclose(sim.rho, rho, rtol=1e-13)
    assert np.abs(rho / rho0 - 1.0).max() > 1e-9  # (the step did change the densities)
    t = np.zeros(n)
    continuity_memory_serial(n, m, dim, h, t, sim._irs, sim.order, sim._near, sim._near_n, sim._nbr_w, sim.brho)
    np.testing.assert_allclose(sim.cont_t, t, rtol=1e-13)
    assert np.all(t > 0.0)


def test_vanishing_ghosts_book_their_old_share():
    """The gate removed within the step: the grains beside it lose their ghosts'
    W_c(r_old) share, as the reference computes with the walls before and after (to
    round-off, 1e-12: measured 3e-16)."""
    sim = _collapse(gate__open_time=0.0)
    sim.x[:] *= 1 - 0.03
    sim.x[:, 0] += 0.006  # the right column of grains within H/2 of the gate: ghosts in reach
    sim.initialise()
    walls0 = sim.walls.copy()
    x0, rho0, brho0 = sim.x.astype(float).copy(), sim.rho.astype(float).copy(), sim.brho[: sim.n_fixed].copy()
    ids0 = sim.ids.copy()
    sim.advance_to(1e3, max_steps=1)
    assert sim.walls[sim.meta.gate_index, st.W_ACTIVE] == 0.0
    x_new = by_id(sim.ids, sim.x)[ids0]  # the engine's new positions, in the old memory order
    ref = continuity_density_reference(sim, x0, x_new, rho0, brho0, walls0, sim.walls)
    np.testing.assert_allclose(by_id(sim.ids, sim.rho), by_id(ids0, ref), rtol=1e-12)
    near = x0[:, 0] > walls0[sim.meta.gate_index, st.W_POS] - 0.5 * sim.params[st.P_SUPPORT]
    assert near.sum() >= 2 and np.all(ref[near] < rho0[near])


def test_density_is_state_reordered_with_the_grains_and_restored(tmp_path):
    """The density and the old sum T travel with the grains: after the grains' memory
    order is shuffled, the step that re-sorts them into cell order (every 16th) still
    matches the reference (to round-off, 1e-12: measured 1.7e-16), and a saved state
    continues bit for bit."""
    sim = _collapse(gate__open_time=0.01)
    rng = np.random.default_rng(5)
    sim.initialise()
    sim.v[:] = rng.normal(0.0, 0.5, sim.v.shape)
    sim.refresh_forces()
    sim.advance_to(1e3, max_steps=16)
    perm = rng.permutation(sim.n)
    for name in ("x", "v", "a", "a_diss", "a_bnd", "rho", "p", "ids", "cont_t"):  # the per-grain state
        arr = getattr(sim, name)
        arr[:] = arr[perm]
    ids0 = sim.ids.copy()
    x, v, rho, p, a, dt = kdk_step_reference(sim)
    sim.advance_to(1e3, max_steps=1)
    assert not np.array_equal(sim.ids, ids0)  # this step did permute the grains
    np.testing.assert_allclose(by_id(sim.ids, sim.rho), by_id(ids0, rho), rtol=1e-12)
    sim.save(tmp_path / "s.npz")
    sim.advance_to(0.03)
    c = _collapse(gate__open_time=0.01)
    c.restore(tmp_path / "s.npz")
    c.advance_to(0.03)
    for k in ("x", "v", "rho", "p", "cont_t", "ids"):
        np.testing.assert_array_equal(getattr(sim, k), getattr(c, k))


def test_initial_density_is_the_summation():
    sim = _collapse()
    sim.x[:] *= 1 - 0.03
    sim.initialise()
    rho, _, _ = forces_reference(sim)
    np.testing.assert_allclose(sim.rho, rho, rtol=1e-12)


def _drift(deriv, courant, t_end=0.05):
    # docs/model.md finding 2's cluster: 7 x 7, compressed 3 %, jittered, no gravity, no damping.
    # It flies apart within 0.05 s (about 1000 steps at C_u = 0.2), after which its grains
    # no longer touch and the energy no longer changes.
    sim = cluster(derivative=deriv, box=12.0, integrator={"density": "continuity", "courant": courant})
    sim.initialise()
    e0 = sim.energy()["total"]
    sim.advance_to(t_end)
    return (sim.energy()["total"] - e0) / e0


@pytest.mark.parametrize("deriv,bound", [("composite", 0.03), ("analytic", 0.01)])
def test_continuity_conserves_energy_and_the_error_shrinks_with_the_step(deriv, bound):
    """The closed, undamped cluster flying apart. Measured |dE|/E0 at C_u = 0.2 / 0.1 /
    0.05: composite derivative +1.8 % / -0.6 % / -0.14 % (with summation: +27 % at every
    step, docs/model.md found +138 % on its cluster), analytic -0.7 % / -0.17 % / -0.04 %. So:
    below the bound at C_u = 0.2 and smaller at C_u = 0.1 -- a step error, not a bias."""
    big = _drift(deriv, 0.2)
    small = _drift(deriv, 0.1)
    assert abs(big) < bound
    assert abs(small) < abs(big)
