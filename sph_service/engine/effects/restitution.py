"""Effect ``restitution``: a normal dashpot calibrated from a coefficient of restitution e
(docs/contact.md sec. 3).

f_d = -2 zeta sqrt(m_eff k_loc) v_n with k_loc = p F_n / delta (F_n ~ delta^p the SPH
pair force near contact: p = 3 with the analytic dW/dr, 2 with the paper's eq. 15),
never pulling (F_n + f_d >= 0). For a power-law contact e depends on zeta and p only;
zeta is found by bisection on the scaled impact equation
(effects/dashpot_calibration.zeta_from_restitution). Booking: its work (<= 0).
"""

from __future__ import annotations

from .base import Booking, Effect, Field, Param
from .contact_laws import normal_dashpot
from .dashpot_calibration import zeta_from_restitution
from .tangential_spring import CONTACT_PASS  # the contact pass: one call for the contact effects

#: exponent p of F_n ~ delta^p near contact, by kernel derivative (measured 2.995 and
#: 2.005, tests/test_contact_laws.py::test_sph_contact_exponent)
EXPONENT = {"analytic": 3.0, "composite": 2.0}


def _with_pressure(spec) -> bool:
    return spec.pressure  # the contact pass runs over the pressure pass's compact list


def configure(scene, put, ctx):
    c = scene.contact
    if c is None or c.restitution is None:
        raise ValueError("contact.restitution: effect 'restitution' needs a [contact] table with restitution")
    p = EXPONENT[scene.kernel.derivative]
    put("ZETA_N", zeta_from_restitution(c.restitution, p))
    put("P_N", p)


def describe(scene, ctx) -> str:
    p = EXPONENT[scene.kernel.derivative]
    return f"normal dashpot for e = {scene.contact.restitution} (F_n ~ delta^{p:g})"


EFFECT = Effect(
    name="restitution",
    description="normal dashpot calibrated from a coefficient of restitution e",
    needs=("pressure",),
    fields=(Field("_vs", ("n", "dim"), "workspace: u in cell order [m/s]"),),
    params=(
        Param("ZETA_N", "-", "normal damping ratio zeta (from e, dashpot_calibration)"),
        Param("P_N", "-", "exponent p of F_n ~ delta^p near contact (3 analytic dW/dr, 2 composite)"),
    ),
    terms={"contact_law": normal_dashpot, "after_forces": CONTACT_PASS},
    term_when={"after_forces": _with_pressure},
    booking=(Booking("work_dashpot", "work done by the normal dashpot (<= 0)"),),
    reference="sph_service.testing.reference.contact_pass_reference",
    spec_flag="restitution",
    configure=configure,
    describe=describe,
    source="dashpot f_d ~ sqrt(m k_loc) v_n (Tsuji et al. 1992 form for a power-law contact); docs/contact.md sec. 3",
)
