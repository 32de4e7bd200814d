"""The energy budget adds up with the contact effects (issue 12): the closed, gravity-free
cluster of tests/test_energy_budget.py (its docstring: set-up and tolerance) with rotation,
the tangential spring, rolling resistance and the restitution dashpot, each turned on by
its parameter; their works are booked by the contact pass.
"""

from __future__ import annotations

import numpy as np

from sph_service.assembly import build_simulation
from sph_service.scene import load_scene
from tests._budget import D, RHO0, T_END


def contact_budget_scene(*, mu_f=0.0, mu_r=0.0, e=1.0, courant=0.02):
    """The same cluster with the contact effects (one more specialisation); a term is
    off by its parameter (mu_f = 0, mu_r = 0, e = 1). Spins start random so that the
    rolling springs load."""
    return load_scene({
        "name": "budget_contact", "dimension": 2, "end_time": 1.0,
        "effects": ["pressure", "rotation", "tangential_spring", "rolling_resistance", "restitution", "mirror_walls"],
        "material": {"grain_diameter": D, "density": RHO0, "sound_speed": 60.0},
        "kernel": {"kind": "composite", "derivative": "analytic"},
        "integrator": {"courant": courant, "density": "continuity"},
        "geometry": {"kind": "cluster", "layers": 7, "per_layer": 7, "compression": 0.03, "jitter": 0.05, "seed": 2},
        "contact": {"friction_coefficient": mu_f, "rolling_coefficient": mu_r, "restitution": e},
        "mirror_walls": {},
    })  # fmt: skip


def run_contact(scene, t_end=T_END):
    sim = build_simulation(scene)
    sim.omega[:] = np.random.default_rng(3).normal(0.0, 50.0, sim.omega.shape)
    sim.initialise()
    e0 = sim.energy()
    sim.advance_to(t_end)
    return sim, e0, sim.energy()


#: the contact laws' works are booked in the pass from the force-time velocities
#: (f_t.v_t dt + the change of the stored energy), not from the kicks' mean velocities:
#: their difference is part of ``unaccounted``: measured at C_u = 0.02, 1.0e-2 of the
#: tangential work, 7.7e-3 of tangential + rolling (and 7e-5 of E0 with the contact terms
#: off; re-measured 2026-12-18: 1.006e-2, 7.7e-3). The dashpot's work is booked at the
#: pair's predicted end-of-step rate, which leaves out the other contacts' dashpots of
#: the step: -3.0e-3 of its work at C_u = 0.02, -1.6e-3 at 0.01 (first order; with the
#: half-step rate before 2026-12-18: 1.5e-3). The bound is 2x the largest (the tangential
#: law's); the dashpot's test has its own, 1e-2 (3.3x its 3.0e-3). The stored spring energy (``contact_spring``, a potential
#: term of the total) is below this resolution here (0.24 J of 58 J at 2 ms, against a
#: 0.27 J booking error): no test of its own yet
CONTACT_TOL = 2e-2
DASHPOT_TOL = 1e-2


def test_budget_closes_with_tangential_springs():
    """The booking of the tangential law's dissipation (and the stored spring energy as
    a potential term): without it the whole work would be unaccounted."""
    sim, e0, e = run_contact(contact_budget_scene(mu_f=0.5))
    assert e["work_tangential"] < -0.05 * e0["total"]
    assert e["work_rolling"] == 0.0 and e["work_dashpot"] == 0.0
    assert abs(e["unaccounted"]) < CONTACT_TOL * abs(e["work_tangential"])


def test_budget_closes_with_rolling_resistance():
    sim, e0, e = run_contact(contact_budget_scene(mu_f=0.5, mu_r=0.3))
    assert e["work_rolling"] < -1e-3 * e0["total"]
    assert abs(e["unaccounted"]) < CONTACT_TOL * abs(e["work_tangential"] + e["work_rolling"])
    # measured 4.9e-2 (the tangential law's booking error, above, against the smaller
    # rolling work); without the rolling booking it would be 1.0 of it
    assert abs(e["unaccounted"]) < 0.15 * abs(e["work_rolling"])


def test_budget_closes_with_the_dashpot():
    sim, e0, e = run_contact(contact_budget_scene(e=0.5))
    assert e["work_dashpot"] < -0.05 * e0["total"]
    assert e["work_tangential"] == 0.0 and e["work_rolling"] == 0.0
    assert abs(e["unaccounted"]) < DASHPOT_TOL * abs(e["work_dashpot"])
