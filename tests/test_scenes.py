"""Scene validation (bad input refused before any compilation) and shipped scenes."""

import math

import numpy as np
import pytest

from sph_service.assembly import build_simulation
from sph_service.assembly.builder import describe_pipeline
from sph_service.engine.effects import resolve_pipeline
from sph_service.runner import run_scene
from sph_service.scene import SceneError, list_shipped_scenes, load_scene


@pytest.mark.parametrize(
    "overrides,field,reason",
    [
        ({"material.grain_diameter": 0.0}, "material.grain_diameter", "greater than 0"),
        ({"material.sound_speed": -3.0}, "material.sound_speed", "greater than 0"),
        ({"material.density": math.nan}, "material.density", "finite"),
        ({"material.sound_speed": math.inf}, "material.sound_speed", "finite"),
        ({"integrator.courant": 1.5}, "integrator.courant", "less than or equal to 1"),
        ({"integrator.courant": 0.0}, "integrator.courant", "greater than 0"),
        ({"geometry.layers": -2}, "geometry.layers", "greater than or equal to 1"),
        ({"geometry.per_layer": "ten"}, "geometry.per_layer", "integer"),
        ({"material.colour": "red"}, "material.colour", "Extra inputs"),
        ({"kernel.kind": "gaussian"}, "kernel.kind", "composite"),
        ({"effects": ["gravity", "pressure", "warp_drive"]}, "effects", "unknown effect 'warp_drive'"),
        ({"gravity.g": [0.0, -9.81, 0.0]}, "gravity.g", "needs 2 components"),
        ({"limits.max_particles": 50}, "geometry", "exceed limits.max_particles"),
    ],
)
def test_bad_input_names_field_and_reason(overrides, field, reason):
    with pytest.raises(SceneError) as err:
        build_simulation(load_scene("paper_collapse", overrides))
    msg = str(err.value)
    assert field in msg and reason in msg, msg


def test_missing_field_is_named():
    data = {"name": "x", "dimension": 2, "end_time": 1.0, "effects": ["pressure"],
            "geometry": {"kind": "cluster", "layers": 2, "per_layer": 2}}
    with pytest.raises(SceneError, match="material: Field required"):
        load_scene(data)


def test_effect_missing_dependency_names_both():
    with pytest.raises(SceneError) as err:
        load_scene("paper_collapse", {"effects": ["gravity", "pressure", "gate", "bottom_particles"]})
    assert "'gate' needs effect 'mirror_walls'" in str(err.value)


def test_parameters_for_unnamed_effect_refused():
    with pytest.raises(SceneError, match="dissipation: parameters given for effect 'dissipation'"):
        load_scene("paper_collapse", {"effects": ["gravity", "pressure", "mirror_walls", "bottom_particles",
                                                  "gate", "relaxation"]})


def test_pipeline_is_exactly_the_scene_effects():
    s = load_scene("paper_hydrostatic")
    assert set(s.pipeline) == set(s.effects)
    assert resolve_pipeline(["gravity", "pressure"]) == ("pressure", "gravity")
    sim = build_simulation(s)
    spec = sim.spec
    assert (spec.gravity, spec.pressure, spec.dissipation, spec.walls, spec.bottom, spec.gate, spec.relaxation) == (
        True, True, True, True, True, False, True)
    text = describe_pipeline(s)
    for e in s.effects:
        assert e.split("_")[0] in text


def test_unknown_shipped_scene():
    with pytest.raises(SceneError, match="unknown shipped scene 'nope'"):
        load_scene("nope")


def test_paper_column_geometry():
    """110 grains; 11 layers 10 (sqrt3/2) d = 0.1386 m tall centre to centre (to round-off:
    measured 2e-16 and 1e-15 relative, 2026-12-18)."""
    sim = build_simulation(load_scene("paper_collapse"))
    assert sim.n == 110
    y = sim.x[:, 1]
    assert y.max() - y.min() == pytest.approx(10 * math.sqrt(3) / 2 * 0.016, rel=1e-12)
    # every grain has its lattice neighbours at exactly r = d (round-off aside)
    d2 = ((sim.x[:, None] - sim.x[None]) ** 2).sum(-1) + np.eye(sim.n)
    assert np.sqrt(d2.min()) == pytest.approx(0.016, rel=1e-12)


