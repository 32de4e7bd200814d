"""A domain top that grains can leave is a scene error, caught before the run.

The engine stops a run when a grain leaves the domain box (stepper status
OUT_OF_DOMAIN); the domain's top is open (no wall), so a scene whose top is too low
fails at run time -- the frictionless a = 4 column lost a grain through its 1.63 m
top (3.0 H_i) at 1.34 s (issue 12). No finite open top is safe in general: with
total energy E (kinetic + potential above the floor + stored), a model that does not
create energy bounds every grain's height by E / (m g) = N y_cm + ..., far above any
practical domain, and a model that creates energy (the composite derivative, the
bottom row's fit, docs/model.md findings 2-3) has no bound at all. The check is therefore
a stated *rule*, derived from what the collapses reach:

* open top above the column's top edge by at least ``EJECT_DISSIPATIVE`` x H_top
  (1: a grain leaving the collapse at the free-fall speed of the column's top,
  sqrt(2 g H_top), rises H_top) when the scene damps normal impacts
  (:func:`contact_damping` "normal": ``restitution`` with e < ``E_ALMOST_ELASTIC``);
* by ``EJECT_ELASTIC`` x H_top (2.5) when its contacts dissipate only tangentially
  ("tangential": ``friction`` or ``tangential_spring`` with a friction coefficient > 0,
  ``rolling_resistance`` with mu_r > 0, and no normal damping) or not at all ("none":
  almost elastic; the paper's mu = 0.01 gives restitution 0.994; the a = 4 column's
  grain passed 2.0 H_top above the column's top; 2.5 is that with a 25 % margin).
  Friction does not slow a grain bouncing off a wall or the floor head-on: the
  lab-scale frictional a = 2 column (3,720 grains) lost grains through a top 1.03 H_top
  above it in two of three packings (at 2.95 and 3.14 s), so the tangential class no
  longer gets the dissipative rule (measured with the 2.5 x top: docs/contact.md sec. 11);
* plus 2 d in every case (the grain's own size and the cell grid's edge).

The elastic rule is an extrapolation beyond the columns it was measured on, and it
failed on larger ones: collapse_a4 (312 grains) lost a grain at 1.60 s even with the
2.0 m top the rule accepted (docs/contact.md section 11), and the paper-faithful lab
columns (40 grains a layer, 920 and 1,880 grains) lost grains through a top 3.5 H_top
above them (docs/collapse.md). It is therefore applied only up to
``ELASTIC_RULE_MAX_GRAINS`` (152: collapse_a2, the largest almost elastic column that
ran to its end time with it; collapse_a05, collapse_a1 and paper_collapse did too). A larger almost elastic scene is accepted
only with its top at the **energy bound**: no grain's centre can rise above
y_floor + E / (m g), with E = sum_i m g (y_i - y_floor) + m |u_i|^2 / 2 the initial
energy above the floor, if the model does not create energy (the analytic derivative's
bottom-row fit creates a few per cent, docs/model.md finding 3; the bound is then not
rigorous either, and a grain that still leaves stops the run with the divergence
message). Otherwise it is refused with that reason. At lab scale that top is 150-600 m
(a = 0.5-1) and more; it costs no grid cells (the neighbour grid stops at
geometry.grid_top), only the grains that rise that high share its top row.

A closed top (a mirror wall; not in the schema yet) would make the check unnecessary.
The scene schema runs it (sph_service/scene/schema.py, Scene._check): such a scene does not load.
"""

from __future__ import annotations

#: rise above the column's top, in units of its height, for dissipative contacts [-]
EJECT_DISSIPATIVE = 1.0
#: ... and for almost elastic contacts (no friction, no contact dissipation) [-]
EJECT_ELASTIC = 2.5
#: the largest almost elastic column that ran to its end with the EJECT_ELASTIC rule's
#: top: collapse_a2, 8 grains a layer x 19 layers (collapse_a4, 312 grains, did not)
ELASTIC_RULE_MAX_GRAINS = 152
#: effects that can dissipate at contacts, when their coefficients say so (contact_dissipation)
DISSIPATIVE_EFFECTS = frozenset({"friction", "tangential_spring", "rolling_resistance", "restitution"})
#: a normal restitution at or above this is almost elastic [-]: the restitution of the
#: paper's Pi_ij alone (mu = 0.01, README: 0.994), the contacts of the scenes the elastic
#: rule was measured on. Pi_ij itself (effect ``dissipation``) never makes a scene
#: dissipative here: its restitution at other mu is not known before a run.
E_ALMOST_ELASTIC = 0.994


def contact_dissipation(scene) -> list[str]:
    """The reasons a scene dissipates at contacts, one per named effect whose
    coefficients make it dissipate (empty: almost elastic): ``friction`` (regularised
    Coulomb) or ``tangential_spring`` with a grain-grain or wall friction coefficient
    > 0; ``rolling_resistance`` with mu_r > 0; ``restitution`` with e < E_ALMOST_ELASTIC.
    An effect named with a coefficient that makes it conservative (mu = 0, mu_r = 0,
    e >= 0.994) does not count."""
    named = set(scene.effects)
    out = []
    fr = getattr(scene, "friction", None)
    if "friction" in named and fr is not None and max(fr.mu, fr.mu_wall) > 0.0:
        out.append(f"friction (mu_f = {fr.mu:g}, wall {fr.mu_wall:g})")
    c = getattr(scene, "contact", None)
    if c is not None:
        mu, mu_w = c.friction_coefficient or 0.0, c.mu_wall or 0.0
        if "tangential_spring" in named and max(mu, mu_w) > 0.0:
            out.append(f"tangential_spring (mu_f = {mu:g}, wall {mu_w:g})")
        if "rolling_resistance" in named and (c.rolling_coefficient or 0.0) > 0.0:
            out.append(f"rolling_resistance (mu_r = {c.rolling_coefficient:g})")
        if "restitution" in named and c.restitution is not None and c.restitution < E_ALMOST_ELASTIC:
            out.append(f"restitution (e = {c.restitution:g})")
    return out


