"""The hydrostatic check (sph_service.checks.hydrostatic): the column it measures, its
zones, its errors and its verdict.

The check measures the column the collapse starts from: ``paper_hydrostatic`` and
``paper_collapse`` (gate closed) have the same grains, the same 11 bottom particles under
the column and side walls at the same places, and settle to the same pressures.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from sph_service.assembly import build_simulation
from sph_service.checks.hydrostatic import column_walls, hydrostatic_check, surface_errors, zones
from sph_service.checks.hydrostatic_report import exit_code, format_report, verdict
from sph_service.engine.observer import Wall
from sph_service.scene import load_scene

D = 0.016
RHO0, G = 2600.0, 9.81
#: a short settling protocol for tests (the full one is the check's default)
SHORT = {"min_settle": 0.1, "max_settle": 0.2, "window": 0.05, "samples": 5}


def by_id(sim, a):
    out = np.empty_like(np.asarray(a, dtype=np.float64))
    out[sim.ids] = a
    return out


@pytest.fixture(scope="module")
def reports():
    return {name: hydrostatic_check(load_scene(name), **SHORT) for name in ("paper_hydrostatic", "paper_collapse")}


def test_paper_hydrostatic_is_the_collapse_column():
    """Same grains, the same bottom particles within reach of a grain (11: x = d/2 .. 10.5 d),
    the column's side walls at the same places."""
    h = build_simulation(load_scene("paper_hydrostatic"))
    c = build_simulation(load_scene("paper_collapse"))
    assert np.array_equal(by_id(h, h.x), by_id(c, c.x))
    reach = h.x[:, 0].max() + D  # no bottom particle beyond this touches a grain of the column
    hb = h.bottom[h.bottom[:, 0] <= reach]
    cb = c.bottom[c.bottom[:, 0] <= reach]
    assert hb.shape[0] == 11 and np.array_equal(hb, cb)
    assert hb[-1, 0] == pytest.approx(10.5 * D, abs=1e-12)  # the 11th, on the wall line (round-off; measured 0)
    hw = column_walls(by_id(h, h.x), h.current_walls(), D)
    cw = column_walls(by_id(c, c.x), c.current_walls(), D)
    assert hw == cw and hw[0] == pytest.approx((0.0, 10.5 * D), abs=1e-12)


def test_settled_pressures_equal_the_collapse_column(reports):
    """The check on both scenes (same protocol; the check keeps the collapse's gate closed).
    Tolerance 1e-9 rho0 g d: the grains see the same pair terms in the same order (the
    scenes differ only in boundary particles no grain reaches and in the domain), so the
    expected difference is zero (measured 0, 2026-12-18); 1e-9 leaves room for round-off only. The artefact this
    guards against (a missing bottom particle under the wall grain) moved its pressure by
    43 %, i.e. ~1e4 rho0 g d... far outside."""
    a = np.asarray(reports["paper_hydrostatic"]["grains"]["p_mean"])
    b = np.asarray(reports["paper_collapse"]["grains"]["p_mean"])
    assert np.max(np.abs(a - b)) <= 1e-9 * RHO0 * G * D
    assert reports["paper_hydrostatic"]["column"] == reports["paper_collapse"]["column"]
    assert reports["paper_collapse"]["column"]["bottom_particles_between_walls"] == 11


def test_collapse_column_before_the_gate_opens():
    """paper_collapse under its own protocol (relaxation until the gate opens at 0.6 s) at
    t = 0.2 s, against paper_hydrostatic at the same time: the same pressures (tolerance as
    above; measured 0)."""
    sims = [build_simulation(load_scene(n)) for n in ("paper_hydrostatic", "paper_collapse")]
    for s in sims:
        s.advance_to(0.2)
    assert not sims[1].gate_open
    a, b = (by_id(s, s.p) for s in sims)
    assert a.max() > 10 * RHO0 * G * D  # a loaded column, not an empty comparison
    assert np.max(np.abs(a - b)) <= 1e-9 * RHO0 * G * D


