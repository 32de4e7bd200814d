"""The friction effect (issue 8): reference, momentum, power, the tilted floor.

Two friction specialisations are compiled (composite derivative: the paper's column;
analytic: the collapse series), shared with tests/test_stability.py.
"""

import math

import numpy as np
import pytest

from sph_service.engine import stepper as st
from sph_service.testing.reference import forces_reference
from sph_service.engine.simulation import Meta, Simulation

from ._scenes import sim_of

FRICTION_EFFECTS = ["gravity", "pressure", "dissipation", "friction", "mirror_walls", "bottom_particles",
                    "gate", "relaxation"]  # fmt: skip


def friction_sim(deriv="composite", mu=0.5, mu_w=0.3, **over):
    """The paper's column with friction (small unless overridden)."""
    return sim_of("paper_collapse", effects=FRICTION_EFFECTS, kernel__derivative=deriv,
                  friction={"coefficient": mu, "wall_coefficient": mu_w}, **over)  # fmt: skip


SMALL = dict(geometry__layers=4, geometry__per_layer=5, geometry__jitter=0.15, geometry__channel_length=0.2)


@pytest.mark.parametrize("deriv", ["composite", "analytic"])
def test_friction_forces_match_reference(deriv):
    """Compiled force pass with friction = the O(N^2) reference, with grain, ghost and
    bottom-row pairs, a moving wall and sliding and sticking pairs (round-off: measured
    4e-16 and 3.7e-14 relative, 2026-12-18, against 1e-12 and 1e-9, the bounds of
    tests/test_engine.py's reference comparisons)."""
    sim = friction_sim(deriv, **SMALL)
    rng = np.random.default_rng(3)
    sim.v[:] = rng.normal(0.0, 0.3, sim.v.shape)
    sim.v[::3] *= 1e-4  # some pairs below the slip speed (the linear part of the law)
    sim.walls[sim.wall_index("right"), st.W_VEL] = -0.2
    sim.x[:] *= 0.98
    sim.initialise()
    rho, p, a = forces_reference(sim)
    np.testing.assert_allclose(sim.rho, rho, rtol=1e-12)
    np.testing.assert_allclose(sim.a, a, rtol=1e-9, atol=1e-9 * np.abs(a).max())
    assert np.abs(sim.a_fric).max() > 1e-2 * np.abs(a).max()  # friction is really there


def test_friction_coefficient_zero_is_frictionless_bit_for_bit():
    over = dict(SMALL, gate__open_time=0.0)
    a = friction_sim("composite", mu=0.0, mu_w=0.0, **over)
    b = sim_of("paper_collapse", **over)
    assert not b.spec.friction and b.a_fric.shape[0] == 0  # the effect's code is not compiled in
    for s in (a, b):
        s.advance_to(1.0, max_steps=200)
    np.testing.assert_array_equal(a.x[np.argsort(a.ids)], b.x[np.argsort(b.ids)])
    assert a.energy()["work_friction"] == 0.0 and b.energy()["work_friction"] == 0.0


def free_cluster(deriv="composite"):
    """The column lifted off the floor and away from the walls, gravity off, random
    velocities: only grain-grain pairs, so momentum is conserved."""
    sim = friction_sim(deriv, mu=0.8, geometry__jitter=0.1, geometry__layers=6, geometry__per_layer=6)
    sim.x[:, 0] += 0.3
    sim.x[:, 1] += 0.3
    sim.x[:] = sim.x.mean(0) + 0.97 * (sim.x - sim.x.mean(0))
    sim.set_gravity([0.0, 0.0])
    sim.params[st.P_RELAX_UNTIL] = -1.0
    sim.v[:] = np.random.default_rng(5).normal(0.0, 0.3, sim.v.shape)
    return sim


def test_friction_pair_forces_antisymmetric_momentum_conserved():
    sim = free_cluster()
    m = sim.params[st.P_MASS]
    p0 = m * sim.v.sum(0)
    sim.initialise()
    scale = m * np.abs(sim.a_fric).sum()
    assert scale > 0.0
    assert np.abs(m * sim.a_fric.sum(0)).max() < 1e-12 * scale  # sum of friction forces: zero (measured 1.3e-17)
    sim.advance_to(1.0, max_steps=400)
    assert sim.status[3] == sim.n_fixed  # no mirror ghost at the end (and none in reach of the bottom)
    np.testing.assert_allclose(m * sim.v.sum(0), p0, atol=1e-12 * m * sim.n)  # round-off: measured 3.6e-4 of the bound


def friction_power(sim, dt):
    """Power [W] of the friction forces of the last force evaluation, with the velocities
    they were computed from: u^(n+1/2) = u^(n+1) - a dt/2 (no relaxation, static walls)."""
    m = sim.params[st.P_MASS]
    v_half = sim.v - 0.5 * dt * sim.a
    return m * float((sim.a_fric * v_half).sum())


@pytest.mark.parametrize("case", ["free_cluster", "collapse"])
def test_friction_power_never_positive_at_any_step(case):
    """At every step the friction power P_f = sum_i m a_f,i . u_i is <= 0 (it would be
    positive for a sign error, a non-antisymmetric pair force, or a wall pair using the
    ghost's velocity), and so is each step's booked friction work."""
    if case == "free_cluster":
        sim = free_cluster()
    else:
        sim = friction_sim("composite", mu=0.5, mu_w=0.5, gate__open_time=0.0, geometry__jitter=0.05)
        sim.params[st.P_RELAX_UNTIL] = -1.0
    sim.initialise()
    worst = 0.0
    booked = []
    for _ in range(600):
        t0, w0 = sim.time, sim.acc[st.ACC_FRICTION]
        sim.advance_to(1e3, max_steps=1)
        pw = friction_power(sim, sim.time - t0)
        scale = sim.params[st.P_MASS] * float(np.abs(sim.a_fric * sim.v).sum())
        worst = max(worst, pw / max(scale, 1e-300))
        booked.append(sim.acc[st.ACC_FRICTION] - w0)
    assert worst <= 1e-12
    assert max(booked) <= 0.0
    assert sim.acc[st.ACC_FRICTION] < 0.0


