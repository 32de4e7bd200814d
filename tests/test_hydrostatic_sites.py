"""Option ``mirror_walls.wall_sites`` (engine/effects/mirror_walls.py, docs/hydrostatic.md
"Wall sites"): the lattice sites on a wall line that the mirror leaves empty.

The paper's column stands between walls through a column of lattice sites in every other
layer (x = 0: the even layers' sites, x = 10.5 d: the odd layers'). A mirror ghost of a
grain one spacing from the wall lies 2 d away, beyond the support, and the site between
them is its own image, so a grain beside it (the corner grain 9 at x = 10 d, layer 0)
has five of the lattice's six neighbours at r = d. The option puts a boundary particle
there; these tests check that it does exactly that (every wall grain below the top layer
then has six, and none comes closer than d) and that the compiled placement matches a
plain reference of the rule on a jittered, moving column.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from sph_service.engine.effects.mirror_walls import SITE_HI, SITE_LO, W_ACTIVE, W_AXIS, W_POS, W_VEL, W_YLOW
from tests._scenes import sim_of

D = 0.016
L = math.sqrt(3) / 2 * D
CONT = {"integrator__density": "continuity"}
RHO0_G = 2600.0 * 9.81  # rho0 g [Pa/m] of the paper's column


def points_of(sim):
    """Every point a grain can pair with: the grains, the bottom row, the boundary entries
    in use (the parked ones lie at the stepper's far point, out of every grain's reach)."""
    n_b = int(sim.status[3])
    ent = sim.bx[sim.n_fixed : n_b]
    return np.vstack([sim.x, sim.bx[: sim.n_fixed], ent[[in_use(sim, k) for k in range(sim.n_fixed, n_b)]]])


def in_use(sim, k):
    """Boundary entry k is placed (not parked: the stepper parks an entry 4 (H + skin) below
    the domain, every coordinate; a placed one is within 2 H of it)."""
    return bool(np.all(sim.bx[k] >= sim.dom_lo - 2.0 * D))


def lattice_neighbours(sim, tol=1e-9):
    """Per grain (by id): the number of points at r = d (to ``tol`` d) and the smallest r [d]."""
    pts = points_of(sim)
    r = np.sqrt(((sim.x[:, None, :] - pts[None, :, :]) ** 2).sum(-1)) / D
    r[np.arange(sim.n), np.arange(sim.n)] = np.inf  # itself
    count = np.empty(sim.n, dtype=int)
    closest = np.empty(sim.n)
    count[sim.ids] = (np.abs(r - 1.0) <= tol).sum(1)
    closest[sim.ids] = r.min(1)
    return count, closest


def test_wall_sites_complete_the_hexagonal_neighbourhood_of_the_wall_grains():
    """On the paper's lattice (at its first force evaluation): without the option grain 9
    (x = 10 d, layer 0) and every grain one spacing from a wall below the top layer miss
    one or two of their six lattice neighbours at r = d; with it, every grain below the top
    layer has all six and none is closer than d (the sites sit on lattice points). The
    expected counts are the hexagonal lattice's (6), not the code's output."""
    plain = sim_of("paper_hydrostatic", **CONT)
    sites = sim_of("paper_hydrostatic", **CONT, mirror_walls__wall_sites=True)
    for sim in (plain, sites):
        sim.initialise()
    x = np.empty((plain.n, 2))
    x[plain.ids] = plain.x
    below_top = x[:, 1] < x[:, 1].max() - 0.5 * L
    near_wall = (np.abs(x[:, 0]) <= 1.25 * D) | (np.abs(x[:, 0] - 10.5 * D) <= 1.25 * D)
    c_plain, _ = lattice_neighbours(plain)
    c_sites, closest = lattice_neighbours(sites)
    assert x[9] == pytest.approx([10 * D, L], abs=1e-12)  # round-off: measured 3e-17 m
    assert c_plain[9] == 5  # the site (10.5 d, 2 L) above it on the wall line is empty
    # the grains one spacing from a wall (their ghost beyond the support) lack one lattice
    # neighbour each side of the site column: all the wall grains below the top layer miss some
    assert np.all(c_plain[near_wall & below_top] < 6)
    assert np.all(c_sites[below_top] == 6)
    assert closest.min() >= 1.0 - 1e-9
    # away from the walls nothing changed
    assert np.array_equal(c_plain[~near_wall], c_sites[~near_wall])


def site_reference(x, v, walls, H, d):
    """The boundary entries the rule gives (mirror_walls module docstring), as a set of
    (grain row, wall, position, velocity) rounded to 1e-12 m: per active wall, a grain
    above its lower edge at s <= min(H, 3/4 d) has its mirror ghost (mirrored normal
    velocity), at 3/4 d < s <= 5/4 d its site (on the wall line, the wall's normal
    velocity, its own tangential one)."""
    out = set()
    for i in range(x.shape[0]):
        for w in range(walls.shape[0]):
            if walls[w, W_ACTIVE] == 0.0 or x[i, -1] < walls[w, W_YLOW]:
                continue
            ax, pos, uw = int(walls[w, W_AXIS]), walls[w, W_POS], walls[w, W_VEL]
            s = abs(x[i, ax] - pos)
            p, u = x[i].copy(), v[i].copy()
            if s <= H and s <= SITE_LO * d:
                p[ax], u[ax] = 2.0 * pos - x[i, ax], 2.0 * uw - v[i, ax]
            elif SITE_LO * d < s <= SITE_HI * d:
                p[ax], u[ax] = pos, uw
            else:
                continue
            out.add((i, w, *np.round(p / 1e-12).astype(np.int64), *np.round(u / 1e-12).astype(np.int64)))
    return out


def test_compiled_sites_match_the_reference_on_a_moving_column():
    """A jittered column (jitter 0.3 d) settling for 60 steps with the neighbour list's skin
    0.2 d, so that entries are made at rebuilds and moved in between: every boundary entry
    in use equals the reference's (same grain, wall, position and velocity to 1e-12), each
    carries its grain's density and pressure, and a grain has at most one entry per wall."""
    sim = sim_of("paper_hydrostatic", **CONT, mirror_walls__wall_sites=True, geometry__jitter=0.3)
    sim.set_neighbour_skin(0.2 * D)
    sim.advance_to(1.0, max_steps=60)
    sim.refresh_forces()  # the entries at the current velocities (a step leaves them at the half step's)
    n_b = int(sim.status[3])
    H = float(sim.params[sim_params_support()])
    ent = range(sim.n_fixed, n_b)
    got = set()
    for k in ent:
        if in_use(sim, k):
            i = int(sim.bsrc[k])
            got.add((i, int(sim.bwall[k]), *np.round(sim.bx[k] / 1e-12).astype(np.int64),
                     *np.round(sim.bv[k] / 1e-12).astype(np.int64)))  # fmt: skip
            assert sim.brho[k] == sim.rho[i] and sim.bp[k] == sim.p[i]
    want = site_reference(sim.x, sim.v, sim.walls, H, D)
    assert got - want == set() and want - got == set()
    sites = [e for e in want if abs(e[2] * 1e-12 - sim.walls[e[1], W_POS]) < 1e-9]
    # both branches exercised (on the lattice: 11 sites, one beside every other layer, and 11 ghosts)
    assert len(sites) >= 5 and len(want) - len(sites) >= 5
    pairs = [(int(sim.bsrc[k]), int(sim.bwall[k])) for k in ent]
    assert len(pairs) == len(set(pairs))


