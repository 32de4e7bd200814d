"""Effect wall_correction (engine/effects/wall_correction.py): the compiled term against
its plain reference (sph_service.testing.reference.wall_correction_reference), its
selection of grains, and its work booked in the energy budget."""

from __future__ import annotations

import numpy as np
import pytest

from sph_service.engine.effects.wall_correction import corrected_here, corrected_pressure
from sph_service.engine.kernels import DERIVATIVES, KERNELS, SUPPORT, SUPPORT_TOL
from sph_service.testing.reference import _kdf, wall_correction_reference

D, RHO0, C = 0.016, 2600.0, 60.0


def random_set(seed, n=40, nb=8):
    """A jittered 2D lattice of grains (spacing 0.85 d: the composite kernel's support
    is h = d) beside a row of boundary particles,
    densities and pressures random within +-3 % of rho0 (EOS 5, gamma 1)."""
    rng = np.random.default_rng(seed)
    side = int(np.ceil(np.sqrt(n)))
    g = np.array([(i % side, i // side + 1) for i in range(n)], dtype=float) * 0.85 * D
    x = g + rng.uniform(-0.1, 0.1, g.shape) * D
    bx = np.stack([np.arange(nb) * 0.85 * D, np.full(nb, 0.15 * D)], axis=1)
    rho = RHO0 * (1.0 + rng.uniform(-0.03, 0.03, n))
    brho = RHO0 * (1.0 + rng.uniform(0.0, 0.03, nb))
    return x, rho, C * C * (rho - RHO0), bx, brho, C * C * (brho - RHO0)


def neighbour_lists(x, bx, H):
    """Brute-force lists in the stepper's convention: grain s >= 0, boundary -1 - j."""
    n = len(x)
    rows = []
    for i in range(n):
        row = [j for j in range(n) if j != i and np.sum((x[i] - x[j]) ** 2) <= H * H * (1 + 2 * SUPPORT_TOL)]
        row += [-1 - j for j in range(len(bx)) if np.sum((x[i] - bx[j]) ** 2) <= H * H * (1 + 2 * SUPPORT_TOL)]
        rows.append(row)
    nbr = np.zeros((n, max(map(len, rows)) + 1), dtype=np.int32)
    nbr_n = np.array([len(r) for r in rows], dtype=np.int64)
    for i, r in enumerate(rows):
        nbr[i, : len(r)] = r
    return nbr, nbr_n


@pytest.mark.parametrize("kernel,seed,adami", [("composite", 1, False), ("composite", 2, True),
                                               ("wendland_c2", 3, False), ("wendland_c2", 4, True),
                                               ("composite", 6, "walls"), ("composite", 7, "both")])
def test_corrected_pressure_matches_reference(kernel, seed, adami):
    """Compiled (numba) vs plain reference on random inputs: to round-off (1e-9 relative
    to the largest acceleration; the two invert M differently, so the room is for a
    badly conditioned M on other inputs; measured 1.3e-15, 2026-12-18). The composite kernel
    runs the path with its own root; Wendland C2 (support 2h) the same path here (the
    stepper's stored (dW/dr)/r path is covered by the stepper test below). ``adami``:
    the bottom row (all 8 boundary particles here) takes its pressure per pair;
    ``walls``: the first 4 are the bottom row, the other 4 mirror ghosts that take
    theirs per pair (option adami_walls); ``both``: both per pair. The paper's form q
    over the same pairs is compared as well."""
    kind = KERNELS[kernel]
    deriv = DERIVATIVES["analytic"]
    h = D if kernel == "composite" else 1.3 * D / 2.0
    m = RHO0 * h**2 if kernel == "composite" else RHO0 * D**2
    x, rho, p, bx, brho, bp = random_set(seed)
    H = SUPPORT[kind] * h
    nbr, nbr_n = neighbour_lists(x, bx, H)
    g = np.array([0.0, -9.81])
    n_fixed = len(bx) if adami is True else 4
    on_b, on_w = adami in (True, "both"), adami in ("walls", "both")
    ad = (n_fixed, g, RHO0, C * C) if adami else None
    applied, ref, ref_q = wall_correction_reference(x, rho, p, bx, brho, bp, m, h, kind, deriv, D / h, adami=ad,
                                                    adami_bottom=on_b, adami_walls=on_w)  # fmt: skip
    assert applied.sum() > len(x) // 2  # most grains have a moment matrix to invert
    got = np.zeros_like(ref)
    got_q = np.zeros_like(ref)
    ok = np.zeros(len(x), dtype=bool)
    nbr_f = np.zeros((0, 0))
    for i in range(len(x)):
        ok[i], got[i, 0], got[i, 1], got_q[i, 0], got_q[i, 1] = corrected_pressure(
            i, 2, kind, deriv, False, x, rho, p, x, rho, p, bx, brho, bp, nbr, nbr_n, nbr_f, m, 1.0 / h,
            1.0 / h**3, D / h, (1e-12 * h) ** 2, 0.1, int(on_b) + 2 * int(on_w), n_fixed, g[0], g[1], RHO0, C * C, 1.0,
        )  # fmt: skip
    np.testing.assert_array_equal(ok, applied)
    scale = np.abs(ref).max()
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-9 * scale)
    np.testing.assert_allclose(got_q, ref_q, rtol=0, atol=1e-9 * np.abs(ref_q).max())


def test_linear_pressure_gradient_is_exact():
    """The corrected gradient is exact for a linear field (its defining property, Bonet &
    Lok 1999): P = P0 + k . x on a jittered set at constant rho gives
    a_i = -(k + 2 P_i R_i) / rho, R_i = sum_j V_j grad W_ij, for every grain that is
    corrected: checked against that closed form to 1e-9 (round-off of the inversion of M;
    measured 3e-14 relative, 2026-12-18)."""
    x, rho, _, _, _, _ = random_set(5, n=49, nb=0)
    rho = np.full(len(x), RHO0)
    k = np.array([300.0, -2000.0])  # Pa/m
    p = 1000.0 + x @ k
    kind, deriv, h = KERNELS["composite"], DERIVATIVES["analytic"], D
    m = RHO0 * h**2
    nbr, nbr_n = neighbour_lists(x, np.zeros((0, 2)), SUPPORT[kind] * h)
    e = np.zeros((0,))
    for i in range(len(x)):
        ok, a0, a1, _, _ = corrected_pressure(
            i, 2, kind, deriv, False, x, rho, p, x, rho, p, np.zeros((0, 2)), e, e, nbr, nbr_n, np.zeros((0, 0)), m,
            1.0 / h, 1.0 / h**3, D / h, (1e-12 * h) ** 2, 0.1, False, 0, 0.0, 0.0, RHO0, C * C, 1.0,
        )  # fmt: skip
        if not ok:
            continue
        R = np.zeros(2)
        for s in nbr[i, : nbr_n[i]]:
            dx = x[i] - x[s]
            r = np.hypot(*dx)
            R += m / RHO0 * _kdf(kind, deriv, 2, r / h, D / h) / h**3 * dx / r
        np.testing.assert_allclose([a0, a1], -(k + 2 * p[i] * R) / RHO0, rtol=1e-9, atol=1e-9 * np.abs(k).max() / RHO0)


def test_selection_walls_and_bottom():
    """corrected_here: within reach of an active wall (above its lower edge), or low."""
    walls = np.array([[0, 0.0, 0.0, -1e300, 1.0], [0, 1.0, 0.0, 0.5, 1.0], [0, 2.0, 0.0, -1e300, 0.0]])
    x = np.array([[0.1, 0.9], [0.3, 0.9], [0.95, 0.4], [0.95, 0.6], [1.95, 0.9], [0.5, 0.05]])
    got = [corrected_here(x, i, walls, 0.15, 0.0, 0.1, 1) for i in range(len(x))]
    assert got == [True, False, False, True, False, True]


def test_budget_books_the_correction_work():
    """In the stepper (Wendland C2, support 2h: the path with stored (dW/dr)/r), a
    closed, gravity-free 6 x 6 column between mirror walls, compressed 3 %, analytic
    derivative, density by continuity: the corrected force is not conservative, and its
    booked work (``work_wall_correction``, measured +7.7e-4 J/m) closes the budget.
    Measured at C_u = 0.02: |unaccounted| = 8.4e-6 J/m = 1.1 % of that work and 6.6e-5 of
    the work of dissipation (the step error; 2.5e-5 at C_u = 0.04; the same on
    2026-12-18); bounds 3 % (2.7x; 5 % until 2026-12-18) and 1e-3 (15x: the issue's bound
    for every budget, tests/test_energy_budget.py). Removing the booking leaves the whole
    correction work unaccounted and fails the first bound."""
    from sph_service.assembly import build_simulation
    from sph_service.scene import load_scene

    scene = load_scene({
        "name": "wcorr_budget", "dimension": 2, "end_time": 1.0,
        "effects": ["pressure", "dissipation", "mirror_walls", "wall_correction"],
        "material": {"grain_diameter": D, "density": RHO0, "sound_speed": 60.0},
        "kernel": {"kind": "wendland_c2", "derivative": "analytic", "smoothing_scale": 1.3},
        "integrator": {"courant": 0.02, "density": "continuity"},
        "geometry": {"kind": "column", "layers": 6, "per_layer": 6, "compression": 0.03, "jitter": 0.05, "seed": 2},
        "dissipation": {"mu": 0.5}, "mirror_walls": {}, "wall_correction": {},
    })  # fmt: skip
    sim = build_simulation(scene)
    sim.initialise()
    sim.advance_to(0.005)
    e = sim.energy()
    assert e["work_wall_correction"] > 2e-4  # J/m: the correction did work
    assert abs(e["unaccounted"]) < 0.03 * abs(e["work_wall_correction"])
    assert abs(e["unaccounted"]) < 1e-3 * abs(e["work_dissipation"])