# ---------------------------------------------------------------- the tilted floor
def grain_on_flat_floor(mu_w, deriv="analytic"):
    """One grain on a horizontal mirror wall (a flat floor: the only pair is the grain
    with its own ghost, along the vertical, so the floor's normal force is that pair's
    pressure force and nothing else). The bottom row is not flat at the grain scale:
    a grain there sits in the hollow between two bottom particles, whose contact
    normals lean 30 degrees, so its geometry adds resistance (docs/friction.md)."""
    ref = friction_sim(deriv, mu=mu_w, mu_w=mu_w)  # for spec and params
    d = ref.params[st.P_D]
    params = ref.params.copy()
    params[st.P_GATE_INDEX] = -1
    params[st.P_RELAX_UNTIL] = 0.2  # settled at rest when gravity tilts (tilt() below)
    params[st.P_MU] = 0.5
    walls = np.array([[1.0, 0.0, 0.0, -1e300, 1.0]])  # axis y, at y = 0, at rest
    meta = Meta(name="tilt", dim=2, grain_diameter=d, gravity=np.array([0.0, -9.81]), wall_names=("floor",),
                gate_index=-1, pipeline=ref.meta.pipeline)  # fmt: skip
    x = np.array([[0.0, 0.49 * d]])  # near the rest height (ghost at 0.98 d)
    return Simulation(ref.spec, params, meta, x, np.zeros((1, 2)), walls, np.zeros((0, 2)), np.zeros(1),
                      np.ones(1, dtype=np.int64), np.array([-1.0, 0.0]), np.array([1.0, 0.5]), np.float64)  # fmt: skip


def tilt(sim, theta_deg, duration=0.25, samples=25):
    """Settle under the normal part of tilted gravity, g cos theta (so that the normal
    load does not change, and the grain does not hop, when the tangential part is
    switched on), then tilt; return times, x-velocities, normal accelerations."""
    th = math.radians(theta_deg)
    sim.set_gravity([0.0, -9.81 * math.cos(th)])
    sim.refresh_forces()
    sim.advance_to(0.2)
    sim.set_gravity([9.81 * math.sin(th), -9.81 * math.cos(th)])
    sim.refresh_forces()
    t0 = sim.time
    ts, vs, an = [], [], []
    for k in range(1, samples + 1):
        sim.advance_to(t0 + duration * k / samples)
        ts.append(sim.time - t0)
        vs.append(float(sim.v[0, 0]))
        an.append(float(sim.a_bnd[0, 1]))
    return np.array(ts), np.array(vs), np.array(an)


MU_TILT = 0.4  # tan(21.8 deg)
LATE = 0.05  # [s] after the tilt: past the linear part of the law


def creep_speed(theta, mu, sim):
    """Below the friction angle the law is a drag: u = (tan theta / mu) u_reg."""
    p = sim.params
    a_n = 9.81 * math.cos(theta)
    u_reg = max(p[st.P_SLIP_SPEED], st.FRICTION_STIFF_GUARD * mu * a_n * p[st.P_CU] * p[st.P_D] / p[st.P_C])
    return math.tan(theta) / mu * u_reg


@pytest.mark.parametrize("theta", [10.0, 20.0])
def test_tilted_floor_below_friction_angle_stays_at_rest(theta):
    """tan theta < mu_w: the grain sticks; it creeps at the regularised law's drag speed
    (about 1 mm/s), where sliding would reach ~0.1 m/s in 0.3 s. Measured: the creep
    speed equals the law's to 1.2e-15 (relative); bound 1e-9, room for another
    platform's round-off in the steady state. It moves 0.14 / 0.27 mm in the 0.25 s
    (10 / 20 deg); bound 1 mm, about 4x: the creep distance grows with the slope."""
    sim = grain_on_flat_floor(MU_TILT)
    ts, vs, _ = tilt(sim, theta)
    creep = creep_speed(math.radians(theta), MU_TILT, sim)
    assert creep < 1.5e-3
    np.testing.assert_allclose(vs[ts > LATE], creep, rtol=1e-9)
    assert abs(sim.x[0, 0]) < 1e-3


@pytest.mark.parametrize("theta", [25.0, 35.0])
def test_tilted_floor_above_friction_angle_slides_at_coulomb_acceleration(theta):
    """a = g (sin theta - mu_w cos theta); the floor's normal force (the ghost pair's
    pressure force) is m g cos theta. Measured to 8e-13 and 1.2e-13 (relative); bound
    1e-9, room for another platform's round-off in the fit over the samples."""
    sim = grain_on_flat_floor(MU_TILT)
    ts, vs, an = tilt(sim, theta)
    th = math.radians(theta)
    expect = 9.81 * (math.sin(th) - MU_TILT * math.cos(th))
    sel = ts > LATE
    acc = np.polyfit(ts[sel], vs[sel], 1)[0]
    assert acc == pytest.approx(expect, rel=1e-9)
    assert np.mean(an[sel]) == pytest.approx(9.81 * math.cos(th), rel=1e-9)
