"""Effect ``pressure``: density by summation (10) or by continuity (docs/model.md 5,
engine/continuity.py), the EOS (5) with P >= 0, and the pressure force (11).

The pressure force is the stepper's pair loop itself (stepper.force_pass): every other
pair term (dissipation, friction, the next contact laws) reads that loop's pair
geometry. Its compiled terms live in engine/eos.py, engine/pairs.py and
engine/continuity.py, which other modules share.

**The pair form's share beyond the gradient** (issue 13, energy budget). With density
summation (10) the internal energy sum_i m e(rho_i), e' = P/rho^2, changes at the rate
sum_i sum_j m^2 (P_i/rho_i^2) u_ij . grad_i W_ij, so the force that derives from it is
the variational form -sum_j m (P_i/rho_i^2 + P_j/rho_j^2) grad_i W_ij (exactly, with the
analytic derivative of W). The paper's form (11), -sum_j m (P_i + P_j)/(rho_i rho_j)
grad_i W_ij, differs from it by

    a_pform,i = -sum_j m [(P_i + P_j)/(rho_i rho_j) - P_i/rho_i^2 - P_j/rho_j^2] grad_i W_ij
              = -sum_j m (rho_i - rho_j)(P_i/rho_i - P_j/rho_j)/(rho_i rho_j) grad_i W_ij,

second order in the neighbours' density difference, over the grain pairs (a mirror
ghost has rho_g = rho_i, P_g = P_i: no share; the bottom row's is booked by
bottom_particles as ``work_bottom_excess``). No stored energy pays for its work; the
kicks book it (``work_pair_form`` [J], 2D: J/m) so that ``unaccounted`` keeps its
meaning, the step error. It is a share of the force the grains already feel, not an
extra force: the paper's force is unchanged. Only compiled in (field ``a_pform``
allocated) with density summation and the analytic derivative: with the paper's
composite derivative no pair term is a gradient (docs/model.md finding 2), and with
density by continuity, d rho_i/dt = rho_i sum_j (m/rho_j) u_ij . grad_i W_ij, the
internal energy pays for (11) itself. Plain reference:
testing.reference.pair_form_excess_reference.
"""

from __future__ import annotations


from ..continuity import CONTINUITY, continuity_start
from ..eos import density_from_pressure, pressure
from ..jit import prange
from ..kernels import DERIV_ANALYTIC, pair_gradient
from ..pairs import list_neighbours, pair_sums
from ..twins import compile_twins
from .base import Booking, Call, Effect, Field, Param


def _continuity(spec) -> bool:
    return spec.pressure and spec.density == CONTINUITY


def books_pair_form(spec) -> bool:
    """Whether the pair form's share beyond the gradient is computed and booked
    (module docstring): pressure on, density summation, analytic derivative."""
    return spec.pressure and spec.density != CONTINUITY and spec.derivative == DERIV_ANALYTIC


