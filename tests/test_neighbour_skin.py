"""The neighbour list kept across steps within a skin (engine/neighbours.py): a run with
a skin computes the same flow as the per-step list (skin 0) up to round-off, and the
list is rebuilt exactly when a grain or a wall moved far enough."""

import numpy as np
import pytest

from ._scenes import sim_of

#: a small column collapsing (gate removed at 0.01 s, after a short relaxation): over
#: STEPS steps the grains fall and spread by about 2 d, walls and bottom on, through
#: some 30 rebuilds of the list at skin 0.2 d
FLOW = dict(geometry__layers=6, geometry__per_layer=7, geometry__jitter=0.15, geometry__channel_length=0.2,
            gate__open_time=0.01)
STEPS = 2000


def by_id(sim, name):
    out = np.empty_like(getattr(sim, name))
    out[sim.ids] = getattr(sim, name)
    return out


def flow_sim(skin_d):
    sim = sim_of("paper_collapse", **FLOW)
    sim.set_neighbour_skin(skin_d * sim.meta.grain_diameter)
    return sim


def test_skin_run_equals_per_step_run_to_round_off():
    """Skin 0.2 d against the per-step list (skin 0) over a collapse with large
    displacements. Both lists hold the same pairs within the support but sum them in
    another order (the walk order at the list's rebuild), so the runs differ by
    round-off, which the flow amplifies: measured, one ulp at step 1 (u: 4e-16 m/s,
    rho: 4.5e-13 kg/m^2), x within 2e-17 m up to step 400, then growing about 10x every
    250 steps to 7e-11 m (7e-10 of the positions) at step 2000. A pair missing from the
    list for one step would change u by ~1e-3 of its value at once. Bounds: 10 ulp of u
    and rho over the first 20 steps (re-measured 2026-12-18: 1 ulp of u, rho equal; a sum
    of ~10 neighbour terms in another order may differ by up to ~10 ulp), 1e-14 relative
    in x at step 400 (measured 1.9e-16, 1.5 ulp: the growth sets in about there, so this
    value moves by orders with the round-off of another platform), 1e-8 at 2000 (measured
    5.2e-10: amplified by the flow, it varies with platform and threads)."""
    ref, skin = flow_sim(0.0), flow_sim(0.2)
    x0 = ref.x.copy()  # (in id order before any step)
    for n in (1, 2, 5, 10, 20, 400, STEPS):
        ref.advance_to(1.0, max_steps=n - ref.step)
        skin.advance_to(1.0, max_steps=n - skin.step)
        assert ref.step == skin.step == n
        scale = np.abs(by_id(ref, "x")).max()
        dx = np.abs(by_id(ref, "x") - by_id(skin, "x")).max()
        if n <= 20:
            np.testing.assert_allclose(by_id(skin, "v"), by_id(ref, "v"), rtol=0, atol=10 * np.spacing(np.abs(ref.v).max()))
            np.testing.assert_allclose(by_id(skin, "rho"), by_id(ref, "rho"), rtol=10 * np.finfo(float).eps)
        elif n == 400:
            assert dx <= 1e-14 * scale, dx
    assert dx <= 1e-8 * scale, dx
    assert np.abs(by_id(ref, "x") - x0).max() > 1.5 * ref.meta.grain_diameter  # the grains moved by d's
    assert ref.list_rebuilds == STEPS + 1  # every step (and at t = 0)
    assert 10 < skin.list_rebuilds < STEPS // 20  # kept for many steps, rebuilt as the grains move


def test_rebuild_is_triggered_by_half_the_skin():
    """A grain moved by hand 0.4 skin keeps the list (forces equal a fresh list's to
    round-off, 1e-12 relative: a different summation order; measured 1.3e-16 of the
    largest force, room for another platform's order); moved 0.6 skin (more than
    skin / 2) it is rebuilt. A wall moved by 0.3 skin (twice that is more than skin / 2)
    rebuilds it too."""
    sim = flow_sim(0.2)
    skin = sim.neighbour_skin
    sim.initialise()
    assert sim.list_rebuilds == 1
    i = int(np.argmin(sim.x[:, 1]))  # a grain in the bottom layer, among neighbours
    sim.x[i, 0] += 0.4 * skin
    sim.refresh_forces()
    assert sim.list_rebuilds == 1
    fresh = flow_sim(0.0)
    fresh.x[:] = by_id(sim, "x")[fresh.ids]
    fresh.refresh_forces()
    np.testing.assert_allclose(by_id(sim, "a"), by_id(fresh, "a"), rtol=1e-12, atol=1e-12 * np.abs(fresh.a).max())
    sim.x[i, 0] += 0.2 * skin  # 0.6 skin in all
    sim.refresh_forces()
    assert sim.list_rebuilds == 2
    sim.walls[0, 1] -= 0.3 * skin  # the left wall, outwards
    sim.refresh_forces()
    assert sim.list_rebuilds == 3


def test_skin_is_validated():
    sim = sim_of("paper_collapse", **FLOW)
    with pytest.raises(ValueError, match="neighbour skin"):
        sim.set_neighbour_skin(-1.0)


def test_state_without_the_list_loads_with_a_new_list(tmp_path):
    """A version-4 state file (before the list was state) restores, and the run goes on
    with a list built at its next step: the same flow to round-off (bound as above at
    ~100 steps: 1e-14 relative in x; measured 0 (2026-12-18), the bound allows a rebuilt
    list that sums the pairs in another order)."""
    from sph_service.engine.simulation import LIST_STATE

    a = flow_sim(0.2)
    a.advance_to(1.0, max_steps=200)
    a.save(tmp_path / "s.npz")
    with np.load(tmp_path / "s.npz") as z:
        old = {k: z[k] for k in z.files if k not in LIST_STATE}
    old["version"] = np.array(4)
    np.savez(tmp_path / "v4.npz", **old)
    b = flow_sim(0.2)
    b.restore(tmp_path / "v4.npz")
    builds = b.list_rebuilds
    a.advance_to(1.0, max_steps=100)
    b.advance_to(1.0, max_steps=100)
    assert b.list_rebuilds > builds and a.step == b.step == 300
    scale = np.abs(a.x).max()
    assert np.abs(by_id(a, "x") - by_id(b, "x")).max() <= 1e-14 * scale
    old["version"] = np.array(3)  # acc[] without the bottom row's excess work: refused by its version
    np.savez(tmp_path / "v3.npz", **old)
    with pytest.raises(ValueError, match="state file version 3"):
        flow_sim(0.2).restore(tmp_path / "v3.npz")
