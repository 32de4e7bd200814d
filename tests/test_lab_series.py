"""The lab-scale collapse series (issue 12; benchmarks/lab_series.py, docs/collapse.md):
the committed scene set is the generator's, the lab task runs a tiny column through
the sweep runner, and the normalised numbers of a row are those of the final state.
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
G = 9.81  # [m/s^2], the lab scenes' gravity


def _tiny_scene(tmp_path: Path, variant: str = "friction") -> Path:
    """A lab scene of 8 grains a layer, a = 1 (80 grains), named as the sweep's."""
    from sph_service.contact.lab_scenes import scene_toml

    name, text, _ = scene_toml(variant, 1.0, 1, 8, name=f"lab_{variant}_a1")
    path = tmp_path / f"{name}.toml"
    path.write_text(text)
    return path


def test_the_committed_scene_set_is_the_generators_and_the_sweep_lists_it(tmp_path):
    from sph_service.contact.lab_scenes import write_sweep_scenes

    committed = sorted((ROOT / "configs" / "sweeps" / "lab_series").glob("*.toml"))
    variants = sorted({p.stem.split("_")[1] for p in committed})
    fresh = write_sweep_scenes(tmp_path, variants)
    assert sorted(p.name for p in fresh) == [p.name for p in committed]
    for p in fresh:
        assert p.read_text() == (ROOT / "configs" / "sweeps" / "lab_series" / p.name).read_text(), (
            f"{p.name} is stale: python -m sph_service.contact.lab_scenes --sweep-set configs/sweeps/lab_series")
    sweep = tomllib.loads((ROOT / "configs" / "sweeps" / "lab_series.toml").read_text())
    (axis,) = [ax for ax in sweep["vary"] if ax["key"] == "base"]
    assert sorted(Path(v).name for v in axis["values"]) == [p.name for p in committed]


def _fake_sim(x: np.ndarray, d: float, t: float):
    """What runner.collapse_metrics reads of a Simulation, around hand-built positions."""
    from sph_service.engine import stepper as st

    params = np.zeros(max(st.P_MASS + 1, 64))
    params[st.P_MASS] = 2600.0 * d * d
    energy = {"kinetic": 0.0, "potential": 0.0, "total": 0.0}
    return SimpleNamespace(meta=SimpleNamespace(grain_diameter=d, gravity=np.array([0.0, -G])), x=x, n=x.shape[0],
                           dim=2, time=t, step=1000, dom_hi=np.array([1.6, 1.0]), params=params,
                           energy=lambda: dict(energy))  # fmt: skip


def test_normalised_numbers_of_a_hand_built_final_state(tmp_path):
    """A heap on a square lattice (spacing d): flat top 6 d high to x0 = 0.1 m, then a
    30 deg flank, plus one grain alone at x = 1 m; L_i = 0.2 m, H_i = 0.3 m, gate at
    0.4 s, at rest from 1.5 s. Every number of the row follows from the construction:
    deposit front = right edge of the last lattice column, farthest = 1 m + d/2, H_inf =
    6 d, rest after the gate = 1.1 s / sqrt(H_i / g), the flank's angle 30 deg within the
    lattice's steps (tops quantised by d over a flank of about 10 d: 2 deg, the estimate;
    measured -0.46 deg). The rel=1e-12 / abs=1e-4 bounds are round-off room on closed
    forms: measured 0 to 1.4e-16 (2026-12-18)."""
    from sph_service.runner import collapse_metrics
    from sph_service.scene import load_scene
    from sph_service.study.collapse import lab_row

    scene = load_scene(_tiny_scene(tmp_path))
    d = scene.material.grain_diameter
    x0, top, t30 = 0.1, 6 * d, math.tan(math.radians(30.0))
    pts, last = [], -1
    for i in range(200):
        xc = (i + 0.5) * d
        h = top if xc <= x0 else top - t30 * (xc - x0)
        n = int(h / d + 1e-9)
        if n < 1:
            break
        last = i
        pts += [(xc, (j + 0.5) * d) for j in range(n)]
    pts.append((1.0, 0.5 * d))
    x = np.array(pts)
    L_i, H_i = 0.2, 0.3
    m = collapse_metrics(_fake_sim(x, d, 1.6), scene, came_to_rest=True, rest_time=1.5, gate_time=0.4,
                         ke_at_gate=0.0, initial={"runout": L_i, "height": H_i})  # fmt: skip
    row = lab_row(m, scene, x)
    front = (last + 1) * d
    assert row["runout_front"] == pytest.approx(front, rel=1e-12)
    assert row["normalised_runout_front"] == pytest.approx((front - L_i) / L_i, rel=1e-12)
    assert row["normalised_runout_farthest"] == pytest.approx((1.0 + 0.5 * d - L_i) / L_i, rel=1e-12)
    assert row["final_height_over_H_i"] == pytest.approx(top / H_i, rel=1e-12)
    assert row["final_height_over_L_i"] == pytest.approx(top / L_i, rel=1e-12)
    assert row["wall_height_over_H_i"] == pytest.approx(top / H_i, rel=1e-12)
    assert row["tau_s"] == pytest.approx(math.sqrt(H_i / G), rel=1e-12)
    assert row["time_to_rest_after_gate_tau"] == pytest.approx(1.1 / math.sqrt(H_i / G), rel=1e-12)
    assert row["deposit_grains"] == len(pts) - 1
    assert abs(row["repose_deg"] - 30.0) < 2.0
    assert (row["variant"], row["a_nominal"]) == ("friction", 1.0)
    prof = np.array(row["profile"])
    assert prof.shape == (last + 1, 2) and prof[-1, 0] <= front / L_i
    assert prof[0] == pytest.approx([0.5 * d / L_i, top / H_i], abs=1e-4)


