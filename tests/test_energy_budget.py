"""The energy budget adds up (Simulation.energy(): E - E0 = W_dissipation + W_friction
- removed_relaxation + W_walls, E = kinetic + potential + internal).

Set-up: a closed, gravity-free 7 x 7 hexagonal cluster compressed 3 % and jittered (docs/model.md
finding 2), with the analytic derivative of W and density by continuity -- the
combination whose semi-discrete system is conservative (engine/continuity.py), so that
what is left, ``unaccounted``, is the time-step error of the leapfrog. Each test turns on
one non-conservative term and asks |unaccounted| < 1e-3 |its booked work|. Removing
that booking from the engine leaves the whole work unaccounted and fails the test.

Tolerance: at C_u = 0.2 the step error is 3.7 % of the work of dissipation, at 0.1 it
is 0.92 % (it scales as dt^2); at C_u = 0.02 it is measured 3.8e-4 (dissipation),
3.1e-4 (friction), 1.1e-4 (relaxation) and 5e-5 (moving wall) of the booked work, so
1e-3 (the issue's bound) holds with a margin of 2.5 or more. Every scene here has the same
effects (one numba specialisation); a term is off by its parameter (mu = 0, friction
coefficient 0, relaxation until t = 0).
"""

from __future__ import annotations

import numpy as np
import pytest

from sph_service.assembly import build_simulation
from sph_service.scene import load_scene

from tests._budget import D, MASS, RHO0, T_END, TOL


def budget_scene(*, mu=0.0, friction=0.0, relax_until=0.0, kind="cluster", n=7, courant=0.02, density="continuity",
                 wall_sites=False):
    return load_scene({
        "name": "budget", "dimension": 2, "end_time": 1.0,
        "effects": ["pressure", "dissipation", "friction", "relaxation", "mirror_walls"],
        "material": {"grain_diameter": D, "density": RHO0, "sound_speed": 60.0},
        "kernel": {"kind": "composite", "derivative": "analytic"},
        "integrator": {"courant": courant, "density": density},
        "geometry": {"kind": kind, "layers": n, "per_layer": n, "compression": 0.03, "jitter": 0.05, "seed": 2},
        "dissipation": {"mu": mu}, "friction": {"coefficient": friction},
        "relaxation": {"rate": 1000.0, "until": relax_until}, "mirror_walls": {"wall_sites": wall_sites},
    })  # fmt: skip


def run(scene, t_end=T_END):
    sim = build_simulation(scene)
    sim.initialise()
    e0 = sim.energy()
    sim.advance_to(t_end)
    return sim, e0, sim.energy()


def test_budget_closes_with_dissipation():
    sim, e0, e = run(budget_scene(mu=0.5))
    assert e["work_dissipation"] < -0.1 * e0["total"]  # a fifth of the stored energy is dissipated
    assert e["work_friction"] == 0.0 and e["removed_relaxation"] == 0.0
    assert abs(e["unaccounted"]) < TOL * abs(e["work_dissipation"])


def test_budget_closes_with_friction():
    sim, e0, e = run(budget_scene(friction=0.5))
    assert e["work_friction"] < -0.1 * e0["total"]
    assert e["work_dissipation"] == 0.0 and e["removed_relaxation"] == 0.0
    assert abs(e["unaccounted"]) < TOL * abs(e["work_friction"])


def test_budget_closes_with_relaxation():
    sim, e0, e = run(budget_scene(relax_until=1.0))
    assert e["removed_relaxation"] > 0.5 * e0["total"]  # relaxation takes out most of it
    assert e["work_dissipation"] == 0.0 and e["work_friction"] == 0.0
    assert abs(e["unaccounted"]) < TOL * e["removed_relaxation"]