def test_zones_on_the_column_not_the_domain(reports):
    """paper_collapse has a far wall at 0.8 m: the axis is still the column's (x = 5.25 d)."""
    rep = reports["paper_collapse"]
    assert rep["zones"]["axis"] == 11 and rep["zones"]["corner"] == 2
    x = np.asarray(rep["grains"]["x"])
    ax = np.asarray(rep["grains"]["axis"])
    assert np.all(np.abs(x[ax] - 5.25 * D) <= 0.5 * D + 1e-12)
    for s in rep["surfaces"].values():
        assert s["axis_max_rel_error"] is not None and s["corner_max_rel_error"] is not None
    assert "n/a" not in format_report(rep)


def test_a_zone_without_grains_is_an_error():
    # two grains standing next to the walls, none near the axis (walls 0 and 10 d)
    x = np.array([[0.5 * D, 0.87 * D], [9.5 * D, 0.87 * D]])
    walls = [Wall(0, 0.0, 1, 0.0, 1.0, "left"), Wall(0, 10 * D, -1, 0.0, 1.0, "right")]
    b = column_walls(x, walls, D)
    with pytest.raises(ValueError, match="axis zone holds no grain"):
        zones(x, D, b, math.sqrt(3) / 2 * D)
    # a column far from the walls has no corner grain
    x = np.array([[5 * D, 0.87 * D], [5 * D, 1.73 * D]])
    with pytest.raises(ValueError, match="corner zone holds no grain"):
        zones(x, D, b, math.sqrt(3) / 2 * D)


def test_a_scene_without_side_walls_is_refused_before_running():
    # (a null override is refused by the loader: the tables are dropped from the file's data)
    import tomllib

    from sph_service.scene import configs_dir

    data = tomllib.loads((configs_dir() / "paper_hydrostatic.toml").read_text())
    for key in ("mirror_walls", "dissipation", "relaxation"):
        data.pop(key)
    data["effects"] = ["gravity", "pressure", "bottom_particles"]
    scene = load_scene(data)
    with pytest.raises(ValueError, match="needs a column between two side walls"):
        hydrostatic_check(scene, **SHORT)


def test_field_errors_and_the_grains_that_set_them():
    """Hand-built: 3 layers of 2 grains, pressures exactly rho0 g (y_s - y) but for two
    grains with known offsets; the errors and the worst grains follow by hand."""
    v = math.sqrt(3) / 2 * D
    x = np.array([[D, v], [2 * D, v], [0.5 * D, 2 * v], [1.5 * D, 2 * v], [D, 3 * v], [2 * D, 3 * v]])
    ys = 3 * v + 0.5 * v  # a surface half a layer above the top centres
    ref = RHO0 * G * (ys - x[:, 1])
    H = ys - v
    p = ref.copy()
    p[1] += 0.10 * RHO0 * G * H  # deep grain: +10 % of rho0 g H
    p[4] -= 0.20 * RHO0 * G * H  # top grain: -20 % of rho0 g H
    top = x[:, 1] >= 3 * v - 0.5 * v
    corner = np.array([True, True, False, False, False, False])
    axis = np.array([True, False, True, False, True, False])
    s = surface_errors(x, p, ys, RHO0, G, corner, axis, top, v)
    assert s["H"] == pytest.approx(H)
    assert s["field_max_rho0gH"] == pytest.approx(0.20)
    assert s["worst"]["field"]["id"] == 4
    assert s["field_max_rho0gH_below_top_layer"] == pytest.approx(0.10)
    assert s["worst"]["field_below_top_layer"]["id"] == 1
    assert s["field_rms_rho0gH"] == pytest.approx(math.sqrt((0.1**2 + 0.2**2) / 6))
    assert s["field_rms_rho0gH_below_top_layer"] == pytest.approx(math.sqrt(0.1**2 / 4))
    # relative errors: grain 1 carries 0.1 H / (ys - y_1) = 0.1 H / H
    assert s["corner_max_rel_error"] == pytest.approx(0.10)
    assert s["worst"]["corner"]["id"] == 1
    top_rel = 0.2 * H / (0.5 * v)
    assert s["axis_max_rel_error"] == pytest.approx(top_rel)
    assert s["axis_max_rel_error_below_top_layer"] == pytest.approx(0.0, abs=1e-12)
    assert (s["worst"]["axis"]["x"], s["worst"]["axis"]["y"]) == pytest.approx((D, 3 * v))


