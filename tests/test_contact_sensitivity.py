"""The sensitivity study's reduction (sph_service.contact.sensitivity, docs/contact.md "What
sets the deposit's shape"): a hand-built configuration's snapshot against values worked
out by hand, the rest time of a sampled kinetic-energy series, and hand-built rows through
``reduce`` into the generated table (sph_service.docs.contact_sensitivity). No simulation
runs here: the collapse itself is the lab contact scene, tested elsewhere."""

from __future__ import annotations

import math

import numpy as np
import pytest


def test_snapshot_of_a_hand_built_deposit_and_one_far_grain():
    from sph_service.contact.sensitivity import snapshot

    # d = 1: a deposit of five touching grains (bottom row x = 0.5, 1.5, 2.5; top x = 0.5, 1.5 at
    # y = 1.5) and one grain at x = 6.5, far from it, moving at 1 m/s (m = 2: KE = 1 J/m)
    x = np.array([[0.5, 0.5], [1.5, 0.5], [2.5, 0.5], [0.5, 1.5], [1.5, 1.5], [6.5, 0.5]])
    v = np.zeros_like(x)
    v[5, 0] = 1.0
    s = snapshot(x, v, None, 2.0, 0.0, 1.0, L_i=2.0, H_i=2.0, threshold=0.5)
    # closed forms: pytest.approx's default is round-off room (tests/conftest.py); measured 0 (2026-12-18)
    assert s["front"] == pytest.approx((3.0 - 2.0) / 2.0)  # deposit front edge 2.5 + d/2
    assert s["wall_height"] == pytest.approx((1.5 + 0.5) / 2.0)  # top edge in the first bin, over H_i
    assert s["farthest_over_front"] == pytest.approx(((7.0 - 2.0) / 2.0) / 0.5)
    assert s["kinetic_over_threshold"] == pytest.approx(1.0 / 0.5)
    assert s["outside_fraction"] == pytest.approx(1.0) and s["outside_grains"] == 1
    # the flank below the peak has one bin between 15 % and 85 % of the height: fewer than 3, angle 0
    assert s["repose_deg"] == 0.0


def test_rest_from_is_the_first_sample_that_stays_below_the_threshold():
    from sph_service.contact.sensitivity import rest_from

    assert rest_from([(0.25, 5.0), (0.5, 0.5), (0.75, 2.0), (1.0, 0.3), (1.25, 0.2)]) == 1.0
    assert rest_from([(0.25, 0.5), (0.5, 1.5)]) is None  # above at the end: not at rest
    assert rest_from([(0.25, 0.9)]) == 0.25


def _row(case: str, seed: int, front: float, wall: float, a: float = 1.0) -> dict:
    mark = {"front": front, "wall_height": wall, "farthest_over_front": 2.0, "kinetic_over_threshold": 100.0 * seed,
            "outside_fraction": 0.5, "outside_grains": seed, "repose_deg": 20.0}  # fmt: skip
    late = {**mark, "front": front + 0.5, "kinetic_over_threshold": 0.004 * seed if case == "e_0.5" else 100.0 * seed}
    return {"case": case, "a_nominal": a, "a": a, "seed": seed, "per_layer": 10, "grains": 120, "tau_s": 0.1,
            "marks": {"6": dict(mark), "12": late},
            "rest_from_tau": 4.0 if case == "e_0.5" else None}  # fmt: skip


def _doc():
    from sph_service.contact.sensitivity import reduce

    rows = [_row("base", 1, 1.0, 0.96), _row("base", 2, 1.2, 0.94),
            _row("e_0.5", 1, 2.0, 0.80), _row("e_0.5", 2, 2.0, 0.80)]  # fmt: skip
    return {"rows": rows, "aggregates": reduce(rows),
            "runs": [{"commit": "0123456789abcdef", "dirty": False, "rows_run": 4, "wall_s": 12.0,
                      "load_average_start": [3.0], "load_average_end": [4.0]}]}  # fmt: skip


def test_reduce_takes_seed_statistics_shifts_from_base_and_the_rods_scaling():
    doc = _doc()
    base, e05 = doc["aggregates"]  # CASES order: base first
    # closed forms: pytest.approx's default is round-off room (tests/conftest.py); measured 0 to 3e-17 (2026-12-18)
    assert (base["case"], e05["case"]) == ("base", "e_0.5")
    f6 = base["marks"]["6"]["front"]
    assert f6["mean"] == pytest.approx(1.1) and f6["n"] == 2
    assert f6["std"] == pytest.approx(math.sqrt(0.02))  # sample sd of 1.0 and 1.2: 0.1 sqrt 2
    assert e05["shift_from_base"]["12"]["front"] == pytest.approx(2.5 - 1.6)
    assert e05["shift_from_base"]["12"]["wall_height"] == pytest.approx(0.80 - 0.95)
    # its standard error: sqrt(sd_e^2/2 + sd_base^2/2), the e = 0.5 seeds identical (sd 0)
    assert e05["shift_se"]["12"]["front"] == pytest.approx(math.sqrt(0.02 / 2))
    assert (base["n_rest"], e05["n_rest"], e05["rest_from_tau"]) == (0, 2, 4.0)
    # arXiv:1512.05180 at a = 1: front 3.25 a^0.96 = 3.25, H_inf/H_i = 1/1.42 (inside the fit's range)
    assert e05["rods"]["front"] == pytest.approx(3.25) and e05["rods"]["height"] == pytest.approx(1 / 1.42)
    assert e05["rods"]["in_range"] and e05["lube_front"] == pytest.approx(1.2)  # Lube et al. 2005: 1.2 a


def test_table_shows_means_spreads_gaps_and_rest():
    from sph_service.docs.contact_sensitivity import run_line, table_by_aspect

    text = table_by_aspect(_doc())
    lines = text.splitlines()
    assert lines[0].startswith("**a = 1** (built 1.000; seeds 1, 2)") and "front 3.25, H_inf/H_i 0.70" in lines[0]
    base = next(r for r in lines if r.startswith("| glass set"))
    e05 = next(r for r in lines if r.startswith("| e |"))
    cells = [c.strip() for c in base.split("|")[1:-1]]
    assert cells[2] == "1.10 ± 0.14 → 1.60 ± 0.14"
    assert cells[3] == f"{100 * (1.1 - 3.25) / 3.25:+.0f} %"  # -66 %
    assert cells[4] == "0.95 ± 0.01 → 0.95 ± 0.01" and cells[5] == "(base)"
    assert cells[7] == "150 → 150" and cells[8] == "0.50 (1.5)" and cells[10] == "–"
    cells = [c.strip() for c in e05.split("|")[1:-1]]
    assert cells[5] == "+0.90 ± 0.10 / -0.15 ± 0.01" and cells[10] == "4.00 (2/2 seeds)"
    assert cells[7] == "150 → 0.006"  # below 10 the energy ratio keeps 2 digits, not a rounded 0
    assert run_line(_doc()) == ("4 runs stored (120 grains); commit `0123456789ab`: 4 runs, 12 s wall, "
                                "1-min load 3.0 → 4.0")


def test_unknown_case_is_refused_with_its_name(tmp_path, capsys):
    from sph_service.contact.sensitivity import main

    with pytest.raises(SystemExit):
        main(["--out", str(tmp_path / "s.json"), "--cases", "base,mu_q_2"])
    assert "mu_q_2" in capsys.readouterr().err and not (tmp_path / "s.json").exists()