def sim_params_support():
    from sph_service.engine import stepper as st

    return st.P_SUPPORT


def test_wall_sites_refused_for_a_wide_support_and_with_a_gate():
    """A support beyond 3/2 d would need the ghost of a grain that has a site, a gate's
    removal books only its ghosts, and the sites' booking needs a free booked share: all
    refused by name."""
    with pytest.raises(ValueError, match="mirror_walls.wall_sites: needs a support"):
        sim_of("paper_hydrostatic", mirror_walls__wall_sites=True, kernel__kind="wendland_c2",
               kernel__smoothing_scale=1.3)  # fmt: skip
    with pytest.raises(ValueError, match="mirror_walls.wall_sites: for a column at rest, not with effect 'gate'"):
        sim_of("paper_collapse", mirror_walls__wall_sites=True)
    # the kicks book at most six force shares (layout.MAX_BOOKS): with six taken, a_sites is not
    # allocated (the scene still builds without the option) and the option is refused
    full = dict(effects=["gravity", "pressure", "dissipation", "friction", "mirror_walls", "bottom_particles",
                         "relaxation", "wall_correction"], friction__coefficient=0.5, kernel__derivative="analytic")
    from sph_service.assembly.builder import spec_for
    from sph_service.engine.layout import booked_shares
    from tests._scenes import scene

    assert len(booked_shares(spec_for(scene("paper_hydrostatic_wc", **full)))) == 6
    with pytest.raises(ValueError, match="mirror_walls.wall_sites: its energy booking .* needs a free slot"):
        sim_of("paper_hydrostatic_wc", **full, mirror_walls__wall_sites=True)