def test_verdict():
    surf = {"a": {"corner_max_rel_error": 0.3, "axis_max_rel_error_below_top_layer": 0.04, "field_rms_rho0gH": 0.01},
            "b": {"corner_max_rel_error": 0.2, "axis_max_rel_error_below_top_layer": 0.06, "field_rms_rho0gH": 0.03}}
    v = verdict(surf, {"max_corner": 0.25, "max_axis": 0.05, "max_rms": None})
    assert not v["passed"] and exit_code({"verdict": v}) == 1
    assert {(f["threshold"], f["surface"]) for f in v["failures"]} == {("max_corner", "a"), ("max_axis", "b")}
    assert verdict(surf, {"max_corner": 0.3, "max_axis": 0.06, "max_rms": 0.03})["passed"]
    assert exit_code({"verdict": verdict(surf, {})}) == 0  # no threshold: no failure
    with pytest.raises(ValueError, match="max_rms: must be a fraction"):
        verdict(surf, {"max_rms": -1.0})



def test_verdict_on_one_reference():
    """``reference`` restricts the thresholds to one free-surface reference: surface "b"
    alone fails only its own axis; "a" alone only its corner; an unknown name is refused
    by field name before any run."""
    surf = {"half_layer_above": {"corner_max_rel_error": 0.01, "axis_max_rel_error_below_top_layer": 0.04,
                                 "field_rms_rho0gH": 0.015},
            "top_centres": {"corner_max_rel_error": 0.05, "axis_max_rel_error_below_top_layer": 0.46,
                            "field_rms_rho0gH": 0.038}}  # fmt: skip
    t = {"max_corner": 0.05, "max_axis": 0.05, "max_rms": 0.02}
    assert not verdict(surf, t)["passed"]
    v = verdict(surf, t, "half_layer_above")
    assert v["passed"] and v["reference"] == "half_layer_above"
    v = verdict(surf, t, "top_centres")
    assert {(f["threshold"], f["surface"]) for f in v["failures"]} == {("max_axis", "top_centres"),
                                                                         ("max_rms", "top_centres")}
    with pytest.raises(ValueError, match="reference: must be one of"):
        verdict(surf, t, "surface")
    with pytest.raises(ValueError, match="reference: must be one of"):
        hydrostatic_check(load_scene("paper_hydrostatic"), reference="top")


def test_cli_thresholds_exit_code(tmp_path, capsys):
    from sph_service.cli import main

    base = ["check", "hydrostatic", "paper_hydrostatic", "--set", "geometry.layers=4", "--set",
            "geometry.per_layer=4", "--out", str(tmp_path)]  # fmt: skip
    assert main([*base, "--max-corner", "1000", "--max-axis", "1000", "--max-rms", "1000"]) == 0
    out = capsys.readouterr()
    assert "verdict: PASS" in out.out and "%|" in out.err  # progress while it settles (a bar)
    assert main([*base, "--max-rms", "0.001", "--quiet"]) == 1
    out = capsys.readouterr()
    assert "verdict: FAIL (max_rms on top_centres" in out.out and "%|" not in out.err  # no bar
    # --reference: the thresholds on one free-surface reference only, named in the verdict
    assert main([*base, "--max-rms", "0.001", "--reference", "half_layer_above", "--quiet"]) == 1
    out = capsys.readouterr()
    assert "verdict: FAIL (max_rms on half_layer_above" in out.out and "on top_centres" not in out.out
    assert main([*base, "--max-rms", "1000", "--reference", "top_centres", "--quiet"]) == 0
    assert "verdict: PASS (max_rms 1000 %; reference top_centres)" in capsys.readouterr().out


