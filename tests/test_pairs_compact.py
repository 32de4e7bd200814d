"""The step's compact pair list (pairs.pair_sums: ``near``, ``near_n``): the density pass
lists apart the pairs of the neighbour list (within H + skin) that lie within the support
H, and the force, continuity and contact passes loop over those only. Checked against a
brute-force O(N^2) search over the grains, the fixed bottom row and the mirror ghosts of
the reference (sph_service.testing.reference.ghosts_reference), and the pair values kept
with it against the plain kernel formulas."""

import math

import numpy as np
import pytest

from sph_service.engine import stepper as st
from sph_service.engine import pairs  # (after the stepper: pairs alone imports the effects circularly)
from sph_service.engine.kernels import kernel_df_over_q
from sph_service.testing.reference import continuity_kernel_reference, ghosts_reference

from ._scenes import sim_of

#: a small collapsing column, walls, bottom row and gate (as tests/test_neighbour_skin.py)
FLOW = dict(geometry__layers=6, geometry__per_layer=7, geometry__jitter=0.15, geometry__channel_length=0.2,
            gate__open_time=0.01)
#: the same with a wide kernel (support 2h) and density by continuity: nbr_f and nbr_w kept
WIDE_CONT = dict(FLOW, kernel__kind="wendland_c2", kernel__smoothing_scale=1.3, integrator__density="continuity")
#: a pair this close to the support radius (relative in r^2) could fall either side of
#: the compact list's tolerance (4e-9 relative, pairs.pair_sums); the test needs none there
BAND = 1e-7


def partner_keys(sim):
    """Per grain (array index): the set of its partners within H by brute force, keyed
    ('g', id) for a grain, ('b', k) for bottom particle k, ('w', source id, wall) for a
    mirror ghost; and the smallest |r^2 / H^2 - 1| over all pairs (grains, bottom, ghosts)."""
    H = float(sim.params[st.P_SUPPORT])
    x = sim.x.astype(np.float64)
    others = [(("g", int(sim.ids[j])), x[j]) for j in range(sim.n)]
    if sim.spec.bottom:
        others += [(("b", k), sim.bottom[k]) for k in range(sim.bottom.shape[0])]
    if sim.spec.walls:
        others += [(("w", int(sim.ids[src]), w), gx) for gx, _, src, w in ghosts_reference(x, sim.v, sim.walls, H)]
    keys = [k for k, _ in others]
    pos = np.array([p for _, p in others])
    out, closest = [], math.inf
    for i in range(sim.n):
        r2 = ((pos - x[i]) ** 2).sum(axis=1) / H**2
        r2[i] = np.inf  # itself (grains come first, in array order)
        closest = min(closest, float(np.abs(r2 - 1.0).min()))
        out.append({keys[k] for k in np.nonzero(r2 <= 1.0)[0]})
    return out, closest


def listed_keys(sim, i):
    """Grain i's compact list, keyed as :func:`partner_keys` (and its compact slots)."""
    out = {}
    for c in range(sim._near_n[i]):
        s = int(sim._near[i, c])
        if s >= 0:
            key = ("g", int(sim.ids[sim.order[s]]))
        else:
            j = -1 - s
            key = ("b", j) if j < sim.n_fixed else ("w", int(sim.ids[sim.bsrc[j]]), int(sim.bwall[j]))
        assert key not in out, f"grain {i}: {key} listed twice"
        out[key] = (c, s)
    return out


@pytest.mark.parametrize("skin_d", [0.0, 0.2])
@pytest.mark.parametrize("steps", [50, 700])  # gate closed (its ghosts listed); gate removed, grains falling
def test_compact_list_is_the_pairs_within_the_support(skin_d, steps):
    sim = sim_of("paper_collapse", **FLOW)
    sim.set_neighbour_skin(skin_d * sim.meta.grain_diameter)
    sim.advance_to(1.0, max_steps=steps)
    assert sim.gate_open == (steps == 700)
    expected, closest = partner_keys(sim)
    assert closest > BAND, closest
    kinds = set()
    for i in range(sim.n):
        got = listed_keys(sim, i)
        assert set(got) == expected[i], (i, sorted(set(got) ^ expected[i]))
        kinds |= {k[0] for k in got}
    assert kinds == {"g", "b", "w"}  # grains, bottom particles and ghosts all met
    if skin_d > 0:  # the list with a skin holds pairs beyond H that the compact one leaves out
        assert sim._nbr_n.sum() > sim._near_n.sum()


