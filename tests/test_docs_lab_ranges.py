"""The lab target tables say when a comparison lies outside the range a laboratory
family states its fit for (issue 12, step "honest targets"): the rods' runout fit
3.25 a^0.96 holds for 0.65 < a < 1.5 (arXiv:1512.05180, as issue 12 states it), and
below a = 0.65 the family states H_inf = H_i instead. The summary is built by
sph_service.study.lab_series.merge from hand-made rows whose numbers are chosen so
that every expected value follows from the construction, then rendered by
sph_service.docs.lab.
"""

from __future__ import annotations

import pytest

D = 0.016  # [m], the lab scenes' grain diameter (sph_service.contact.lab_scenes.D)
L_I = 40.5 * D  # [m], 40 grains a layer


def _row(variant: str, a: float, seed: int, front: float, height_over_H_i: float) -> dict:
    """A finished lab row at aspect ratio a with the given normalised front and final
    height at the closed end over H_i; its highest top edge is 3 H_i (a grain in flight),
    which the height comparison must not read."""
    H_i = a * L_I
    return {"name": f"lab_{variant}_a{a:g}_s{seed}", "variant": variant, "a_nominal": a, "seed": seed,
            "aspect_ratio": a, "status": "done", "came_to_rest": True, "time_to_rest_after_gate_tau": 3.0,
            "normalised_runout_front": front, "normalised_runout_farthest": 1.2 * front,
            "final_height_over_H_i": 3.0, "final_height_over_L_i": 3.0 * a,  # a grain in flight at the end
            "wall_height_over_H_i": height_over_H_i, "repose_deg": 23.0, "initial_runout": L_I,
            "initial_height": H_i, "profile": [[0.0, height_over_H_i], [1.0, 0.5]]}  # fmt: skip


def _summary():
    from sph_service.study.lab_series import merge

    rows = []
    for seed in (1, 2):
        # a = 0.5 (outside the rods' fit): 'contact' keeps its top within half a grain,
        # 'friction' loses two grains' height; both with a front far below the extrapolation
        rows.append(_row("contact", 0.5, seed, 0.5, 1.0 - 0.5 * D / (0.5 * L_I)))
        rows.append(_row("friction", 0.5, seed, 0.5, 1.0 - 2.0 * D / (0.5 * L_I)))
        # a = 1 (inside): front 10 % short of 3.25 (met), and 40 % short (missed)
        rows.append(_row("contact", 1.0, seed, 0.9 * 3.25, 1.0))
        rows.append(_row("friction", 1.0, seed, 0.6 * 3.25, 1.0))
    return merge(None, {"rows": rows, "runs": []})


def test_rods_statement_says_where_the_fit_holds():
    from sph_service.contact.lab_scalings import rods_statement, runout_2d_rods

    below, edge, inside, upper = (rods_statement(a) for a in (0.5, 0.65, 0.66, 2.0))
    assert not below["in_range"] and below["height_over_H_i"] == 1.0 and "outside" in below["note"]
    assert not edge["in_range"]  # the fit is stated for 0.65 < a: the edge itself is outside
    assert inside["in_range"] and inside["height_over_H_i"] is None and inside["note"] == ""
    assert upper["in_range"] and upper["fit"].startswith("3.80 a^0.73")
    # the value below the range is the lower branch extrapolated, as before (round-off: measured 0)
    assert float(runout_2d_rods(0.5)) == pytest.approx(3.25 * 0.5**0.96, rel=1e-12)