def piston_run(u_wall=0.5, t_end=0.004):
    """A 4 x 4 column between mirror walls 4.5 d apart, no gravity, no floor; the left wall
    moves in at ``u_wall`` [m/s]. Returns (sim, e0, e, W_wall): W_wall [J/m] is the work
    the moving wall does, u_w times the normal force its ghosts exert on the grains
    (trapezoid over the steps). From the continuity form with mirror ghosts (density and
    velocity mirrored, ghost velocity 2 u_w - u_n): d(E)/dt = u_w sum_i m a_bnd,i . n,
    summed over the grains the wall's ghosts act on (here the left half of the column;
    the right wall is still and does no work)."""
    sim = build_simulation(budget_scene(mu=0.5, kind="column", n=4, courant=0.02))
    sim.set_wall_velocity("left", u_wall)
    sim.initialise()
    e0 = sim.energy()
    mid = 0.5 * (sim.x[:, 0].min() + sim.x[:, 0].max())

    def wall_force():
        sel = sim.x[:, 0] < mid
        return MASS * float(sim.a_bnd[sel, 0].sum())

    w_wall, f0 = 0.0, wall_force()
    while sim.time < t_end:
        t = sim.time
        sim.advance_to(t_end, max_steps=1)
        f1 = wall_force()
        w_wall += u_wall * 0.5 * (f0 + f1) * (sim.time - t)
        f0 = f1
    return sim, e0, sim.energy(), w_wall


def test_budget_closes_with_a_moving_wall():
    """E - E0 = W_dissipation + W_wall, the wall's work computed here from the boundary
    forces (independently of the engine's booking: see the next test)."""
    sim, e0, e, w_wall = piston_run()
    assert w_wall > 1.0  # J/m: the piston compressed the column
    assert e["work_dissipation"] < -0.2 * w_wall
    residual = e["total"] - e0["total"] - e["work_dissipation"] - w_wall
    assert abs(residual) < TOL * abs(e["work_dissipation"])


def test_engine_books_the_work_of_a_moving_wall():
    """The engine books the piston's work (``work_walls``, effects/mirror_walls.py): it
    equals the work computed here from the boundary forces (both trapezoids over the
    same steps: to round-off, 1e-9 relative; measured 2e-15), and the budget closes with it. Removing
    the booking leaves the piston's work (> 1 J/m, 1000 times the tolerance) unaccounted."""
    sim, e0, e, w_wall = piston_run()
    assert e["work_walls"] == pytest.approx(w_wall, rel=1e-9)
    assert abs(e["unaccounted"]) < TOL * abs(e["work_dissipation"])


def test_unaccounted_is_the_step_error():
    """Without any booked term the budget is the conservation of energy itself: the
    error falls as dt^2 (C_u 0.04 -> 0.02: a factor 4, accepted 3 to 5)."""
    errs = []
    for cu in (0.04, 0.02):
        sim, e0, e = run(budget_scene(courant=cu))
        errs.append(abs(e["unaccounted"]))
    assert errs[1] < TOL * e0["total"]
    assert 3.0 < errs[0] / errs[1] < 5.0


def on_the_bottom_row(courant, *, layers=1, per_layer=10, mu=0.0):
    """``layers`` x ``per_layer`` grains on the fixed bottom row (its pressure extrapolated
    from the grains, engine/bottom.py), gravity, analytic derivative, density summation,
    no walls; dissipation mu (0: off by its parameter, one numba specialisation for the
    tests below)."""
    return load_scene({
        "name": "single_layer", "dimension": 2, "end_time": 1.0,
        "effects": ["gravity", "pressure", "dissipation", "bottom_particles"],
        "material": {"grain_diameter": D, "density": RHO0, "sound_speed": 60.0},
        "kernel": {"kind": "composite", "derivative": "analytic"},
        "integrator": {"courant": courant},
        "geometry": {"kind": "column", "layers": layers, "per_layer": per_layer, "channel_length": 0.4,
                     "domain_height": 0.2},
        "gravity": {"g": [0.0, -9.81]}, "bottom_particles": {}, "dissipation": {"mu": mu},
    })  # fmt: skip


def single_layer(courant):
    """One layer of 10 grains on the bottom row, no dissipation: lifted 2 % and sliding at
    0.3 m/s. Returns unaccounted and kinetic energy after 0.2 s [N m g d]."""
    sim = build_simulation(on_the_bottom_row(courant))
    sim.x[:, 1] *= 1.02
    sim.v[:, 0] = 0.3
    sim.initialise()
    scale = sim.n * MASS * 9.81 * D
    sim.advance_to(0.2)
    e = sim.energy()
    return e["unaccounted"] / scale, e["kinetic"] / scale


