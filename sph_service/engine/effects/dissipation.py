"""Effect ``dissipation``: Monaghan's artificial dissipation Pi_ij (docs/model.md,
"artificial dissipation"; Monaghan 1992, Annu. Rev. Astron. Astrophys. 30, eq. 4.2):

    Pi_ij = -mu h c_s (u_ij . x_ij) / (rho_bar_ij (r_ij^2 + eps h^2))   (u_ij . x_ij < 0)

and 0 for receding pairs; its force -m Pi_ij grad_i W_ij is a pair term of the
stepper's force pass, and its share of a_i (``a_diss``) is booked by the kicks.
"""

from __future__ import annotations

from ..jit import njit

from .base import Booking, Call, Effect, Field, Param


@njit(cache=True, inline="always")
def dissipation_pair(g_, vdx, inv_den, mu_hc, e0, e1, e2):
    """Grain i's dissipative acceleration from the pair [m/s^2]: the pair's Pi_ij factor
    times g_ = -m dW/dr (or -m (dW/dr)/r with the stored gradients), along e_ij. Only
    approaching pairs (vdx = u_ij . x_ij < 0); a select, not a branch (the sign is
    unpredictable). mu_hc = mu h c_s [m^2/s]."""
    vdx = vdx if vdx < 0.0 else 0.0
    gd = g_ * (-mu_hc * vdx * inv_den)
    return gd * e0, gd * e1, gd * e2


def configure(scene, put, ctx):
    if scene.dissipation is None:  # named without its table: mu = 0
        return
    put("MU", scene.dissipation.mu)
    put("EPS", scene.dissipation.eps)


def describe(scene, ctx) -> str:
    return f"Monaghan: mu = {scene.dissipation.mu}, eps = {scene.dissipation.eps}"


EFFECT = Effect(
    name="dissipation",
    description="Monaghan artificial dissipation Pi_ij (mu, eps)",
    needs=("pressure",),
    fields=(
        Field("a_diss", ("n", "dim"), "dissipation's share of a_i [m/s^2]", state=True),
        Field("_vs", ("n", "dim"), "workspace: u in cell order [m/s]"),
    ),
    params=(
        Param("MU", "-", "Monaghan dissipation coefficient mu", source="Monaghan 1992"),
        Param("EPS", "-", "dissipation regulariser epsilon (in units of h^2)", source="Monaghan 1992"),
    ),
    # hook "pair" (forces.grain_forces): mu h c_s from params[] (P: MU, EPS, then H, C),
    # evaluated once per call of the time loop (a constant part of the arguments)
    terms={"pair": Call(dissipation_pair, "g_, vdx, inv_den, params[P[0]] * params[P[2]] * params[P[3]], e0, e1, e2")},
    reads=("H", "C"),
    booking=(Booking("work_dissipation", "work done by the dissipation forces (<= 0)", share="a_diss"),),
    reference="sph_service.testing.reference.forces_reference (the Pi_ij term)",
    spec_flag="dissipation",
    configure=configure,
    describe=describe,
    source="docs/model.md, artificial dissipation; Monaghan 1992",
)