def test_a_tiny_lab_column_through_the_sweep(tmp_path):
    """Two packings of the 80-grain column, gate at 0.2 s, end at 0.3 s, through
    run_sweep on an in-process cluster: each row's normalised numbers are its own
    metrics' (runout, height over the initial ones), the deposit front is the stored
    final state's, and the summary averages the two rows beside the rods' scaling."""
    from distributed import Client, LocalCluster

    from sph_service.engine import metrics as mx
    from sph_service.study.lab_series import merge, reduce_rows
    from sph_service.sweeps.cases import expand
    from sph_service.sweeps.cli import run_sweep
    from sph_service.sweeps.spec import parse_sweep

    from sph_service.docs import lab

    scene = _tiny_scene(tmp_path)
    sw = parse_sweep({"name": "lab_tiny", "base": str(scene), "task": "sph_service.study.collapse:lab_case",
                      "set": {"end_time": 0.3, "gate.open_time": 0.2}, "ensemble": {"seeds": [1, 2]}})  # fmt: skip
    cases = expand(sw, code="T")
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None) as cl, \
            Client(cl) as client:  # fmt: skip
        run = run_sweep(sw, cases, tmp_path / "out", "T", client=client, progress=False)
    assert [r["status"] for r in run.rows] == ["done", "done"]
    for c, r in zip(cases, run.rows):  # rel bounds here and below: round-off room, measured 0 (2026-12-18)
        L_i, H_i = r["initial_runout"], r["initial_height"]
        assert r["normalised_runout_front"] == pytest.approx((r["runout_front"] - L_i) / L_i, rel=1e-12)
        assert r["normalised_runout_farthest"] == pytest.approx((r["runout_farthest"] - L_i) / L_i, rel=1e-12)
        assert r["final_height_over_H_i"] == pytest.approx(r["final_height"] / H_i, rel=1e-12)
        assert r["tau_s"] == pytest.approx(math.sqrt(H_i / G), rel=1e-12)
        assert (r["variant"], r["a_nominal"], r["seed"]) == ("friction", 1.0, c.params["seed"])
        with np.load(tmp_path / "out" / "cases" / c.key / "state.npz") as z:
            x = z["x"].astype(np.float64)
            v = z["v"].astype(np.float64)
        assert mx.deposit_front(x, 0.016)[0] == pytest.approx(r["runout_front"], rel=1e-12)
        ks = mx.kinetic_split(x, v, 2600.0 * 0.016**2, 0.016)  # m = rho0 d^2 (2D)
        assert r["kinetic_outside_fraction"] == pytest.approx(ks["outside_fraction"], rel=1e-9, abs=1e-15)
        assert r["deposit_rms_speed"] == pytest.approx(ks["deposit_rms_speed"], rel=1e-9)
        assert r["final_kinetic_over_threshold"] > 0.0
        assert r["came_to_rest"] is False and r["time_to_rest_after_gate_tau"] is None  # 0.1 s after the gate
        assert 0.0 <= r["repose_deg"] < 90.0 and r["case_wall_s"] > 0 and r["load_average_start"] >= 0
    assert run.rows[0]["initial_runout"] != run.rows[1]["initial_runout"]  # two packings
    doc = merge(None, reduce_rows(run.rows, {"variants": ["friction"], "aspects": [1.0], "seeds": [1, 2],
                                             "seeds_a8": [1]}))  # fmt: skip
    (g,) = doc["aggregates"]["friction"]
    fronts = [r["normalised_runout_front"] for r in run.rows]
    assert g["n"] == g["n_done"] == 2 and g["n_rest"] == 0
    assert g["normalised_runout_front"]["mean"] == pytest.approx(np.mean(fronts), rel=1e-12)
    assert g["normalised_runout_front"]["std"] == pytest.approx(np.std(fronts, ddof=1), rel=1e-12)
    assert g["scaling"]["rods"] == pytest.approx(3.25 * g["a_mean"] ** 0.96, rel=1e-12)
    assert not g["targets"]["rest_within_6_tau"]["met"]  # no run came to rest
    assert "frictional" in lab.side_by_side(doc) and "missed" in lab.targets(doc)


def test_kinetic_split_of_a_hand_built_state():
    """engine.metrics.kinetic_split: three touching grains (the deposit) and one grain
    5 d away: the energies are m |v|^2/2 + I omega^2/2 summed per group (exact), the
    outside share their ratio, the deposit's rms speed sqrt(mean |v|^2). (Round-off
    bounds: measured 0 to 3e-17 relative, 2026-12-18.)"""
    from sph_service.engine import metrics as mx

    d, m, inertia = 0.016, 0.6656, 0.6656 * 0.016**2 / 8.0
    x = np.array([[0.0, 0.0], [d, 0.0], [0.5 * d, 0.866 * d], [6.0 * d, 0.0]])
    v = np.array([[0.1, 0.0], [0.0, 0.0], [0.0, -0.2], [1.0, 0.5]])
    w = np.array([[10.0], [0.0], [0.0], [-40.0]])
    ks = mx.kinetic_split(x, v, m, d, w, inertia)
    dep = 0.5 * m * (0.01 + 0.04) + 0.5 * inertia * 100.0
    out = 0.5 * m * 1.25 + 0.5 * inertia * 1600.0
    assert ks["deposit"] == pytest.approx(dep, rel=1e-12) and ks["outside"] == pytest.approx(out, rel=1e-12)
    assert ks["outside_fraction"] == pytest.approx(out / (dep + out), rel=1e-12) and ks["outside_grains"] == 1
    assert ks["deposit_rms_speed"] == pytest.approx(np.sqrt(0.05 / 3.0), rel=1e-12)
    assert mx.kinetic_split(x, 0.0 * v, m, d)["outside_fraction"] == 0.0
