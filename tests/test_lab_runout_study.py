"""The accuracy-cost study's lab runout rows (issue 12, sph_service/study/lab_runout.py):
the collapse runout error against the laboratory scaling beside its cost."""

from __future__ import annotations

import math

import pytest

from sph_service.study import accuracy as A
from sph_service.study import lab_runout as L


@pytest.fixture(scope="module")
def client(dask_client):
    return dask_client


def test_lab_rows_are_the_lab_series_scenes():
    """At the study's full durations a lab row's collapse is the lab series' scene
    (contact.lab_scenes.scene_toml: same gate, end at t_gate + 6 tau, same contact table);
    the small rows differ from lab_small only by C_u; every lab row is in the full study,
    the small ones and their reference in the quick one."""
    import tomllib

    from sph_service.contact import lab_scenes as lab
    from sph_service.scene import load_scene

    by = {c.name: c for c in A.configurations() if c.group == L.LAB_GROUP}
    assert set(by) == {"lab_small", "lab_small_cu_0.1", "lab_small_reference", "lab_a0.5"}
    assert {"lab_small", "lab_small_reference"} <= {c.name for c in A.configurations(quick=True)}
    _, text, num = lab.scene_toml("contact", 0.5, 1, 40)
    got, want = A.collapse_scene(by["lab_a0.5"], A.FULL), load_scene(tomllib.loads(text))
    assert got.model_dump() == want.model_dump()
    # the TOML writes end_time to 4 decimals (lab_scenes, "%.4f"): off by at most 5e-5 s;
    # measured 2.8e-5 s (2026-12-18; the bound was 1e-3 relative, 1.6e-3 s, until then)
    assert got.end_time == pytest.approx(num["gate_time"] + 6.0 * num["tau"], abs=5e-5)
    small = A.collapse_scene(by["lab_small"], A.FULL)
    for name, cu in (("lab_small_cu_0.1", 0.1), ("lab_small_reference", 0.05)):
        other = A.collapse_scene(by[name], A.FULL)
        assert other.integrator.courant == cu
        assert other.model_dump() == small.model_dump() | {"integrator": other.model_dump()["integrator"]}
    assert A.hydrostatic_scene(by["lab_small"], A.FULL) is None


def test_lab_rows_run_and_report_runout_against_the_scaling(tmp_path, client):
    """lab_small and its fine-step reference through the study's sweep (meaningless
    durations): the reference's runout error is 0, lab_small's finite; the error against
    the rods' scaling is front/(3.25 a^0.96) - 1 at the built a (0.65 < a < 1.5, computed
    here from arXiv:1512.05180's fit), against Lube's front/(1.2 a) - 1; the cost columns
    are positive; the lab table lists both rows and the main Pareto fronts leave them out."""
    cfgs = [c for c in A.configurations(quick=True) if c.name in ("lab_small", "lab_small_reference")]
    doc = A.run_study(cfgs, A.TINY, tmp_path, progress=None, client=client)
    by = {r["name"]: r for r in doc["rows"]}
    for r in by.values():
        assert r["status"] == "ok" and r["collapse_status"] == "done", r
        a = r["aspect_ratio"]
        assert 0.65 < a < 1.5 and r["n_particles"] == 120
        front = (r["runout_front"] - r["initial_runout"]) / r["initial_runout"]  # (round-off below: measured 0)
        assert r["runout_vs_rods"] == pytest.approx(front / (3.25 * a**0.96) - 1.0, rel=1e-12, abs=1e-12)
        assert r["runout_vs_lube"] == pytest.approx(front / (1.2 * a) - 1.0, rel=1e-12, abs=1e-12)
        assert r["collapse_cpu_s"] > 0 and r["collapse_particle_steps_per_cpu_s"] > 0
        assert math.isfinite(r["collapse_cpu_per_sim_s"]) and "cpu_per_sim_s" not in r
    assert by["lab_small_reference"]["runout_error"] == 0.0
    assert by["lab_small"]["collapse_reference"] == "lab_small_reference"
    assert math.isfinite(by["lab_small"]["runout_error"])
    table = (tmp_path / "accuracy_table.md").read_text()
    assert "| vs rods % |" in table and "| lab_small | done | 120 |" in table
    assert doc["cost_per_digit"]["runout_error"] is None  # lab rows are not on the paper column's fronts
