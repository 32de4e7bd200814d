"""The divergence detectors, each triggered by a constructed state: the error names the
detector, the step, the simulated time and the grain (Simulation.advance_to raises
DivergenceError).

Each test settles nothing: it takes the paper's column at t = 0 (forces evaluated on the
exact lattice), puts one grain into a state that must trip exactly one detector during
the next step, and checks what is reported. The step's length is known in advance,
dt = C_u d / (c_s + max |u|) (docs/model.md "Time integration"), so the reported time is
t0 + dt to round-off (rel 1e-12).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from sph_service.assembly import build_simulation
from sph_service.engine.simulation import DivergenceError
from sph_service.scene import load_scene

D, C_S, C_U = 0.016, 60.0, 0.2


def column(**overrides):
    sim = build_simulation(load_scene("paper_hydrostatic", overrides))
    sim.initialise()
    return sim


def row_of(sim, grain_id):
    return int(np.flatnonzero(sim.ids == grain_id)[0])


def next_dt(sim):
    vmax = float(np.sqrt((sim.v.astype(np.float64) ** 2).sum(axis=1)).max())
    return C_U * D / (C_S + vmax)


def diverge(sim, grain_id, message):
    t0, s0, dt = sim.time, sim.step, next_dt(sim)
    with pytest.raises(DivergenceError) as exc:
        sim.advance_to(t0 + 100 * dt)
    err = exc.value
    assert err.step == s0 + 1, "caught in the first step"
    assert err.time == pytest.approx(t0 + dt, rel=1e-12)  # round-off (t0 + dt summed once): measured 0
    assert err.particle == grain_id
    assert message in str(err) and f"grain {grain_id}" in str(err) and f"step {s0 + 1}" in str(err)
    assert sim.step == s0 + 1 and sim.time == pytest.approx(t0 + dt, rel=1e-12)
    return err


def test_through_a_wall():
    """Grain 10 (the lowest odd layer's first grain) moved to 0.1 d from the left wall and
    launched at it at 100 m/s: in one step it moves 0.2 d 100/160 = 0.125 d, across the wall."""
    sim = column()
    i = row_of(sim, 10)
    sim.x[i, 0] = 0.1 * D
    sim.v[i] = (-100.0, 0.0)
    assert 100.0 * next_dt(sim) > 0.1 * D
    diverge(sim, 10, "grain crossed a wall")


def test_out_of_domain():
    """The top grain 105 lifted to 1e-4 m under the domain's open top (0.5 m) at 10 m/s upward:
    it moves 10 dt = 4.6e-4 m and leaves; no wall stands there."""
    sim = column()
    i = row_of(sim, 105)
    sim.x[i, 1] = 0.5 - 1e-4
    sim.v[i] = (0.0, 10.0)
    diverge(sim, 105, "grain left the domain")


def test_non_finite_position():
    sim = column()
    i = row_of(sim, 55)
    sim.x[i, 0] = np.nan
    diverge(sim, 55, "non-finite position or velocity")


def test_density_bound():
    """Grain 55 (layer 5, mid-column) pushed up by 0.3 d towards its two upper neighbours
    (now at 0.755 d): by (10) its density is rho0 (1 + 2 W(0.755) h^2) = 1.33 rho0, each
    upper neighbour's 1.17 rho0 (one new contact), the others' rho0. With the bound at
    1.25 rho0 only grain 55 is beyond it."""
    sim = column(**{"limits.density_bound": 1.25})
    i = row_of(sim, 55)
    sim.x[i, 1] += 0.3 * D
    q = math.sqrt(0.25 + (math.sqrt(3) / 2 - 0.3) ** 2)
    w = (1 - q * q) ** 2 * (1 - (4 - 12 / math.pi) * q * q)  # W(q) h^2, docs/model.md (14), 2D
    assert 1 + w < 1.25 < 1 + 2 * w
    diverge(sim, 55, "density beyond the divergence bound")
