"""Laboratory scalings at a few points (values from the cited fits), the domain-top
check on shipped scenes, and the lab-scale scene generator."""

import math
import tomllib

import numpy as np
import pytest

from sph_service.contact import lab_scalings as ls
from sph_service.contact.domain_check import domain_top_problem, required_domain_top
from sph_service.scene.loading import load_scene


# the closed forms below: pytest.approx's default is round-off room (tests/conftest.py), measured 0 to 9e-16
def test_lube_2005():
    assert ls.runout_lube_2005(1.0) == pytest.approx(1.2)
    assert ls.runout_lube_2005(2.0) == pytest.approx(2.4)
    assert ls.runout_lube_2005(8.0) == pytest.approx(1.9 * 4.0)  # 8^(2/3) = 4
    assert ls.runout_lube_2005(4.0) == pytest.approx(1.9 * 4 ** (2 / 3))  # 4.79, issue 12's 4.8
    assert ls.height_lube_2005(0.5) == 1.0 and math.isnan(float(ls.height_lube_2005(2.0)))
    lo, hi = ls.quasi_2d_band(np.array([1.0, 8.0]))
    np.testing.assert_allclose(lo, [1.2, 7.6])
    np.testing.assert_allclose(hi, [1.8, 7.6])


def test_rods():
    assert ls.runout_2d_rods(1.0) == pytest.approx(3.25)
    assert ls.runout_2d_rods(2.0) == pytest.approx(3.80 * 2**0.73)
    assert ls.runout_2d_rods(8.0) == pytest.approx(3.80 * 8**0.73)
    assert ls.height_2d_rods(0.5) == 1.0
    # above a = 0.65: h_0/h = 1.42 a^(2/3) (arXiv:1512.05180, abstract)
    assert float(ls.height_2d_rods(1.0)) == pytest.approx(1.0 / 1.42, rel=1e-12)
    assert float(ls.height_2d_rods(8.0)) == pytest.approx(1.0 / (1.42 * 4.0), rel=1e-12)


def test_balmforth_kerswell():
    assert ls.runout_balmforth_kerswell_2005(4.0, 1.0, "narrow") == pytest.approx(4**0.65)
    assert ls.height_balmforth_kerswell_2005(4.0, 2.0, "wide") == pytest.approx(2 * 4**0.6)
    with pytest.raises(ValueError, match="channel"):
        ls.runout_balmforth_kerswell_2005(1.0, 1.0, "slot")
    with pytest.raises(ValueError, match="aspect ratio"):
        ls.runout_lube_2005(-1.0)
    assert ls.within(1.1, 1.0) and not ls.within(1.3, 1.0)


def test_domain_check_catches_the_frictionless_a4_column():
    """collapse_a4 lost a grain through its 1.63 m top at 1.34 s, and through the 2.0 m
    the old rule accepted at 1.60 s (issue 12, docs/contact.md sec. 11): with either top
    it is a scene error before the run (the schema runs the check), naming the field,
    the reason and the height needed (its energy bound); the shipped scene (85 m) loads.
    The columns the k = 2.5 rule held for (collapse_a2, 152 grains, and smaller) keep it;
    the frictional twin and the paper's scene pass."""
    from sph_service.scene.loading import SceneError

    for top in (1.63, 2.0):
        with pytest.raises(SceneError, match=rf"geometry.domain_height: {top:g} m lets grains leave .* 312 grains "
                                             r"with almost elastic .* energy bound, >= 84.68 m"):
            load_scene("collapse_a4", [f"geometry.domain_height={top}"])
    assert load_scene("collapse_a4").geometry.domain_height == 85.0
    assert domain_top_problem(load_scene("collapse_a4")) is None
    with pytest.raises(SceneError, match=r"geometry.domain_height: 0.9 m lets grains leave .* needs >= 0.98"):
        load_scene("collapse_a2", ["geometry.domain_height=0.9"])  # 152 grains: the k = 2.5 rule
    assert domain_top_problem(load_scene("collapse_a2")) is None
    assert domain_top_problem(load_scene("collapse_a4_friction")) is None
    assert domain_top_problem(load_scene("paper_collapse")) is None
    assert domain_top_problem(load_scene("paper_hydrostatic")) is None  # nothing set in motion
    assert required_domain_top(1.0, 0.01, "normal") == pytest.approx(2.02)
    assert required_domain_top(1.0, 0.01, "tangential") == pytest.approx(3.52)