def test_a_single_layer_on_the_bottom_row_neither_gains_nor_loses():
    """The bottom row's force is not derived from a potential, but a layer bouncing and
    sliding on it creates no energy beyond the step error: measured -1.1e-7 N m g d at
    C_u = 0.2, -1.3e-8 at 0.1, -1.5e-9 at 0.05 (a factor 8.6 per halving: the error of
    the step, falling faster than dt^2 here), against a kinetic energy of 0.156 N m g d;
    re-measured 2026-12-18: -5.4e-8 at 0.2, -6.2e-9 at 0.1 (the value follows the bottom
    row's force details). Bounds: 2e-7 N m g d at C_u = 0.2 (about 4x the latest, under 2x
    the first) and a fall by more than 3 from C_u = 0.2 to 0.1 (benchmarks/hydrostatic_energy.py,
    docs/hydrostatic.md)."""
    u1, ke = single_layer(0.2)
    u2, _ = single_layer(0.1)
    assert ke > 0.1  # it slides
    assert abs(u1) < 2e-7
    assert abs(u1) > 3.0 * abs(u2)


def test_the_bottom_rows_excess_work_is_booked():
    """The bottom row's pair force -m (P_i + P_b)/(rho_i rho_b) grad W_ib is the gradient
    of the internal energy's bottom term only in its part -m P_i/rho_i^2 grad W_ib (density
    summation, analytic derivative); the rest is booked as ``work_bottom_excess``
    (effects/bottom_particles.py). Two layers of 5 grains, lifted 2 %, dropped onto the
    row and damped (mu = 0.5), 0.05 s: the fit across two layers does work along a path
    that does not close, -1.8e-3 N m g d here, while the budget closes to 7.8e-6 N m g d
    at C_u = 0.2 (0.44 % of the booked work; 8.9e-7 at C_u = 0.1: the step error, a
    factor 8.8 per halving; re-measured 2026-12-18: 9.5e-6, 0.51 %). Bound: 1.5 % of
    the booked work (about 3x). Without the booking the whole booked work (100 % of it)
    would be unaccounted."""
    sim = build_simulation(on_the_bottom_row(0.2, layers=2, per_layer=5, mu=0.5))
    sim.x[:, 1] *= 1.02
    sim.initialise()
    scale = sim.n * MASS * 9.81 * D
    sim.advance_to(0.05)
    e = sim.energy()
    assert e["work_dissipation"] < -0.01 * scale  # it fell and was damped
    assert e["work_bottom_excess"] < -1e-3 * scale
    assert abs(e["unaccounted"]) < 1.5e-2 * abs(e["work_bottom_excess"])