def contact_damping(scene) -> str:
    """The rule's class of a scene's contacts: "normal" when a named effect damps normal
    impacts (``restitution`` with e < E_ALMOST_ELASTIC), "tangential" when its contacts
    dissipate otherwise (:func:`contact_dissipation`: friction, tangential spring,
    rolling resistance), "none" when they are almost elastic."""
    reasons = contact_dissipation(scene)
    if any(r.startswith("restitution") for r in reasons):
        return "normal"
    return "tangential" if reasons else "none"


#: rise above the column's top per class of contact_damping, in units of its height [-]
EJECT = {"normal": EJECT_DISSIPATIVE, "tangential": EJECT_ELASTIC, "none": EJECT_ELASTIC}


def required_domain_top(column_top: float, d: float, damping: str) -> float:
    """Lowest open domain top [m] the rule accepts for a column whose top edge is
    ``column_top`` [m] above the bottom row's centres, grain diameter d [m], contacts of
    the class ``damping`` (:func:`contact_damping`: "normal", "tangential" or "none")."""
    if column_top <= 0.0 or d <= 0.0:
        raise ValueError("domain check: column_top and d must be > 0")
    if damping not in EJECT:
        raise ValueError(f"domain check: damping {damping!r} must be one of {', '.join(EJECT)}")
    return column_top * (1.0 + EJECT[damping]) + 2.0 * d


def energy_bound_top(y, v, floor: float, g: float) -> float:
    """Highest centre height [m] one grain can reach when all the energy above the
    floor goes into it (a model that does not create energy): floor + sum (y_i - floor)
    + sum |v_i|^2 / (2 g), for grain centres y [m] (array), velocities v [m/s] (N x D),
    floor [m], gravity g [m/s^2]. Equal masses."""
    import numpy as np

    if g <= 0.0:
        raise ValueError("domain check: g must be > 0")
    y = np.asarray(y, float)
    v = np.asarray(v, float).reshape(y.shape[0], -1)
    return float(floor + (y - floor).sum() + (v * v).sum() / (2.0 * g))


def domain_top_problem(scene) -> str | None:
    """None when grains cannot leave through the scene's top by the rule above, else
    the error message, naming the field and the value it needs. Only scenes that set
    grains in motion are checked (a gate that opens, or an initial velocity); scenes
    without gravity or not standing on a floor (clusters) are not."""
    from ..assembly.geometry import build_layout

    if scene.gravity is None or scene.geometry.kind == "cluster" or scene.dimension == 1:
        return None
    if "gate" not in scene.effects and scene.geometry.velocity is None:
        return None
    try:
        lay = build_layout(scene)
    except ValueError:
        return None  # a layout that cannot be built is the builder's error (SceneError there)
    vert = scene.dimension - 1
    d = scene.material.grain_diameter
    column_top = float(lay.x[:, vert].max()) + 0.5 * d
    top = float(lay.domain_hi[vert])
    damping = contact_damping(scene)
    n = lay.x.shape[0]
    if damping == "none" and n > ELASTIC_RULE_MAX_GRAINS:
        import numpy as np

        floor = float(lay.x[:, vert].min()) - 0.5 * d
        v = np.zeros_like(lay.x) if scene.geometry.velocity is None else np.broadcast_to(
            np.asarray(scene.geometry.velocity, float), lay.x.shape)
        bound = energy_bound_top(lay.x[:, vert], v, floor, float(np.linalg.norm(scene.gravity.g))) + 0.5 * d + 2.0 * d
        if top >= bound:
            return None
        return (
            f"geometry.domain_height: {top:.4g} m lets grains leave through the open top: {n} grains with almost "
            f"elastic contacts (no friction or contact damping) are more than the {ELASTIC_RULE_MAX_GRAINS} the "
            f"rule of {EJECT_ELASTIC} x the column's height held for (collapse_a4 lost a grain through 3.6 x, the "
            f"lab-scale columns through 3.5 x: docs/contact.md sec. 11); only the energy bound, >= {bound:.4g} m, keeps them in. Raise the top to "
            f"it or name a contact-dissipating effect ({', '.join(sorted(DISSIPATIVE_EFFECTS))} with a friction "
            f"or rolling coefficient > 0 or e < {E_ALMOST_ELASTIC:g}) (sph_service/contact/domain_check.py)"
        )
    need = required_domain_top(column_top, d, damping)
    if top >= need:
        return None
    reasons = ", ".join(contact_dissipation(scene))
    kind = {"normal": f"dissipative ({reasons})", "tangential": f"only tangentially dissipative ({reasons}; no "
            "normal damping: restitution with e < 0.994)", "none": "almost elastic (no friction or contact damping)"}[damping]
    return (
        f"geometry.domain_height: {top:.4g} m lets grains leave through the open top; a column "
        f"{column_top:.4g} m tall with {kind} contacts needs >= {need:.4g} m "
        f"(sph_service/contact/domain_check.py)"
    )
