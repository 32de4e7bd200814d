"""Effect ``rolling_resistance``: the elastic-plastic rolling spring-dashpot of Ai, Chen,
Rotter & Ooi 2011 (Powder Technol. 206:269, model type C; docs/contact.md sec. 6).

Per contact a spring torque M (the contact table's ``c_roll``), M* = rot(M) - k_r w_r dt
capped at mu_r R_r F_n, plus the dashpot -c_r w_r below the cap (none at it: f = 0),
with w_r the relative rolling rate; k_r = 2.25 mu_r^2 R_r^2 k_eq, c_r = eta_r 2
sqrt(I_r k_r), R_r = d/4 between grains and d/2 against a wall. Booking: its
dissipation per step (work + change of |M|^2/(2 k_r), <= 0); the stored energy is part
of ``contact_spring``.
"""

from __future__ import annotations

from .base import Booking, Effect, Param
from .contact_laws import rolling_resistance as rolling_law
from .tangential_spring import TABLE_FIELDS, contact_table
from .tangential_spring import CONTACT_PASS  # the contact pass: one call for the contact effects


def _with_pressure(spec) -> bool:
    return spec.pressure  # the contact pass runs over the pressure pass's compact list


def configure(scene, put, ctx):
    c = contact_table(scene)
    if c.rolling_coefficient is None:
        raise ValueError("contact.rolling_coefficient: effect 'rolling_resistance' needs it")
    put("MU_R", c.rolling_coefficient)
    put("ETA_R", c.rolling_damping)


def describe(scene, ctx) -> str:
    c = contact_table(scene)
    return f"Ai et al. 2011 type C: mu_r = {c.rolling_coefficient}, eta_r = {c.rolling_damping}"


EFFECT = Effect(
    name="rolling_resistance",
    description="rolling resistance: elastic-plastic spring-dashpot on the relative rotation (Ai et al. 2011, C)",
    needs=("rotation", "tangential_spring"),
    fields=TABLE_FIELDS,
    params=(
        Param("MU_R", "-", "rolling resistance coefficient mu_r (plastic limit mu_r R_r F_n)",
              source="Ai et al. 2011"),
        Param("ETA_R", "-", "rolling damping ratio eta_r (Ai et al. 2011 use 0.3)", source="Ai et al. 2011"),
    ),  # fmt: skip
    terms={"contact_law": rolling_law, "after_forces": CONTACT_PASS},
    term_when={"after_forces": _with_pressure},
    booking=(Booking("work_rolling", "dissipation of the rolling springs: work + change of their energy (<= 0)"),),
    reference="sph_service.testing.reference.contact_pass_reference",
    spec_flag="rolling_resistance",
    configure=configure,
    describe=describe,
    source="Ai, Chen, Rotter & Ooi 2011 (Powder Technol. 206:269), model type C",
)
