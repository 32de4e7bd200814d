"""The energy budget adds up with the contact effects in 3D: test_energy_budget_contact's
closed, gravity-free cluster (its scene, its runs) as 64 spheres (4 x 4 body-centred
layers), each law turned on by its parameter; their works booked by the contact pass.

Measured 2026-12-18 (deterministic numbers), unaccounted against the booked work at
C_u = 0.02: tangential -6.9e-3 (2D -1.0e-2), tangential + rolling -5.1e-3 (2D 7.7e-3;
against the rolling work alone -5.1e-2, 2D 4.9e-2), dashpot -6.1e-3 (2D -3.0e-3; with
the dashpot at the half-step rate, before: 7.5e-3, 2D 1.5e-3). All three are the in-pass
booking's error (the laws' works from the force-time velocities, not the kicks'; the
dashpot's from the pair's predicted end-of-step rate, which leaves out the other
contacts' dashpots): first order in dt, halved at C_u = 0.01 (3.7e-3, -3.8e-3, -3.2e-3;
2D likewise). The bounds: the 2D tests' 2e-2 (2.9x, 3.9x, 3.3x the 3D values) and 0.15
for the rolling share (3x); the dashpot's first order is tested as a ratio (measured 0.52).
"""

from __future__ import annotations

from sph_service.scene import load_scene

from .test_energy_budget_contact import CONTACT_TOL, contact_budget_scene, run_contact


def budget_scene_3d(**kw):
    """contact_budget_scene's cluster in 3D: 4 x 4 grains a layer, 4 layers (64 spheres)."""
    data = {k: v for k, v in contact_budget_scene(**kw).model_dump().items() if v is not None}
    data["dimension"] = 3
    data["geometry"].update(layers=4, per_layer=4)
    return load_scene(data)


def test_3d_budget_closes_with_tangential_springs():
    sim, e0, e = run_contact(budget_scene_3d(mu_f=0.5))
    assert sim.dim == 3 and sim.n == 64 and sim.omega.shape == (64, 3)
    assert e["work_tangential"] < -0.05 * e0["total"]  # measured -0.23
    assert e["work_rolling"] == 0.0 and e["work_dashpot"] == 0.0
    assert abs(e["unaccounted"]) < CONTACT_TOL * abs(e["work_tangential"])


def test_3d_budget_closes_with_rolling_resistance():
    sim, e0, e = run_contact(budget_scene_3d(mu_f=0.5, mu_r=0.3))
    assert e["work_rolling"] < -1e-3 * e0["total"]  # measured -0.026
    assert abs(e["unaccounted"]) < CONTACT_TOL * abs(e["work_tangential"] + e["work_rolling"])
    assert abs(e["unaccounted"]) < 0.15 * abs(e["work_rolling"])


def test_3d_budget_closes_with_the_dashpot_to_first_order_in_dt():
    """At C_u = 0.02 within 2e-2 of the dashpot's work (measured -6.1e-3); at C_u = 0.01
    the error halves (ratio 0.5 +- 0.15, measured 0.52): the booking's first-order error,
    not a missing term (which would not shrink with dt)."""
    ratio = []
    for courant in (0.02, 0.01):
        sim, e0, e = run_contact(budget_scene_3d(e=0.5, courant=courant))
        assert e["work_dashpot"] < -0.05 * e0["total"]  # measured -0.66
        assert e["work_tangential"] == 0.0 and e["work_rolling"] == 0.0
        assert abs(e["unaccounted"]) < CONTACT_TOL * abs(e["work_dashpot"])
        ratio.append(e["unaccounted"] / e["work_dashpot"])
    assert 0.35 < ratio[1] / ratio[0] < 0.65, ratio
