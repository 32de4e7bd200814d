"""Smoke test of the accuracy-cost study (issue 6): two configurations, meaningless
durations, every output written. The full sweep's results are in docs/accuracy.md."""

import argparse
import csv
import math

from sph_service.study import accuracy as A
from sph_service.study.cli import add_study_parser


def test_study_runs_and_writes_its_table(tmp_path):
    cfgs = [c for c in A.configurations(quick=True) if c.name in ("baseline", "continuity")]
    doc = A.run_study(cfgs, A.TINY, tmp_path, progress=None)
    for name in ("accuracy.json", "accuracy.csv", "accuracy_table.md", "accuracy_pareto.png"):
        assert (tmp_path / name).stat().st_size > 0
    rows = doc["rows"]
    assert [r["name"] for r in rows] == ["baseline", "continuity"]
    assert doc["collapse_reference"] == "baseline"  # no 'reference' configuration in this sweep
    for r in rows:
        assert r["status"] == "ok" and r["collapse_status"] == "done"
        for key in ("corner_error", "rms_error", "surface_density_error", "energy_drift", "cpu_per_sim_s",
                    "particle_steps_per_s", "runout_error", "height_error"):
            assert math.isfinite(r[key]), key
        assert r["particle_steps_per_s"] > 0 and r["n_particles"] == 110
    assert rows[0]["runout_error"] == 0.0
    with open(tmp_path / "accuracy.csv") as f:
        assert len(list(csv.DictReader(f))) == 2
    assert (tmp_path / "accuracy_table.md").read_text().count("\n") == 4


def test_pareto_front_and_cost_per_digit():
    pts = [(1.0, 0.5), (2.0, 0.6), (4.0, 0.05), (8.0, 0.005), (3.0, 0.5)]
    assert A.pareto_front(pts) == [0, 2, 3]
    rows = [{"name": str(i), "cpu_per_sim_s": c, "rms_error": e} for i, (c, e) in enumerate(pts)]
    cd = A.cost_per_digit(rows, "rms_error")
    assert [p["name"] for p in cd["front"]] == ["0", "2", "3"]
    # 0.5 -> 0.05 -> 0.005 for 1 -> 4 -> 8: a least-squares factor of about 2.8 per digit
    assert 2.0 < cd["cost_factor_per_digit"] < 4.0


def test_the_study_mounts_as_a_subcommand():
    p = argparse.ArgumentParser()
    add_study_parser(p.add_subparsers(dest="command"))
    args = p.parse_args(["study", "accuracy", "--quick", "--out", "x"])
    assert args.quick and args.out == "x" and args.func is A.main


def test_density_condition_scales():
    """m W(0) = rho0 on the hexagonal lattice: h^2 = sigma f(0) sqrt(3)/2 d^2."""
    assert math.isclose(A.density_condition_scale("cubic_spline"), math.sqrt(10 / (7 * math.pi) * math.sqrt(3) / 2))
    assert 1.0 < A.density_condition_scale("lucy") < 1.2