def test_summary_marks_out_of_range_comparisons_and_judges_the_height_instead():
    doc = _summary()
    by = {(v, g["a_nominal"]): g for v, gs in doc["aggregates"].items() for g in gs}
    # the rel bounds below are round-off room on closed forms: measured 0 to 1.4e-16 (2026-12-18)
    for v in ("contact", "friction"):
        lo, hi = by[(v, 0.5)], by[(v, 1.0)]
        assert lo["scaling"]["rods_in_range"] is False and hi["scaling"]["rods_in_range"] is True
        fr = lo["targets"]["front_vs_rods"]
        assert fr["in_range"] is False and fr["met"] is None  # neither met nor missed
        assert fr["deviation"] == pytest.approx(0.5 / (3.25 * 0.5**0.96) - 1.0, rel=1e-12)  # still recorded
        assert hi["targets"]["height_vs_rods"] is None  # the family states a runout there
    assert by[("contact", 1.0)]["targets"]["front_vs_rods"]["met"] is True
    assert by[("contact", 1.0)]["targets"]["front_vs_rods"]["deviation"] == pytest.approx(-0.10, rel=1e-12)
    assert by[("friction", 1.0)]["targets"]["front_vs_rods"]["met"] is False
    hv_ok = by[("contact", 0.5)]["targets"]["height_vs_rods"]
    hv_bad = by[("friction", 0.5)]["targets"]["height_vs_rods"]
    assert hv_ok["deficit_grains"] == pytest.approx(0.5, rel=1e-9) and hv_ok["met"] is True
    assert hv_bad["deficit_grains"] == pytest.approx(2.0, rel=1e-9) and hv_bad["met"] is False


def test_generated_tables_say_outside_the_range_and_what_the_family_states():
    from sph_service.docs import lab

    doc = _summary()
    targets = lab.targets(doc).splitlines()
    row = {(c[1].strip(), c[2].strip()): c for c in (line.split("|") for line in targets[2:])}
    lo, hi = row[("contact", "0.5")], row[("contact", "1")]
    assert "not a target" in lo[3] and "(missed)" not in lo[3] and "(met)" not in lo[3]
    assert "0.98 (0.5 d below H_i) (met)"  # 1 - 0.5 d / (20.25 d) in lo[4]
    assert "**0.90 (2.0 d below H_i)** (missed)" in row[("friction", "0.5")][4]
    assert hi[3].strip() == "-10% (met)" and hi[4].strip() == ""
    assert row[("friction", "1")][3].strip() == "**-40%** (missed)"
    side = lab.side_by_side(doc)
    (r05,) = [line for line in side.splitlines() if line.startswith("| 0.5 ")]
    (r1,) = [line for line in side.splitlines() if line.startswith("| 1 ")]
    assert "extrapolated" in r05 and "H_inf = H_i" in r05 and "extrapolated" not in r1
    misses = lab.misses("contact")(doc)
    assert "outside the fit's range 0.65 < a < 1.5, not a target" in misses
    assert ("where the family states H_inf/H_i = 1: height at the wall 0.98 H_i, 0.5 d below H_i "
            "(within one grain)") in misses
    assert "is 10% short" not in misses  # a met target is not listed as a miss
    assert "(extrapolated)" in lab.variant_table("contact")(doc).splitlines()[2]



def test_size_effect_table_states_the_ensembles_and_the_deviation_from_the_rods():
    """benchmarks/lab_size_effect.py's table (sph_service.docs.lab.size_effect) from
    hand-made rows reduced by the lab series' own aggregate: at 40 d two seeds with
    fronts 2.0 and 2.4 (mean 2.20, sd 0.28) against the rods' 3.25 a^0.96 = 3.25 at a = 1
    (-32 %), at 80 d one seed with front 3.25 (+0 %); sizes in increasing order."""
    from sph_service.docs import lab
    from sph_service.study.lab_series import aggregate

    def size(rows):
        for r in rows:
            r.update(n_particles=10, case_cpu_s=5.0, code_version="abcdef0123", load_average_start=1.0)
        return {"rows": rows, "aggregate": aggregate(rows)["contact"][0]}

    doc = {"variant": "contact", "a_nominal": 1.0,
           "sizes": {"80": size([_row("contact", 1.0, 1, 3.25, 0.9)]),
                     "40": size([_row("contact", 1.0, 1, 2.0, 0.9), _row("contact", 1.0, 2, 2.4, 0.9)])}}
    lines = lab.size_effect(doc).splitlines()
    assert lines[2].startswith("| 40 d | 2 (10 grains) |") and lines[3].startswith("| 80 d | 1 (10 grains) |")
    assert "| 2.20 ± 0.28 | 3.25: -32% |" in lines[2] and "| 2 of 2 |" in lines[2]
    assert "| 3.25 (1 seed) | 3.25: +0% |" in lines[3] and "| 1 of 1 |" in lines[3]
    assert "code versions abcdef0" in lines[-1]
