"""The domain-top check's dissipative class is coefficient-based (issue 12 follow-up,
sph_service/contact/domain_check.py): a scene dissipates at contacts when a named effect's
coefficients make it dissipate, not because the effect is named."""

from __future__ import annotations

import pytest

from sph_service.contact.domain_check import E_ALMOST_ELASTIC, contact_damping, contact_dissipation, domain_top_problem
from sph_service.scene import load_scene
from sph_service.scene.loading import SceneError

CONTACT = ["gravity", "pressure", "dissipation", "rotation", "tangential_spring", "rolling_resistance", "restitution",
           "mirror_walls", "bottom_particles", "gate", "relaxation"]  # fmt: skip


def contact_scene(mu, mu_r, e, top):
    """collapse_a2's column (152 grains, top edge 0.271 m above the bottom row) with the contact effects."""
    return load_scene("collapse_a2", {"effects": CONTACT, "geometry.domain_height": top, "contact.friction_coefficient":
                                      mu, "contact.rolling_coefficient": mu_r, "contact.restitution": e})  # fmt: skip


def test_named_contact_effects_with_conservative_coefficients_are_almost_elastic():
    """The contact effects named with mu_f = 0, mu_r = 0, e = 1 dissipate nothing: the
    column is checked by the almost elastic rule (top >= 3.5 H_top + 2 d = 0.98 m for
    collapse_a2, H_top = 0.271 m) and a 0.9 m top (which the dissipative rule,
    2 H_top + 2 d = 0.5745 m, accepts) is refused; the name-based check accepted it. Any one coefficient that
    dissipates (mu_f, mu_r > 0, or e below 0.994) puts it in a dissipative class, named
    in the reasons; only e below 0.994 (a normal damping) earns the dissipative rule's
    lower top, tangential dissipation alone keeps the 2.5 H_top of the elastic rule (the
    lab-scale frictional a = 2 column lost grains through 1.03 H_top)."""
    with pytest.raises(SceneError, match=r"geometry.domain_height: 0.9 m .* almost elastic .* needs >= 0.98"):
        contact_scene(0.0, 0.0, 1.0, 0.9)
    with pytest.raises(SceneError, match=r"almost elastic"):
        contact_scene(0.0, 0.0, E_ALMOST_ELASTIC, 0.9)  # the paper's Pi_ij restitution: not dissipative
    for mu, mu_r, e, reason, damping in ((0.3, 0.0, 1.0, "tangential_spring", "tangential"),
                                         (0.0, 0.1, 1.0, "rolling_resistance", "tangential"),
                                         (0.0, 0.0, 0.9, "restitution (e = 0.9)", "normal")):  # fmt: skip
        sc = contact_scene(mu, mu_r, e, 1.0)
        assert domain_top_problem(sc) is None and contact_damping(sc) == damping
        (got,) = contact_dissipation(sc)
        assert got.startswith(reason), got
    # only a normal damping earns the dissipative rule; tangential dissipation alone keeps 2.5 H_top
    assert domain_top_problem(contact_scene(0.0, 0.0, 0.9, 0.9)) is None
    with pytest.raises(SceneError, match=r"0.9 m .* only tangentially dissipative \(tangential_spring .* needs >= 0.98"):
        contact_scene(0.3, 0.0, 1.0, 0.9)
    with pytest.raises(SceneError, match=r"0.5 m .* dissipative \(restitution \(e = 0.5\)\) .* needs >= 0.5745 m"):
        contact_scene(0.0, 0.0, 0.5, 0.5)


def test_regularised_friction_with_zero_coefficients_is_almost_elastic():
    """collapse_a4_friction (312 grains) loads with its top; with mu = 0 on grains and
    walls its friction dissipates nothing and the almost elastic class's energy bound
    applies (the scene is refused with that reason)."""
    sc = load_scene("collapse_a4_friction")
    assert contact_dissipation(sc) and domain_top_problem(sc) is None
    over = {"friction.coefficient": 0.0, "friction.wall_coefficient": 0.0}
    with pytest.raises(SceneError, match=r"312 grains with almost elastic .* energy bound"):
        load_scene("collapse_a4_friction", over)
