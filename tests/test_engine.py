"""The compiled engine against its plain reference, and its invariants."""

import math

from pathlib import Path

import numpy as np
import pytest

from sph_service.engine import stepper as st
from sph_service.engine.effects.mirror_walls import WALL_ROUND_OFF
from sph_service.engine.kernels import dense_packing_w
from sph_service.testing.reference import forces_reference, kdk_step_reference

from ._scenes import cluster, sim_of


def by_id(sim, arr):
    out = np.empty_like(arr)
    out[sim.ids] = arr
    return out


def randomise(sim, seed=0, speed=0.3):
    rng = np.random.default_rng(seed)
    sim.v[:] = rng.normal(0.0, speed, sim.v.shape)


#: the paper's collapse, small, with Wendland C2 at h = 1.3 d (about 20 neighbours)
WIDE = dict(geometry__layers=4, geometry__per_layer=5, geometry__jitter=0.15, geometry__channel_length=0.2,
            kernel__kind="wendland_c2", kernel__smoothing_scale=1.3)


@pytest.mark.parametrize(
    "name,overrides",
    [
        ("paper_collapse", dict(geometry__layers=4, geometry__per_layer=5, geometry__jitter=0.15,
                                geometry__channel_length=0.2)),
        ("paper_collapse", dict(geometry__layers=4, geometry__per_layer=5, geometry__jitter=0.15,
                                geometry__channel_length=0.2, kernel__derivative="analytic")),
        # one jostled layer on the bottom row: the fit through grains at nearly one
        # height, whose slope is scaled down (bottom.BOTTOM_FIT_SPREAD)
        ("paper_collapse", dict(geometry__layers=1, geometry__per_layer=5, geometry__jitter=0.15,
                                geometry__channel_length=0.2)),
        ("column_1d", dict(geometry__layers=8, geometry__jitter=0.2)),
        # a wide kernel (support 2h): the density pass keeps each pair's (dW/dr)/r for
        # the force pass (stepper.stores_pair_gradients)
        ("paper_collapse", WIDE),
        ("collapse_3d", dict(geometry__layers=3, geometry__per_layer=3, geometry__jitter=0.15)),
    ],
)
def test_forces_match_reference(name, overrides):
    """Density, pressure and acceleration equal the O(N^2) reference (round-off: measured
    6e-16, 1.7e-13 and 1.5e-13 relative over the six scenes, 2026-12-18, against 1e-12 and
    1e-9: room for another platform's summation order and for pressures that are small
    differences rho - rho0)."""
    sim = sim_of(name, **overrides)
    randomise(sim)
    x0 = sim.x.copy()
    sim.x[:] = x0 * (1 - 0.02)  # compress a little so that pressures are non-zero
    sim.initialise()
    rho, p, a = forces_reference(sim)
    assert p.max() > 0.0
    np.testing.assert_allclose(sim.rho, rho, rtol=1e-12)
    np.testing.assert_allclose(sim.p, p, rtol=1e-9, atol=1e-9 * p.max())
    np.testing.assert_allclose(sim.a, a, rtol=1e-9, atol=1e-9 * np.abs(a).max())