def _pair_form_excess(S, C, n, x, rho, p, xs, rs, irs, ps, nbr, nbr_n, nbr_f, out):
    """After a force pass: out[i] = a_pform,i [m/s^2] (module docstring) over the grain
    entries (s >= 0, cell order: xs, rs, irs = 1/rho, ps) of row i of the step's pair list ``nbr``
    (pairs.pair_sums' compact list). S, C: the stepper's structural and numeric tuples
    (read by position: DIM, KERNEL, DERIV, PAIR_F; m, 1/h, 1/h^(D+1), d/h, tiny^2). A
    coincident pair (r below 1e-12 h) is left out (the analytic derivative is 0 there).
    One division per pair (1/r; 1/rho_j from irs): the divider bounds such loops
    (forces.py)."""
    DIM = S[0]
    KERNEL = S[2]
    DERIV = S[3]
    PAIR_F = S[8]
    m = C[0]
    for i in prange(n):
        a0 = 0.0
        a1 = 0.0
        a2 = 0.0
        rhoi = rho[i]
        inv_rhoi = 1.0 / rhoi
        pri = p[i] * inv_rhoi
        for k in range(nbr_n[i]):
            s = nbr[i, k]
            if s < 0:
                continue  # a boundary particle (module docstring)
            e0 = x[i, 0] - xs[s, 0]
            e1 = x[i, 1] - xs[s, 1] if DIM > 1 else 0.0
            e2 = x[i, 2] - xs[s, 2] if DIM > 2 else 0.0
            ok, g_ = pair_gradient(KERNEL, DERIV, DIM, PAIR_F, nbr_f[i, k] if PAIR_F else 0.0, e0, e1, e2, m,
                                   C[3], C[4], C[5], C[6])  # -m (dW/dr)/r: e stays x_ij
            if not ok:
                continue
            inv_rhoj = irs[s]
            f = (rhoi - rs[s]) * (pri - ps[s] * inv_rhoj) * (inv_rhoi * inv_rhoj)
            a0 += g_ * f * e0
            a1 += g_ * f * e1
            a2 += g_ * f * e2
        out[i, 0] = a0
        if DIM > 1:
            out[i, 1] = a1
        if DIM > 2:
            out[i, 2] = a2


#: compiled for numba's threads and as the serial stepper's twin (twins.py)
pair_form_excess, pair_form_excess_serial = compile_twins(_pair_form_excess)


def configure(scene, put, ctx):
    put("GAMMA", scene.material.gamma)


def describe(scene, ctx) -> str:
    m = scene.material
    how = "summation (10)" if scene.integrator.density == "summation" else "continuity, exact pair increments"
    return f"density {how}, EOS (5): c_s = {m.sound_speed} m/s, gamma = {m.gamma}"


EFFECT = Effect(
    name="pressure",
    description="density by summation (10) or continuity (integrator.density), EOS (5) with P >= 0, "
    "pressure force (11)",
    needs=(),
    fields=(
        Field("rho", ("n",), "density rho_i [kg/m^3] (2D: kg/m^2)", permute=True, state=True, fill="RHO0"),
        Field("p", ("n",), "pressure P_i [Pa] (EOS 5)", permute=True, state=True),
        Field("cont_t", ("n",), "continuity: the old sum T_i of the exact pair increments [kg/m^3]",
              permute=True, state=True, when=_continuity),
        Field("_rs", ("n",), "workspace: rho in cell order [kg/m^3]"),
        Field("_irs", ("n",), "workspace: 1/rho in cell order [m^3/kg]"),
        Field("_ps", ("n",), "workspace: P in cell order [Pa]"),
        Field("a_pform", ("n", "dim"), "the pair form (11)'s share of a_i beyond the gradient of the internal "
              "energy [m/s^2] (density summation, analytic derivative)", state=True, when=books_pair_form),
    ),  # fmt: skip
    params=(Param("GAMMA", "-", "EOS exponent gamma (5); the paper: 1"),),
    terms={
        "list_pairs": list_neighbours,
        "pair_kernels": pair_sums,
        "eos": pressure,
        "eos_inverse": density_from_pressure,
        "continuity_start": continuity_start,  # its sums run inside pair_kernels and the force pass
        "after_forces": Call(pair_form_excess, "STRUCT, consts, n, x, rho, p, xs, rs, irs, ps, near, near_n, nbr_f, "
                             "books[B[0]]"),
    },
    # the internal energy sum m e(rho) is a state function (Simulation.energy); booked: the
    # work of the pair form's share beyond its gradient (module docstring)
    booking=(Booking("work_pair_form", "work of the pair form (11)'s share beyond the gradient of the internal "
                     "energy (density summation, analytic derivative)", share="a_pform"),),
    reference="sph_service.testing.reference: forces_reference, continuity_density_reference, "
    "pair_form_excess_reference",
    term_when={"after_forces": books_pair_form},
    spec_flag="pressure",
    configure=configure,
    describe=describe,
    source="docs/model.md eq. (5), (10), (11); continuity: docs/model.md finding 5",
)