def test_best_fidelity_scene_is_the_paper_column_with_one_departure():
    """configs/paper_hydrostatic_best.toml (docs/hydrostatic.md, "Wall sites") is
    paper_hydrostatic -- the same grains, walls, bottom row, material, kernel, C_u,
    density summation, dissipation, relaxation, effects -- with the option
    mirror_walls.wall_sites, and nothing else (no wall correction)."""
    paper, best = load_scene("paper_hydrostatic").model_dump(), load_scene("paper_hydrostatic_best").model_dump()
    diff = {k for k in paper if paper[k] != best[k]} - {"name", "description"}
    assert diff == {"mirror_walls"}
    assert best["effects"] == paper["effects"] and "wall_correction" not in best["effects"]
    assert best["integrator"]["density"] == "summation"
    assert {k for k in paper["mirror_walls"] if paper["mirror_walls"][k] != best["mirror_walls"][k]} == {"wall_sites"}
    assert best["mirror_walls"]["wall_sites"]


def test_wall_correction_scene_is_the_paper_column_with_one_departure():
    """configs/paper_hydrostatic_wc.toml (paper_hydrostatic_best until the wall sites; the
    stored rows best and wc_continuity run on it) is paper_hydrostatic with the effect
    wall_correction (within 1.5 d of a side wall, the bottom row's pressure per pair), and
    nothing else."""
    paper, wc_ = load_scene("paper_hydrostatic").model_dump(), load_scene("paper_hydrostatic_wc").model_dump()
    diff = {k for k in paper if paper[k] != wc_[k]} - {"name", "description"}
    assert diff == {"effects", "wall_correction"}
    assert set(wc_["effects"]) - set(paper["effects"]) == {"wall_correction"}
    assert set(paper["effects"]) <= set(wc_["effects"])
    assert wc_["integrator"]["density"] == "summation"
    wc = wc_["wall_correction"]
    assert wc["reach"] == 1.5 and wc["bottom"] == 0.0 and wc["adami_bottom"] and not wc["adami_walls"]


def test_top_centres_bounds_of_a_static_lattice_column():
    """benchmarks/hydrostatic_spread.top_centres_bounds (docs/hydrostatic.md, the top-centres
    reference) against the hand-derived case of an exact calibration (delta = 0): the layer
    pressures alternate P_0 + 2j and 2j + 2 - P_0, so (in rho0 g L) the axis error at depth 1
    is |1 - P_0| and at depth 2 P_0 / 2: smallest maximum 1/3 at P_0 = 2/3; the field error
    alternates P_0 (6 layers) and 1 - P_0 (5 layers): smallest rms sqrt(30/121) at P_0 = 5/11,
    over H = 10 layers. A calibration error delta can only lower both bounds. (The lattice
    field is exact, measured 0; the two minima come from scipy's LP / least-squares solvers,
    measured 1.3e-12 and 2e-13 from the closed forms: 1e-9 leaves room for another solver
    version's termination.)"""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "benchmarks" / "hydrostatic_spread.py"
    spec = importlib.util.spec_from_file_location("hydrostatic_spread", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    assert mod.lattice_field(np.r_[0.5, np.ones(10)]) == pytest.approx(np.arange(11) + 0.5, abs=1e-12)
    exact = mod.top_centres_bounds(delta=0.0)
    assert exact["axis_below_top_min"] == pytest.approx(1 / 3, abs=1e-9)
    assert exact["field_rms_min_rho0gH"] == pytest.approx(math.sqrt(30 / 121) / 10, abs=1e-9)
    assert exact["exact_field_half_layer"]["axis_below_top"] == pytest.approx(0.5)
    loose = mod.top_centres_bounds(delta=0.023)
    assert 0.0 < loose["axis_below_top_min"] <= 1 / 3
    assert 0.0 < loose["field_rms_min_rho0gH"] <= exact["field_rms_min_rho0gH"]