def test_one_step_matches_reference():
    sim = sim_of("paper_collapse", geometry__layers=4, geometry__per_layer=5, geometry__jitter=0.15,
                 geometry__channel_length=0.2)
    randomise(sim, seed=4)
    sim.initialise()
    x, v, rho, p, a, dt = kdk_step_reference(sim)
    ids0 = sim.ids.copy()
    sim.advance_to(1.0, max_steps=1)
    assert sim.step == 1
    assert sim.time == pytest.approx(dt, rel=1e-15)
    # compare in grain-id order (the engine reorders grains in memory); round-off: measured
    # 0 (x), 1.1e-14 (v), 3.4e-16 (rho) relative, 2026-12-18
    np.testing.assert_allclose(by_id(sim, sim.x), by_id_ref(ids0, x), rtol=1e-13)
    np.testing.assert_allclose(by_id(sim, sim.v), by_id_ref(ids0, v), rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(by_id(sim, sim.rho), by_id_ref(ids0, rho), rtol=1e-12)


@pytest.mark.parametrize("start", ["inside", "on_wall"])
def test_round_off_wall_crossing_is_reflected_as_the_reference(start):
    """A grain that crosses a wall at rest by round-off (1e-13 m, against the bound
    WALL_ROUND_OFF d = 1.6e-11 m) is put at its mirror image with its normal velocity
    reversed, not stopped: the step equals the reference's (kdk_step_reference), and the
    grain is inside the wall. "on_wall": it lay exactly on the wall (x = 0), so no sign
    change marks the crossing, only the domain. Without the reflection both stop the run
    ("grain crossed a wall", "grain left the domain": test_divergence.py). Round-off against
    the reference, measured 2026-12-18: 0 in x, 5.3e-16 m/s in v (the grain's u_x is 2.9 m/s
    after the step: its coincident ghost pushes it in); the bounds, 1e-13 relative in x and
    1e-13 m/s + 1e-12 relative in v, are far below the 7.6e-9 m/s that a reflection without
    the reversed normal velocity would leave."""
    sim = sim_of("paper_collapse", geometry__layers=4, geometry__per_layer=5, geometry__channel_length=0.2)
    sim.initialise()
    i = int(np.argmin(sim.x[:, 0]))  # a grain of the first column, next to the left wall (x = 0)
    wall = sim.walls[sim.wall_index("left")]
    assert wall[st.W_POS] == 0.0 and sim.dom_lo[0] == 0.0
    x0 = 1e-13 if start == "inside" else 0.0
    sim.x[i, 0] = x0
    prm = sim.params
    dt = prm[st.P_CU] * prm[st.P_D] / (prm[st.P_C] + np.sqrt((sim.v**2).sum(1)).max())
    # the drift's velocity after the first half kick: to 1e-13 m beyond the wall
    sim.v[i, 0] = -(x0 + 1e-13) / dt - 0.5 * dt * sim.a[i, 0]
    assert WALL_ROUND_OFF * prm[st.P_D] > 1e-12
    x, v, rho, p, a, dt_ref = kdk_step_reference(sim)
    assert x[i, 0] > 0.0 and x[i, 0] < 1e-12  # the reference reflected it
    ids0 = sim.ids.copy()
    gid = ids0[i]
    sim.advance_to(1.0, max_steps=1)
    assert sim.step == 1 and dt == pytest.approx(dt_ref, rel=1e-15)
    np.testing.assert_allclose(by_id(sim, sim.x), by_id_ref(ids0, x), rtol=1e-13, atol=1e-20)
    np.testing.assert_allclose(by_id(sim, sim.v), by_id_ref(ids0, v), rtol=1e-12, atol=1e-13)
    assert by_id(sim, sim.x)[gid, 0] > 0.0


def by_id_ref(ids, arr):
    out = np.empty_like(arr)
    out[ids] = arr
    return out


def test_momentum_conserved_isolated_cluster():
    """Pairwise antisymmetric forces: total momentum constant to round-off (measured
    8.8e-17 of the scale after 500 steps, 2026-12-18; bound 1e-12)."""
    sim = cluster(effects=("pressure", "dissipation"), compression=0.05, jitter=0.1)
    randomise(sim, seed=1, speed=0.2)
    m = sim.params[st.P_MASS]
    p0 = m * sim.v.sum(axis=0)
    sim.advance_to(1.0, max_steps=500)
    p1 = m * sim.v.sum(axis=0)
    scale = m * np.abs(sim.v).sum()
    assert np.abs(p1 - p0).max() < 1e-12 * scale


def test_coincident_grains_are_separated_without_nan():
    sim = cluster(compression=0.0, jitter=0.0, geometry={"coincident_pairs": 2})
    sim.advance_to(1.0, max_steps=300)
    assert np.all(np.isfinite(sim.x)) and np.all(np.isfinite(sim.v))
    d2 = ((sim.x[:, None, :] - sim.x[None, :, :]) ** 2).sum(-1) + np.eye(sim.n)
    assert d2.min() > 0.0


def test_wide_kernel_coincident_grains_match_reference():
    """Coincident grains with a wide kernel (the force pass takes dW/dr of a coincident
    pair from the density pass, not (dW/dr)/r): finite, and equal to the reference.
    Wendland's dW/dr is 0 at r = 0, so such a pair only separates through its
    other neighbours. (Round-off: measured 3.4e-16 and 3.7e-13 relative, 2026-12-18.)"""
    sim = cluster(compression=0.03, jitter=0.0, derivative="analytic", geometry={"coincident_pairs": 2},
                  kernel={"kind": "wendland_c2", "smoothing_scale": 1.3})  # fmt: skip
    randomise(sim, seed=5)
    sim.initialise()
    rho, p, a = forces_reference(sim)
    assert np.all(np.isfinite(sim.a)) and p.max() > 0.0
    np.testing.assert_allclose(sim.rho, rho, rtol=1e-12)
    np.testing.assert_allclose(sim.a, a, rtol=1e-9, atol=1e-9 * np.abs(a).max())
    sim.advance_to(1.0, max_steps=100)
    assert np.all(np.isfinite(sim.x)) and np.all(np.isfinite(sim.v))


def _energy_drift(derivative, steps=5000):
    # the released cluster expands at a few m/s: a 12 m box keeps it inside for 5000 steps
    sim = cluster(derivative=derivative, box=12.0)
    sim.initialise()
    e0 = sim.energy()["total"]
    sim.advance_to(10.0, max_steps=steps)
    return (sim.energy()["total"] - e0) / e0


def test_energy_conserved_with_analytic_derivative():
    """Closed, gravity-free, undamped 7 x 7 cluster compressed 3 %, 5000 steps:
    |dE|/E0 < 1 % (the KDK step error). Measured -0.55 % (2026-12-17; docs/model.md's
    cluster: -0.1 %): the bound is 1.8x that."""
    assert abs(_energy_drift("analytic")) < 0.01


def test_composite_derivative_creates_energy():
    """Same cluster with the paper's composite derivative: energy grows. Measured +28 %
    on this cluster (2026-12-17; docs/model.md finding 2's: +138 %); the lower bound 20 %
    is 20 times the analytic derivative's bound above: energy created, not step error."""
    drift = _energy_drift("composite")
    assert drift > 0.2


def test_hexagonal_gradient_calibration_in_the_engine():
    """eq. (16)-(20) through the engine's own gradient sum: a linear pressure field
    P = rho0 g (Y - y) on a perfect hexagonal packing (contacts at r = d) gives, on
    interior grains, a pressure acceleration of 3 w(1) g = 1.02314 g (Delta = 0.023).
    Measured: 8e-13 relative from 3 w(1) (round-off, bound 1e-9); the mean 1.0231389, so
    1.1e-6 from the five-decimal 1.02314 (its rounding alone allows 5e-6; bound 1e-5)."""
    sim = cluster(compression=0.0, jitter=0.0, n=9)
    g, rho0 = 9.81, sim.params[st.P_RHO0]
    sim.params[st.P_FROZEN_DENSITY] = 1.0
    y = sim.x[:, 1]
    sim.rho[:] = rho0
    sim.p[:] = rho0 * g * (y.max() + 1.0 - y)
    sim.initialise()
    y = sim.x[:, 1]
    xc = sim.x[:, 0]
    d = sim.meta.grain_diameter
    interior = (y > y.min() + 1.5 * d) & (y < y.max() - 1.5 * d) & (xc > xc.min() + 1.5 * d) & (xc < xc.max() - 1.5 * d)
    assert interior.sum() >= 9
    ratio = sim.a[interior, 1] / g
    np.testing.assert_allclose(ratio, 3 * dense_packing_w(1.0), rtol=1e-9)
    assert ratio.mean() == pytest.approx(1.02314, abs=1e-5)


def test_relaxation_removes_kinetic_energy_only_while_on():
    sim = sim_of("paper_collapse", geometry__layers=3, geometry__per_layer=4, geometry__channel_length=0.2,
                 gate__open_time=0.01, relaxation__until=0.005)
    randomise(sim, seed=2, speed=0.1)
    sim.advance_to(0.004)
    removed = sim.energy()["removed_relaxation"]
    assert removed > 0.0
    sim.advance_to(0.006)  # relaxation is off from t = 0.005: nothing more is removed, exactly
    off = sim.energy()["removed_relaxation"]
    assert off >= removed  # (measured: +1.3 % between 0.004 and 0.005)
    sim.advance_to(0.02)
    assert sim.energy()["removed_relaxation"] == off


def test_gate_opens_and_column_spreads():
    sim = sim_of("paper_collapse_rest", geometry__layers=6, geometry__per_layer=4, geometry__channel_length=0.4,
                 gate__open_time=0.05)
    sim.advance_to(0.05 - 1e-9)
    assert not sim.gate_open
    x_before = sim.x[:, 0].max()
    sim.advance_to(0.3)
    assert sim.gate_open
    assert sim.x[:, 0].max() > x_before + 0.02


def test_no_grain_crosses_walls_or_bottom():
    sim = sim_of("paper_collapse", geometry__layers=5, geometry__per_layer=5, gate__open_time=0.02,
                 geometry__channel_length=0.3)
    sim.advance_to(0.4)
    assert sim.x[:, 0].min() > 0.0 and sim.x[:, 0].max() < 0.3 and sim.x[:, 1].min() > 0.0


def test_divergence_is_reported_with_step_time_and_grain():
    from sph_service.engine.simulation import DivergenceError

    sim = sim_of("paper_collapse", integrator__courant=1.0, material__sound_speed=0.5,
                 geometry__layers=4, geometry__per_layer=4, geometry__channel_length=0.2)
    sim.params[st.P_CU] = 40.0  # beyond what the scene schema accepts: built to diverge
    with pytest.raises(DivergenceError) as err:
        sim.advance_to(5.0)
    msg = str(err.value)
    assert "step" in msg and "grain" in msg and "t =" in msg
    assert err.value.step > 0 and err.value.particle >= 0
    assert np.isfinite(err.value.time)


def test_state_round_trip_bit_identical(tmp_path):
    a = sim_of("paper_collapse", geometry__layers=4, geometry__per_layer=5, geometry__jitter=0.1,
               geometry__channel_length=0.2, gate__open_time=0.01)
    a.advance_to(0.005)
    a.save(tmp_path / "s.npz")
    a.advance_to(0.02)
    b = sim_of("paper_collapse", geometry__layers=4, geometry__per_layer=5, geometry__jitter=0.1,
               geometry__channel_length=0.2, gate__open_time=0.01)
    b.restore(tmp_path / "s.npz")
    b.advance_to(0.02)
    assert a.step == b.step
    for k in ("x", "v", "rho", "p", "ids", "acc", "walls"):
        np.testing.assert_array_equal(getattr(a, k), getattr(b, k))


@pytest.mark.parametrize("density", ["summation", "continuity"])
def test_parallel_stepper_equals_its_serial_twin(density):
    """The time loop compiled with numba's parallel loops (on 2 threads) and its serial
    twin compute the same steps: every per-grain sum runs in the same order in both,
    so positions, velocities and densities agree bit for bit; only the energy
    accumulators (sums over grains in another order) differ, by round-off (1e-12)."""
    import numba

    kw = dict(geometry__layers=6, geometry__per_layer=7, geometry__jitter=0.15, geometry__channel_length=0.2,
              gate__open_time=0.01, integrator__density=density)
    serial, par = sim_of("paper_collapse", **kw), sim_of("paper_collapse", **kw)
    assert not serial.parallel
    par.parallel = True
    threads = numba.get_num_threads()
    numba.set_num_threads(min(2, numba.config.NUMBA_NUM_THREADS))
    try:
        par.advance_to(0.03)
    finally:
        numba.set_num_threads(threads)
    serial.advance_to(0.03)
    assert serial.step == par.step > 100
    for k in ("x", "v", "rho", "p", "ids", "walls"):
        np.testing.assert_array_equal(getattr(serial, k), getattr(par, k))
    np.testing.assert_allclose(serial.acc, par.acc, rtol=1e-12, atol=1e-15)  # reductions' order: measured 2.3e-16


SERIAL_RUN = """
import numba.np.ufunc.parallel as parallel_runtime
from tests._scenes import sim_of
sim = sim_of("paper_collapse", geometry__layers=6, geometry__per_layer=7, geometry__jitter=0.15,
             geometry__channel_length=0.2, gate__open_time=0.01, integrator__density={density!r})
assert not sim.parallel
sim.advance_to(0.01)
print(sim.step, parallel_runtime._is_initialized)
"""


@pytest.mark.parametrize("density", ["summation", "continuity"])
def test_serial_twin_runs_no_parallel_loop(density):
    """The serial twin must not reach numba's parallel runtime, which takes the GIL at
    every loop launch: in a fresh process a small scene's run leaves the runtime
    uninitialised. With density by continuity the serial twin calls the continuity
    passes' own serial twins (engine/twins.py); it called the parallel ones before."""
    import subprocess
    import sys

    root = Path(__file__).resolve().parents[1]
    out = subprocess.run([sys.executable, "-c", SERIAL_RUN.format(density=density)], cwd=root, capture_output=True,
                         text=True, timeout=600, check=True).stdout.split()  # fmt: skip
    assert int(out[0]) > 10 and out[1] == "False"


def jostled_layer(scene, per_layer):
    """One layer of grains on the bottom row, gate closed, no relaxation, kicked at
    random (0.05 m/s rms), analytic derivative, the paper's mu = 0.01."""
    sim = sim_of(scene, geometry__layers=1, geometry__per_layer=per_layer, kernel__derivative="analytic",
                 gate__open_time=100.0, relaxation__until=0.0)
    sim.v[:] = np.random.default_rng(1).normal(0.0, 0.05, sim.v.shape)
    sim.refresh_forces()
    return sim


@pytest.mark.parametrize("per_layer", [3, 5])
def test_jostled_single_layer_on_the_floor_gains_little_energy(per_layer):
    """The bottom row's extrapolated pressure is not derived from a potential, so it can
    feed energy in (docs/model.md); a fit through grains at nearly one height used to do so
    without bound: kinetic energy x50-80 in 3 s, 0.4-1.1 J created. With the slope scaled
    down there (bottom.BOTTOM_FIT_SPREAD) it stays within 1.6 x its initial value
    (measured over 6 s; 0.03 J created): bound 3 x over 3 s."""
    sim = jostled_layer("paper_collapse", per_layer)
    ke0, ke_max = sim.energy()["kinetic"], 0.0
    for t in np.arange(0.25, 3.01, 0.25):
        sim.advance_to(t)
        ke_max = max(ke_max, sim.energy()["kinetic"])
    assert ke_max < 3.0 * ke0


def test_jostled_single_layer_with_friction_comes_to_rest():
    """The same layer with friction (mu_f = 0.2 between grains and on the floor): its
    kinetic energy decays to 1e-6 of the initial within 1.5 s (measured: < 1e-20).
    Before the fix above it stayed at ~1e-3 J for ever: the frictional collapses of the
    aspect-ratio series (docs/collapse.md) could not come to rest."""
    sim = jostled_layer("paper_collapse_friction", 3)
    ke0 = sim.energy()["kinetic"]
    sim.advance_to(1.5)
    assert sim.energy()["kinetic"] < 1e-6 * ke0


@pytest.mark.parametrize("wide", [False, True])
def test_neighbour_list_overflow_grows_and_changes_nothing(wide):
    """A list too small for the neighbours is grown inside the step (the density pass
    runs again); results are bit-identical to a run with room from the start. With a
    wide kernel the pair gradients (nbr_f) grow with the list."""
    kw = WIDE if wide else dict(geometry__layers=4, geometry__per_layer=5, geometry__jitter=0.15,
                                geometry__channel_length=0.2)  # fmt: skip
    a = sim_of("paper_collapse", **kw)
    b = sim_of("paper_collapse", **kw)
    assert (b._nbr_f.shape[0] == b.n) == wide
    b._nbr = np.zeros((b.n, 1), dtype=np.int32)
    a.advance_to(1.0, max_steps=40)
    b.advance_to(1.0, max_steps=40)
    assert b._nbr.shape[1] > 1  # the caller kept the size the stepper needed
    if wide:  # (the compact arrays: as wide as the list's longest row, pairs.compact_arrays)
        assert b._nbr_f.shape == b._near.shape and b._near.shape[1] >= b._nbr_n.max()
    for k in ("x", "v", "rho", "p", "a", "ids"):
        np.testing.assert_array_equal(getattr(a, k), getattr(b, k))


def test_float32_storage_runs():
    sim = sim_of("paper_collapse", integrator__precision="float32", geometry__layers=4, geometry__per_layer=4,
                 geometry__channel_length=0.2)
    assert sim.x.dtype == np.float32
    sim.advance_to(0.02)
    assert np.all(np.isfinite(sim.x))


def test_disabled_effect_runs_no_code():
    """A scene without dissipation allocates no dissipation field and its spec has no term."""
    sim = cluster(effects=("pressure",))
    assert not sim.spec.dissipation and sim.a_diss.shape[0] == 0
    sim2 = cluster(effects=("pressure", "dissipation"))
    assert sim2.spec.dissipation and sim2.a_diss.shape[0] == sim2.n


_ = math


def test_gate_lifted_at_speed_lets_grains_out_underneath():
    sim = sim_of("paper_collapse_rest", geometry__layers=6, geometry__per_layer=4, geometry__channel_length=0.4,
                 gate__open_time=0.02, gate__lift_speed=0.2)
    sim.advance_to(0.3)
    g = sim.meta.gate_index
    # lower edge at 0.2 m/s x 0.28 s = 0.056 m: the gate is still there, raised
    assert sim.walls[g, st.W_ACTIVE] == 1.0
    assert sim.walls[g, st.W_YLOW] == pytest.approx(0.2 * 0.28, rel=1e-9)  # round-off: measured 2.5e-16
    out = sim.x[:, 0] > sim.walls[g, st.W_POS]
    assert 0 < out.sum() < sim.n  # some grains passed underneath, not all


@pytest.mark.parametrize("gamma", [1.0, 2.0, 7.0, 7.5, 16.0, 17.0])
def test_pressure_integer_gamma_equals_pow(gamma):
    """EOS (5) with an integer gamma takes repeated squaring instead of pow(): the same
    pressure to round-off, compressed and (cut at 0) expanded (measured 3.8e-15 relative
    at gamma = 17, 2026-12-18: 16 multiplications against pow; bound 1e-13)."""
    from sph_service.engine.eos import pressure, pressure_reference

    rho0, c = 1000.0, 22.0
    rho = rho0 * np.linspace(0.9, 1.1, 41)
    got = np.array([pressure(r, rho0, c * c, gamma) for r in rho])
    ref = pressure_reference(rho, rho0, c, gamma)
    np.testing.assert_allclose(got, ref, rtol=1e-13, atol=1e-12 * ref.max())
    assert np.all(got[rho < rho0] == 0.0)


def test_restitution_of_a_grain_dropped_on_the_bottom_row():
    """Without dissipation the contact with the bottom row is conservative (analytic
    derivative): the grain rebounds to its drop height, e = 1 (measured 1 + 3e-7; on
    2026-12-18 |e - 1| up to 7.3e-7 over the three bounces: the time step's error; bound
    2e-6, 1e-4 until then). Dissipation mu removes energy at every bounce, more
    the larger mu: e < 1 and decreasing (measured 0.994, 0.892, 0.612 for mu = 0.01,
    0.2, 1, independent of the drop height within 0.3 %; benchmarks/restitution.py)."""
    from sph_service.checks.restitution import restitution

    e = {mu: restitution("paper_collapse", mu, overrides={"kernel.derivative": "analytic"})["e"]
         for mu in (0.0, 0.01, 0.2, 1.0)}
    assert all(len(v) == 3 for v in e.values())
    assert max(abs(x - 1.0) for x in e[0.0]) < 2e-6
    assert 1.0 > e[0.01][0] > e[0.2][0] > e[1.0][0] > 0.0