@pytest.mark.parametrize("name", list_shipped_scenes())
def test_shipped_scene_smoke(name):
    """Every shipped scene builds and runs a few steps with finite values."""
    scene = load_scene(name)
    sim = build_simulation(scene)
    sim.advance_to(scene.end_time, max_steps=20)
    assert sim.step == 20
    assert np.all(np.isfinite(sim.x)) and np.all(np.isfinite(sim.v))


def test_collapse_metrics_of_resting_variant():
    """The variant that comes to rest does so, and its deposit is wider than the column."""
    res = run_scene(load_scene("paper_collapse_rest"))
    m = res.metrics
    assert res.status == "done"
    assert m["came_to_rest"] and m["end_reason"] == "at_rest"
    assert m["time_to_rest"] > m["gate_open_time"]
    assert m["runout_front"] > m["initial_runout"]
    assert m["runout_farthest"] >= m["runout_front"]
    assert 0 < m["final_height"] <= m["initial_height"] + 0.016
    assert m["energy"]["kinetic"] < 1e-3  # J/m; measured 7e-5 (2026-12-18): "at rest", a criterion


class _FrameCount:
    """An observer that counts the frames it is given (and the kinetic energy of each)."""

    def __init__(self):
        self.kinetic = []

    def on_start(self, info):
        pass

    def on_frame(self, frame):
        self.kinetic.append(frame.scalars["kinetic_energy"])

    def on_log(self, time, level, message):
        pass

    def on_end(self, status, metrics):
        pass


def test_run_without_observers_is_the_same_run():
    """runner.run_scene builds no frame when nothing observes the run (the rest test reads
    the kinetic energy only): the same frames, steps, rest time and final state, bit for
    bit, as the run with an observer."""
    scene = load_scene("paper_collapse_rest")
    plain, seen = build_simulation(scene), build_simulation(scene)
    counter = _FrameCount()
    a = run_scene(scene, sim=plain)
    b = run_scene(scene, [counter], sim=seen)
    assert a.metrics["came_to_rest"] and b.metrics["came_to_rest"]
    for key in ("steps", "time_to_rest", "runout_front"):
        assert a.metrics[key] == b.metrics[key], key
    assert a.frames == b.frames == len(counter.kinetic) > 10
    np.testing.assert_array_equal(plain.x, seen.x)
    assert counter.kinetic[-1] == plain.energy()["kinetic"]


def test_hydrostatic_check_report(tmp_path):
    from sph_service.checks.hydrostatic import hydrostatic_check

    rep = hydrostatic_check(load_scene("paper_hydrostatic"), out_dir=tmp_path)
    assert rep["stationary"]
    assert (tmp_path / "hydrostatic.json").is_file() and (tmp_path / "hydrostatic.png").stat().st_size > 10_000
    half = rep["surfaces"]["half_layer_above"]
    # the settled column carries its weight: the rms error stays well below 100 %
    # (a column without pressure support would give -100 %); the paper reports 5-22 %.
    # Measured 25 % (2026-12-17); the bound, 2x, tells "carries its weight" from not.
    assert half["rms_rel_error"] < 0.5
    assert rep["zones"]["corner"] >= 2 and rep["zones"]["axis"] >= 10
    p = np.array(rep["grains"]["p_mean"])
    y = np.array(rep["grains"]["y"])
    # total weight check: bottom-layer pressure ~ rho0 g H. Measured +7.2 % (2026-12-17);
    # bound 15 %, 2x
    assert p[y < y.min() + 0.01].mean() == pytest.approx(2600 * 9.81 * (y.max() - y.min()), rel=0.15)
    assert rep["delta_k"]["printed_eq16"] == pytest.approx(0.02314, abs=1e-5)
    assert rep["sound_speed"]["eq25_required"] == pytest.approx(18.14, abs=5e-3)  # eq. 25, closed form