@pytest.mark.parametrize("continuity", [False, True])
def test_bottom_excess_matches_reference(continuity):
    """The compiled share (effects/bottom_particles.bottom_excess) against its plain
    reference (O(N^2), every grain-bottom pair) on jittered grains above a bottom row,
    densities and pressures random within 3 % of rho0: to round-off (1e-12 of the
    largest share; measured 1.9e-16 of it: the bound leaves room for another platform's
    summation order and fused multiply-adds in the compiled code)."""
    from sph_service.engine.effects.bottom_particles import bottom_excess
    from sph_service.engine.kernels import DERIVATIVES, KERNELS, SUPPORT_TOL
    from sph_service.testing.reference import bottom_excess_reference

    rng = np.random.default_rng(5 + continuity)
    kind, deriv, h, c = KERNELS["composite"], DERIVATIVES["analytic"], D, 60.0
    g = np.array([(i % 6, i // 6 + 1) for i in range(18)], dtype=float) * 0.9 * D
    x = g + rng.uniform(-0.1, 0.1, g.shape) * D
    bx = np.stack([np.arange(7) * 0.9 * D, np.zeros(7)], axis=1)
    rho = RHO0 * (1.0 + rng.uniform(0.0, 0.03, len(x)))
    brho = RHO0 * (1.0 + rng.uniform(0.0, 0.03, len(bx)))
    p, bp = c * c * (rho - RHO0), c * c * (brho - RHO0)
    # brute-force neighbour lists in the stepper's convention (grain s >= 0, boundary -1 - j)
    rows = [[j for j in range(len(x)) if j != i and np.sum((x[i] - x[j]) ** 2) <= h * h * (1 + 2 * SUPPORT_TOL)]
            + [-1 - j for j in range(len(bx)) if np.sum((x[i] - bx[j]) ** 2) <= h * h * (1 + 2 * SUPPORT_TOL)]
            for i in range(len(x))]  # fmt: skip
    nbr = np.zeros((len(x), max(map(len, rows)) + 1), dtype=np.int32)
    nbr_n = np.array([len(r) for r in rows], dtype=np.int64)
    for i, r in enumerate(rows):
        nbr[i, : len(r)] = r
    ref = bottom_excess_reference(x, rho, p, bx, brho, bp, MASS, h, kind, deriv, 1.0, continuity=continuity)
    assert (np.abs(ref).sum(axis=1) > 0).sum() >= 5  # the lowest row sees the bottom row
    got = np.zeros_like(x)
    S = (2, 1, kind, deriv, True, False, False, False, False)
    C = (MASS, 0.0, 0.0, 1.0 / h, 1.0 / h**3, 1.0, (1e-12 * h) ** 2)
    bottom_excess(S, C, continuity, len(x), x, rho, p, bx, brho, bp, nbr, nbr_n, np.zeros((0, 0)), len(bx), 0.0, h,
                  got)  # fmt: skip
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-12 * np.abs(ref).max())


def _energy_benchmark():
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "benchmarks" / "hydrostatic_energy.py"
    spec = importlib.util.spec_from_file_location("hydrostatic_energy", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_pair_form_residual_power_on_two_grains():
    """benchmarks/hydrostatic_energy.pair_form_residual_power (docs/hydrostatic.md, the
    energy remainder): its derivative is the engine's analytic composite derivative
    (kernels.kernel_df, to 1e-12); equal densities give no residual (the pair form is then
    the gradient: (P_i + P_j)/rho^2 = P_i/rho^2 + P_j/rho^2); two grains by hand: grain 0
    moving at 1 m/s towards grain 1 at r = h/2, power m a_0 . u_0 with
    a_0 = -m [(P_0 + P_1)/(rho_0 rho_1) - P_0/rho_0^2 - P_1/rho_1^2] (dW/dr)(r) (x_0 - x_1)/r.
    Round-off bounds: measured 0 (the same float operations) against 1e-12 / 1e-15."""
    from sph_service.engine.kernels import COMPOSITE, DERIV_ANALYTIC, kernel_df

    mod = _energy_benchmark()
    for q in (0.05, 0.3, 0.5, 0.8, 0.99):
        assert float(mod._analytic_df(np.array(q))) == pytest.approx(kernel_df(COMPOSITE, DERIV_ANALYTIC, 2, q, 1.0),
                                                                      abs=1e-12)  # fmt: skip
    h, m, c2, rho0 = 0.016, 0.5, 3600.0, 2600.0
    x = np.array([[0.0, 0.0], [0.5 * h, 0.0]])
    v = np.array([[1.0, 0.0], [0.0, 0.0]])
    rho = np.array([2600.0, 2600.0])
    assert mod.pair_form_residual_power(x, v, rho, c2 * (rho - rho0) + 100.0, m, h) == pytest.approx(0.0, abs=1e-15)
    rho = np.array([2601.0, 2605.0])
    p = c2 * (rho - rho0)
    coef = (p[0] + p[1]) / (rho[0] * rho[1]) - p[0] / rho[0] ** 2 - p[1] / rho[1] ** 2
    dwdr = kernel_df(COMPOSITE, DERIV_ANALYTIC, 2, 0.5, 1.0) / h**3
    expected = m * (-m * coef * dwdr * (x[0, 0] - x[1, 0]) / (0.5 * h)) * v[0, 0]
    assert expected != 0.0
    assert mod.pair_form_residual_power(x, v, rho, p, m, h) == pytest.approx(expected, rel=1e-12)


def test_removing_the_gate_books_its_ghosts_share_of_the_internal_energy():
    """With density summation the gate's mirror ghosts are part of the density of the
    grains beside it: the step that removes the gate takes the internal energy they held,
    sum_i m [e(rho_i) - e(rho_i + m sum_g W_ig)], and effects/gate.gate_removal_energy
    books it as ``work_gate_removal`` (docs/hydrostatic.md, "Energy"). 4 x 4 column,
    analytic derivative, gate removed at 0.06 s:

    * the booking equals its plain reference (testing.budget_reference, the state after
      the step: to 1e-9, round-off of a difference of internal energies; measured 0;
      pytest's default absolute 1e-12 J/m, 8e-9 of the value, is the one that applies) and the
      benchmark's independent estimate from the state before the step
      (hydrostatic_energy.gate_ghost_energy: measured 0.26 % (2026-12-18), the ghosts'
      W at the positions before the drift; bound 0.75 %, about 3x);
    * ``unaccounted`` changes over that step by less than 0.5 % of it (without the
      booking: by all of it; measured 1.5e-3 of it here (2026-12-18) and 1.5e-4 in the
      paper's column, the kinetic energy the step's forces gave; the bound about 3x);
    * it is booked once (the time in ``gate_removal_time``)."""
    from sph_service.engine import stepper as st
    from sph_service.engine.kernels import KERNELS
    from sph_service.testing.budget_reference import gate_removal_energy_reference

    mod = _energy_benchmark()
    scene = mod.collapse_scene("bottom_particles", {"kernel.derivative": "analytic", "geometry.layers": 4,
                                                    "geometry.per_layer": 4, "gate.open_time": 0.06})  # fmt: skip
    sim = build_simulation(scene)
    sim.initialise()
    sim.advance_to(0.06 - 1e-9)
    before = sim.energy()
    assert before["work_gate_removal"] == 0.0 and before["gate_removal_time"] == 0.0
    held, n_held = mod.gate_ghost_energy(sim)
    sim.advance_to(1.0, max_steps=1)
    assert sim.gate_open  # this step removed it
    e = sim.energy()
    assert n_held > 0 and held > 0.0
    g, prm = sim.meta.gate_index, sim.params
    ref = gate_removal_energy_reference(sim.x, sim.rho, float(prm[st.P_MASS]), float(prm[st.P_H]),
                                        KERNELS["composite"], int(sim.walls[g, st.W_AXIS]),
                                        float(sim.walls[g, st.W_POS]), float(sim.walls[g, st.W_YLOW]),
                                        float(prm[st.P_RHO0]), float(prm[st.P_C]), float(prm[st.P_GAMMA]))  # fmt: skip
    assert e["work_gate_removal"] == pytest.approx(ref, rel=1e-9)
    assert e["work_gate_removal"] == pytest.approx(-held, rel=7.5e-3)
    assert e["gate_removal_time"] == sim.time
    assert abs(e["unaccounted"] - before["unaccounted"]) < 5e-3 * held
    sim.advance_to(sim.time + 0.01)
    assert sim.energy()["work_gate_removal"] == e["work_gate_removal"]


@pytest.mark.parametrize("serial", [True, False])
def test_pair_form_excess_matches_reference(serial):
    """The compiled share (effects/pressure.pair_form_excess, its parallel compilation and
    the serial twin) against its plain reference (testing.budget_reference, O(N^2), the
    unfactored form) on 18 jittered grains, densities random within 3 % of rho0: to
    round-off (1e-12 of the largest share; measured 1.4e-14 of it, a difference of
    nearly equal pressure terms; the bound leaves room for another platform's summation
    order); equal densities give none."""
    from sph_service.engine.effects.pressure import pair_form_excess, pair_form_excess_serial
    from sph_service.engine.kernels import DERIVATIVES, KERNELS, SUPPORT_TOL
    from sph_service.testing.budget_reference import pair_form_excess_reference

    fn = pair_form_excess_serial if serial else pair_form_excess
    rng = np.random.default_rng(7)
    kind, deriv, h, c = KERNELS["composite"], DERIVATIVES["analytic"], D, 60.0
    g = np.array([(i % 6, i // 6) for i in range(18)], dtype=float) * 0.9 * D
    x = g + rng.uniform(-0.1, 0.1, g.shape) * D
    rho = RHO0 * (1.0 + rng.uniform(0.0, 0.03, len(x)))
    p = c * c * (rho - RHO0)
    rows = [[j for j in range(len(x)) if j != i and np.sum((x[i] - x[j]) ** 2) <= h * h * (1 + 2 * SUPPORT_TOL)]
            + [-1] for i in range(len(x))]  # a boundary entry too: skipped  # fmt: skip
    nbr = np.zeros((len(x), max(map(len, rows))), dtype=np.int32)
    nbr_n = np.array([len(r) for r in rows], dtype=np.int64)
    for i, r in enumerate(rows):
        nbr[i, : len(r)] = r
    S = (2, 1, kind, deriv, True, False, False, False, False)
    C = (MASS, 0.0, 0.0, 1.0 / h, 1.0 / h**3, 1.0, (1e-12 * h) ** 2)
    ref = pair_form_excess_reference(x, rho, p, MASS, h, kind, deriv, 1.0)
    assert np.abs(ref).max() > 0.0
    got = np.zeros_like(x)
    fn(S, C, len(x), x, rho, p, x, rho, 1.0 / rho, p, nbr, nbr_n, np.zeros((0, 0)), got)
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-12 * np.abs(ref).max())
    same = np.full(len(x), RHO0 * 1.01)
    fn(S, C, len(x), x, same, c * c * (same - RHO0), x, same, 1.0 / same, c * c * (same - RHO0), nbr, nbr_n,
       np.zeros((0, 0)), got)
    assert np.abs(got).max() == 0.0


def summation_cluster(courant):
    """budget_scene's closed 7 x 7 cluster (compressed 3 %, jittered, gravity-free, no
    dissipation) with density summation instead of continuity."""
    return load_scene(budget_scene(courant=courant).model_dump(), {"integrator.density": "summation"})


def test_the_pair_forms_share_beyond_the_gradient_is_booked():
    """With density summation and the analytic derivative the pair form (11) is the
    gradient of the internal energy except for its share a_pform (effects/pressure.py,
    second order in the neighbours' density difference), booked as ``work_pair_form``.
    The cluster of budget_scene, summation, no dissipation, 0.005 s: the share does
    +0.147 J/m of work; ``unaccounted`` is -6.3e-3 J/m at C_u = 0.02 and -2.46e-2 at 0.04
    (a factor 3.9 per doubling of the step: the leapfrog's dt^2; without the booking it
    would be +0.141, 96 % of the booked work, at both). Bounds: |unaccounted| < 10 % of
    the booked work at C_u = 0.02 (measured 4.3 %, margin 2.3) and a rise by 3 to 5.5
    from C_u = 0.02 to 0.04 (dt^2: 4)."""
    out = []
    for cu in (0.02, 0.04):
        sim = build_simulation(summation_cluster(cu))
        sim.initialise()
        sim.advance_to(T_END)
        out.append(sim.energy())
    e, e2 = out
    assert e["work_pair_form"] > 0.1  # J/m: it does work here
    assert e["work_dissipation"] == 0.0 and e["work_bottom_excess"] == 0.0 and e["work_gate_removal"] == 0.0
    assert abs(e["unaccounted"]) < 0.1 * abs(e["work_pair_form"])
    assert 3.0 < abs(e2["unaccounted"]) / abs(e["unaccounted"]) < 5.5


def test_no_pair_form_share_with_continuity():
    """The share is compiled in only where it is the gradient's complement (density
    summation, analytic derivative; effects/pressure.books_pair_form): with continuity
    (the internal energy pays for (11) itself) no field is allocated and nothing booked."""
    sim = build_simulation(budget_scene(courant=0.08))
    assert sim.a_pform.size == 0
    sim.initialise()
    sim.advance_to(0.001)
    assert sim.energy()["work_pair_form"] == 0.0


# ------------------------------------------------ the wall sites (option mirror_walls.wall_sites)
@pytest.mark.parametrize("continuity", [False, True])
def test_wall_sites_work_matches_reference(continuity):
    """The compiled share ``a_sites`` (effects/mirror_walls.wall_sites_work) after 60 steps
    of the paper's column jittered by 0.3 d (so the densities and pressures differ from
    grain to grain and the sites' grains move), neighbour skin 0.2 d, against its plain
    reference from the placement rule (above): to round-off, 1e-12 of the largest share
    (measured 3e-16 of it; room for another platform's summation order)."""
    from sph_service.testing.reference import wall_sites_work_reference
    from tests._scenes import sim_of

    extra = {"integrator__density": "continuity"} if continuity else {}
    sim = sim_of("paper_hydrostatic", **extra, mirror_walls__wall_sites=True, geometry__jitter=0.3)
    sim.set_neighbour_skin(0.2 * D)
    sim.advance_to(1.0, max_steps=60)
    st = sim_stepper()
    h, m, d = (float(sim.params[k]) for k in (st.P_H, st.P_MASS, st.P_D))
    ref = wall_sites_work_reference(sim.x.astype(float), sim.rho.astype(float), sim.p.astype(float), sim.walls, m, h,
                                    sim.spec.kernel, sim.spec.derivative, d / h, d, continuity)  # fmt: skip
    assert (np.abs(ref).sum(axis=1) > 0).sum() >= 10  # the sites' grains and their neighbours
    np.testing.assert_allclose(sim.a_sites, ref, rtol=0, atol=1e-12 * np.abs(ref).max())
    assert sim.energy()["work_wall_sites"] != 0.0


def sim_stepper():
    from sph_service.engine import stepper as st

    return st


def sites_piston(courant, density="continuity", u_wall=0.5):
    """piston_run's 4 x 4 column (no gravity, no floor, analytic derivative, mu = 0.5) with
    the option wall_sites: the grains one spacing from a wall get a site on the wall line
    (one beside every other layer at each wall), and the left wall moves in at ``u_wall``
    [m/s] for 0.004 s. Returns the energy budget at the end [J/m]."""
    sim = build_simulation(budget_scene(mu=0.5, kind="column", n=4, courant=courant, density=density, wall_sites=True))
    sim.set_wall_velocity("left", u_wall)
    sim.initialise()
    sim.advance_to(0.004)
    return sim.energy()


@pytest.mark.parametrize("density", ["continuity", "summation"])
def test_the_wall_sites_work_is_booked(density):
    """A site pushes the grains around it and nothing pushes back, and it moves with its
    grain's tangential velocity and the wall's normal one: its work beyond the gradient of
    the internal energy is booked as ``work_wall_sites`` (effects/mirror_walls.py; the
    moving wall's part as a trapezoid beside ``work_walls``). On the piston with sites
    (sites_piston) the booked work is -0.27 J/m and the budget closes to 6.1e-5 J/m
    (continuity) / 5.5e-5 (summation) at C_u = 0.02, 4.7e-5 / 4.3e-5 of the work of
    dissipation, falling by 3.8 / 4.1 from C_u = 0.04 (the leapfrog's dt^2); measured,
    load 3.6-3.8. Bounds: the module's TOL = 1e-3 of the work of dissipation (margin 20:
    the issue's bound for every budget here, not a fit to this scene)
    and a fall by 3 to 5 per halving (as test_unaccounted_is_the_step_error). Without the
    booking the whole -0.27 J/m (200 x the bound) would stay unaccounted."""
    coarse, fine = sites_piston(0.04, density), sites_piston(0.02, density)
    assert fine["work_walls"] > 1.0  # J/m: the piston compressed the column
    assert abs(fine["work_wall_sites"]) > 100.0 * TOL * abs(fine["work_dissipation"])
    assert abs(fine["unaccounted"]) < TOL * abs(fine["work_dissipation"])
    assert 3.0 < abs(coarse["unaccounted"]) / abs(fine["unaccounted"]) < 5.0