def pair_push(sim, p_of, i):
    """sum_j (P_i + P_j) (x_i - x_j) / d over the points at r = d from grain row i: the
    pressure force (11) on i up to the common factor m |dW/dr(d)| / rho^2 (every pair of the
    lattice is at r = d, so every pair has the same kernel factor). ``p_of(y)`` gives a
    point's pressure from its height; a ghost or site takes its grain's (the same height)."""
    n_b = int(sim.status[3])
    pts = [(sim.x[j], p_of(sim.x[j, 1])) for j in range(sim.n) if j != i]
    pts += [(sim.bx[k], p_of(0.0)) for k in range(sim.n_fixed)]
    pts += [(sim.bx[k], p_of(sim.x[int(sim.bsrc[k]), 1])) for k in range(sim.n_fixed, n_b) if in_use(sim, k)]
    out = np.zeros(2)
    pi = p_of(sim.x[i, 1])
    for xj, pj in pts:
        e = (sim.x[i] - xj) / D
        if abs(np.hypot(*e) - 1.0) <= 1e-9:
            out += (pi + pj) * e
    return out


def test_with_wall_sites_the_corner_grain_balances_like_an_interior_grain():
    """docs/hydrostatic.md, "Wall sites", the derivation: in a linear hydrostatic field P(y)
    = rho0 g (y_s - y) on the lattice, the pair pushes on the corner grain 9 (x = 10 d,
    layer 0) sum to those on an interior grain of its layer (grain 4, x = 5 d) with the
    wall sites (to round-off, 1e-9 of P(0); measured 1.2e-14 of it: room for another
    platform's summation order); without them they differ by exactly the missing
    pair's push (P_9 + P_19)(1/2, sqrt 3 / 2): up and into the wall, the push that lifts
    grain 9 off its bottom particles (f = 0.55 of the time instead of 1)."""
    y_s = 11.5 * L

    def p_of(y):
        return RHO0_G * (y_s - y)

    out = {}
    for on in (False, True):
        sim = sim_of("paper_hydrostatic", mirror_walls__wall_sites=on)
        sim.initialise()
        row = {int(sim.ids[r]): r for r in range(sim.n)}
        out[on] = (pair_push(sim, p_of, row[9]), pair_push(sim, p_of, row[4]), sim.x[row[19], 1])
    tol = 1e-9 * p_of(0.0)
    push9, push4, _ = out[True]
    assert push9 == pytest.approx(push4, abs=tol)
    assert push4[0] == pytest.approx(0.0, abs=tol) and push4[1] == pytest.approx(math.sqrt(3) * 2 * RHO0_G * L, rel=1e-9)
    push9, push4, y19 = out[False]
    missing = (p_of(L) + p_of(y19)) * np.array([0.5, math.sqrt(3) / 2])
    assert push9 - push4 == pytest.approx(missing, abs=tol)


def test_a_saved_column_with_wall_sites_continues_bit_for_bit(tmp_path):
    """The sites' booked share a_sites (effects/mirror_walls.py) is state: the first kick
    after a restore books it as the uninterrupted run does, so positions, velocities,
    densities and every energy accumulator (work_wall_sites included) agree bit for bit."""
    kw = dict(mirror_walls__wall_sites=True, geometry__jitter=0.3)
    a = sim_of("paper_hydrostatic", **kw)
    a.advance_to(1.0, max_steps=40)
    a.save(tmp_path / "s.npz")
    a.advance_to(1.0, max_steps=40)
    b = sim_of("paper_hydrostatic", **kw)
    b.restore(tmp_path / "s.npz")
    b.advance_to(1.0, max_steps=40)
    assert a.step == b.step == 80
    assert a.energy()["work_wall_sites"] != 0.0
    for k in ("x", "v", "rho", "p", "acc", "a_sites"):
        np.testing.assert_array_equal(getattr(a, k), getattr(b, k))