def test_domain_check_refuses_a_lab_scale_almost_elastic_column_below_the_energy_bound():
    """The paper-faithful lab columns lost grains through a top 3.5 H_top above them
    (docs/collapse.md), beyond the k = 2.5 rule measured on collapse_a4 (312 grains):
    an almost elastic scene with more grains than that is refused unless its top is at
    the energy bound (every grain's potential energy above the floor into one grain),
    with a message naming the field, the reason and the height; with that top it loads.
    A frictional twin passes with that old top: only tangentially dissipative contacts
    get the 2.5 H_top rule at any size (measured at lab scale, docs/contact.md sec. 11)."""
    from sph_service.contact import lab_scenes as lab
    from sph_service.contact.domain_check import ELASTIC_RULE_MAX_GRAINS, energy_bound_top
    from sph_service.scene.loading import SceneError

    _, text, num = lab.scene_toml("paper", 0.5, 1, 40)
    assert num["grains"] > ELASTIC_RULE_MAX_GRAINS
    scene = load_scene(tomllib.loads(text))  # the generator's energy-bound top loads
    old_top = math.ceil(required_domain_top(num["layers"] * lab.SQRT3_2 * lab.D + 0.5 * lab.D, lab.D, "none")
                        / lab.D) * lab.D  # fmt: skip
    with pytest.raises(SceneError, match=r"geometry.domain_height: 1.184 m lets grains leave .* 920 grains with "
                                         r"almost elastic contacts .* energy bound, >= 14\d.\d m"):
        load_scene(tomllib.loads(text.replace(f"domain_height = {num['domain_height']:.4f}",
                                              f"domain_height = {old_top:.4f}")))  # fmt: skip
    _, ftext, fnum = lab.scene_toml("friction", 0.5, 1, 40)
    # only tangentially dissipative: the 2.5 H_top rule at any size, the paper twin's refused top
    assert fnum["domain_height"] == pytest.approx(old_top) and domain_top_problem(load_scene(tomllib.loads(ftext))) is None
    # the bound itself: two grains at rest 1 m and 3 m above a floor at 0.5 m
    assert energy_bound_top([1.0, 3.0], [[0.0, 0.0], [0.0, 0.0]], 0.5, 9.81) == pytest.approx(0.5 + 0.5 + 2.5)
    assert energy_bound_top([1.0], [[0.0, 9.81]], 0.0, 9.81) == pytest.approx(1.0 + 9.81 / 2)
    assert scene.geometry.domain_height == pytest.approx(num["domain_height"])


def test_lab_scenes_load_and_keep_their_grains_inside(tmp_path):
    """Generated paper/friction scenes validate, have L_i >= 40 grains, the aspect ratio
    asked within half a layer, eq. 25's c_s, and pass the domain-top check. c_s and the
    end time are written to 4 decimals (lab_scenes, "%.4f"): off by at most 5e-5 (measured
    1.6e-5 m/s and 2.8e-5 s, 2026-12-18; the bounds were 1e-4 relative until then)."""
    from sph_service.contact import lab_scenes as lab
    from sph_service.engine.kernels import required_sound_speed

    for variant in ("paper", "friction"):
        for a in (0.5, 8.0):
            name, text, num = lab.scene_toml(variant, a, 2, 40)
            scene = load_scene(tomllib.loads(text))
            assert scene.name == name and scene.geometry.per_layer == 40 and scene.geometry.seed == 2
            assert abs(num["a"] - a) <= 0.5 * lab.SQRT3_2 * lab.D / num["L_i"]
            assert scene.material.sound_speed == pytest.approx(required_sound_speed(num["layers"], lab.D, 9.81), abs=5e-5)
            assert domain_top_problem(scene) is None
            assert scene.end_time == pytest.approx(num["gate_time"] + 6 * math.sqrt(num["H_i"] / 9.81), abs=5e-5)
    name, text, _ = lab.scene_toml("contact", 1.0, 1, 40)
    assert "[contact]" in text and '"rotation"' in text
    with pytest.raises(ValueError, match="variant"):
        lab.scene_toml("dem", 1.0, 1, 40)
