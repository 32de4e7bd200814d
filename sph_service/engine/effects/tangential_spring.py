"""Effect ``tangential_spring``: static friction, a tangential spring per contact capped
by the Coulomb limit mu_f F_n (Cundall & Strack 1979; Luding 2008 sec. 2.2 for the
spring's projection into the current tangent plane; docs/contact.md sec. 5).

F_n is the SPH pressure pair force of (11). The spring xi of each contact is kept in
a per-grain table keyed by the partner's grain id (effects/contact_history.py; a
mirror wall w: -1 - w, bottom particle b: -1 - 64 - b), so it survives the
neighbour-list rebuilds and, being ``permute=True`` fields, the permutation into
cell order. A row holds ``slots`` contacts; a fuller row is reported (cstate[0]) and
the Simulation grows the table (1.5 x the need) before the next step. k_t = kappa_t
k_eq with k_eq = BETA m c_s^2/d^2 (the lattice whose bulk stiffness is the SPH
packing's); gamma_t = 2 zeta_t sqrt(m_t k_t). Replaces the regularised ``friction``
(a scene naming both is refused). Its booking is the law's dissipation per step,
f_t.v_t dt + the change of the stored spring energy (<= 0 at every step); the stored
energy k_t |xi|^2/2 is a potential term of Simulation.energy() (``contact_spring``).
"""

from __future__ import annotations

from .base import Booking, Call, Effect, Field, Param
from .contact_laws import tangential_spring as tangential_spring_law

#: the contact table's fields (shared with rolling_resistance: declared by both)
TABLE_FIELDS = (
    Field("c_keys", ("n", "slots"), "contact table: partner keys (grain ids; walls < 0) [-]", dtype="int",
          permute=True, state=True),
    Field("c_count", ("n",), "contact table: slots in use [-]", dtype="int", permute=True, state=True),
    Field("c_spring", ("n", "slots", 3), "contact table: tangential spring xi [m]", permute=True, state=True),
    Field("c_roll", ("n", "slots", 3), "contact table: rolling spring torque M [N m]", permute=True, state=True),
    Field("c_stamp", ("n", "slots"), "contact table: pass that last saw the contact [-]", dtype="int",
          permute=True, state=True, fill=-1),
    Field("_vs", ("n", "dim"), "workspace: u in cell order [m/s]"),
)  # fmt: skip


def contact_table(scene):
    if scene.contact is None:
        raise ValueError("contact: the contact effects need a [contact] table")
    return scene.contact


#: hook "after_forces" (one call for the contact effects: engine/hooks.py calls a term
#: shared by several effects once): the contact pass over the step's compact list
CONTACT_PASS = Call("sph_service.engine.contact:contact_pass",
                    "n, CSTRUCT, grains, bnd, cells, xs, vs, rs, irs, ps, near, near_n, ctl, cont, dt")


def _with_pressure(spec) -> bool:
    return spec.pressure  # the contact pass runs over the pressure pass's compact list


def configure(scene, put, ctx):
    c = contact_table(scene)
    put("MU_T", c.friction_coefficient)
    put("MU_T_WALL", c.mu_wall)
    put("KAPPA_T", c.kappa_t(scene.dimension))
    put("ZETA_T", c.tangential_damping)


def describe(scene, ctx) -> str:
    c = contact_table(scene)
    return (f"spring + Coulomb cap: mu_f = {c.friction_coefficient:.4g}, wall {c.mu_wall:.4g}, "
            f"k_t = {c.kappa_t(scene.dimension):.4g} k_eq, zeta_t = {c.tangential_damping:.3g}")  # fmt: skip


EFFECT = Effect(
    name="tangential_spring",
    description="static friction: a tangential spring per contact capped by mu_f F_n, history keyed by grain ids",
    needs=("pressure",),
    fields=TABLE_FIELDS,
    params=(
        Param("MU_T", "-", "grain-grain friction coefficient mu_f (static = dynamic)", source="Cundall & Strack 1979"),
        Param("MU_T_WALL", "-", "grain-wall and grain-bottom-row friction coefficient"),
        Param("KAPPA_T", "-", "tangential stiffness k_t / k_eq (1/3 discs, 2/7 spheres)",
              source="Schaefer, Dippel & Wolf 1996"),
        Param("ZETA_T", "-", "tangential damping ratio zeta_t, gamma_t = 2 zeta_t sqrt(m_t k_t)"),
    ),  # fmt: skip
    terms={"contact_law": tangential_spring_law, "after_forces": CONTACT_PASS},
    term_when={"after_forces": _with_pressure},
    booking=(Booking("work_tangential", "dissipation of the tangential springs: work + change of their energy (<= 0)"),),
    reference="sph_service.testing.reference.contact_pass_reference",
    spec_flag="tangential_spring",
    configure=configure,
    describe=describe,
    source="Cundall & Strack 1979 (Geotechnique 29:47); Luding 2008 (Granular Matter 10:235) sec. 2.2",
    extra={"excludes": ("friction",)},
)