def test_compact_list_in_3d():
    sim = sim_of("collapse_3d", geometry__layers=3, geometry__per_layer=3, geometry__jitter=0.15)
    sim.advance_to(1.0, max_steps=100)
    expected, closest = partner_keys(sim)
    assert closest > BAND, closest
    for i in range(sim.n):
        assert set(listed_keys(sim, i)) == expected[i], i
    assert sum(map(len, expected)) > 0


def test_compact_pair_values_match_the_kernel_formulas():
    """Wide kernel with density by continuity: each compact pair's (dW/dr)/r (nbr_f) and
    sigma_D f_c (nbr_w) equal the plain formulas at its distance: kernel_df_over_q's
    Python function and the quadrature of continuity_kernel_reference (exact for the
    polynomial pieces), to 1e-12 relative or 1e-13 of the value at q = 0. Near the
    support's edge both are a small difference (Wendland's (1 - q/2)^3...), where one
    ulp of r is amplified: measured 3.5e-12 relative at 1e-5 of the value at q = 0."""
    sim = sim_of("paper_collapse", **WIDE_CONT)
    sim.advance_to(1.0, max_steps=60)
    assert sim._nbr_f.shape == sim._near.shape and sim._nbr_w.shape == sim._near.shape
    p = sim.params
    h, dim, doh = float(p[st.P_H]), sim.dim, float(p[st.P_D] / p[st.P_H])
    kind, deriv = sim.spec.kernel, sim.spec.derivative
    expected, closest = partner_keys(sim)
    assert closest > BAND, closest
    x = sim.x.astype(np.float64)
    f_scale = abs(kernel_df_over_q.py_func(kind, deriv, dim, 0.0, doh)) / h ** (dim + 2)
    w_scale = continuity_kernel_reference(kind, deriv, dim, 0.0, doh)
    checked = 0
    for i in range(sim.n):
        got = listed_keys(sim, i)
        assert set(got) == expected[i], i
        for c, s in got.values():
            xj = x[sim.order[s]] if s >= 0 else sim.bx[-1 - s]
            q = math.sqrt(((x[i] - xj) ** 2).sum()) / h
            f_ref = kernel_df_over_q.py_func(kind, deriv, dim, q, doh) / h ** (dim + 2)
            w_ref = continuity_kernel_reference(kind, deriv, dim, q, doh)
            assert sim._nbr_f[i, c] == pytest.approx(f_ref, rel=1e-12, abs=1e-13 * f_scale)
            assert sim._nbr_w[i, c] == pytest.approx(w_ref, rel=1e-12, abs=1e-13 * w_scale)
            checked += 1
    assert checked > 10 * sim.n


@pytest.mark.parametrize("steps", [60, 700])  # gate closed; gate removed, grains falling (rows grow)
def test_compact_arrays_as_wide_as_the_longest_row(steps):
    """pairs.compact_arrays: the compact arrays start empty and the stepper widens them
    at its list builds to 1.5 x the list's longest row (the Simulation keeps that width);
    they are narrower than the list's capacity (its rows hold a grain's candidates) and
    the run is bit-identical to one whose compact arrays are as wide as that capacity
    (the layout before: every compact entry has its slot either way)."""
    a = sim_of("paper_collapse", **WIDE_CONT)
    b = sim_of("paper_collapse", **WIDE_CONT)
    assert a._near.shape == (a.n, 0)
    b._pair_arrays(b._nbr.shape[1])
    a.advance_to(1.0, max_steps=steps)
    b.advance_to(1.0, max_steps=steps)
    assert b._near.shape == b._nbr.shape
    longest = int(a._nbr_n.max())
    assert pairs.most_listed(a._nbr_n) == longest
    assert longest <= a._near.shape[1] < a._nbr.shape[1]
    assert a._nbr_f.shape == a._near.shape and a._nbr_w.shape == a._near.shape
    for k in ("x", "v", "rho", "p", "a", "ids", "_nbr_n", "_near_n"):
        np.testing.assert_array_equal(getattr(a, k), getattr(b, k), err_msg=k)
    assert a.energy() == b.energy()
