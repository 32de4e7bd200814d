"""Kernel properties, analytic: normalisation, support, the composite formulas."""

import math

import numpy as np
import pytest

from sph_service.engine import kernels as K


def integral(kind, dim, h=1.0, n=200001):
    """int W dV by the trapezoid rule on the radial integrand (error < 1e-7 here)."""
    R = K.SUPPORT[K.KERNELS[kind]] * h
    r = np.linspace(0.0, R, n)
    w = K.w_reference(kind, dim, r[::20], h)
    rr = r[::20]
    shell = {1: 2.0 * np.ones_like(rr), 2: 2 * math.pi * rr, 3: 4 * math.pi * rr**2}[dim]
    return np.trapezoid(shell * w, rr)


@pytest.mark.parametrize("kind", list(K.KERNELS))
@pytest.mark.parametrize("dim", [1, 2, 3])
def test_normalised(kind, dim):
    # quadrature with 10^4 intervals: error well below 1e-6 for these smooth kernels
    assert integral(kind, dim, h=0.7) == pytest.approx(1.0, abs=1e-6)


@pytest.mark.parametrize("kind", list(K.KERNELS))
@pytest.mark.parametrize("dim", [1, 2, 3])
def test_zero_beyond_support(kind, dim):
    h = 0.3
    R = K.SUPPORT[K.KERNELS[kind]] * h
    r = R * np.array([1.0 + 1e-6, 1.01, 1.5, 3.0])
    assert np.all(K.w_reference(kind, dim, r, h) == 0.0)
    assert np.all(K.dwdr_reference(kind, dim, r, h) == 0.0)
    if kind == "composite":
        assert np.all(K.dwdr_reference(kind, dim, r, h, derivative="composite", d=h) == 0.0)


@pytest.mark.parametrize("dim", [1, 2, 3])
def test_single_particle_density(dim):
    """m W(0) = rho0 with m = rho0 h^D for the composite kernel (eq. 2)."""
    rho0, h = 2600.0, 0.016
    m = rho0 * h**dim
    assert m * K.w_reference("composite", dim, [0.0], h)[0] == pytest.approx(rho0, rel=1e-14)


@pytest.mark.parametrize("kind", ["lucy", "muller"])
@pytest.mark.parametrize("dim", [1, 2, 3])
def test_lucy_and_muller_violate_single_particle_density(kind, dim):
    rho0, h = 2600.0, 0.016
    m = rho0 * h**dim
    assert m * K.w_reference(kind, dim, [0.0], h)[0] > 1.05 * rho0


@pytest.mark.parametrize("dim", [1, 2, 3])
@pytest.mark.parametrize("k", [1.0, 1.3])
def test_composite_derivative_is_the_papers_formula(dim, k):
    """eq. (15): dW/dr = -(9 B_D / (4 h^(D+1))) [(d/h)^2 + (4/3 - 2 d/h) q]."""
    d = 0.016
    h = k * d
    r = np.linspace(0.0, h, 37)
    B = {1: 2 / 3, 2: 10 / (7 * math.pi), 3: 1 / math.pi}[dim]
    q = r / h
    expect = -(9 * B / (4 * h ** (dim + 1))) * ((d / h) ** 2 + (4 / 3 - 2 * d / h) * q)
    got = K.dwdr_reference("composite", dim, r, h, derivative="composite", d=d)
    np.testing.assert_allclose(got, expect, rtol=1e-13)  # round-off: measured 2.2e-16 (2026-12-18)
    np.testing.assert_allclose(K.composite_dwdr(r, h, d, dim), expect, rtol=1e-13)  # measured 0


@pytest.mark.parametrize("kind", list(K.KERNELS))
@pytest.mark.parametrize("dim", [1, 2, 3])
def test_analytic_derivative_matches_finite_differences(kind, dim):
    h = 0.5
    R = K.SUPPORT[K.KERNELS[kind]] * h
    r = np.linspace(0.05 * R, 0.95 * R, 23)
    dr = 1e-6
    fd = (K.w_reference(kind, dim, r + dr, h) - K.w_reference(kind, dim, r - dr, h)) / (2 * dr)
    der = K.dwdr_reference(kind, dim, r, h)
    if kind == "muller":
        # Mueller's gradient is the spiky kernel's, not poly6's: compare with spiky
        s = {1: 2.0, 2: 10 / math.pi, 3: 15 / math.pi}[dim]
        q = r / h
        fd = -3 * s * (1 - q) ** 2 / h ** (dim + 1)
    # measured 4.5e-10 relative (2026-12-18): the difference quotient's round-off, about
    # eps |W| / dr = 1e-10 (its O(dr^2) truncation is 1e-12); the bound, 1e-8 (1e-6 until
    # then), leaves room for another libm's last bits in W
    np.testing.assert_allclose(der, fd, rtol=1e-8, atol=1e-9 * np.abs(fd).max())


def test_composite_derivative_differs_from_analytic():
    """The paper's derivative is not dW/dr: at contact it stays finite while dW/dr -> 0.
    (At q = 0.999: -0.342 and -0.0066; the bounds state the claim, finite against
    vanishing, not a tolerance on those values.)"""
    h = d = 1.0
    comp = K.dwdr_reference("composite", 2, [0.999], h, derivative="composite", d=d)[0]
    ana = K.dwdr_reference("composite", 2, [0.999], h, derivative="analytic")[0]
    assert comp < -0.3 and abs(ana) < 0.01


def test_calibration_closed_form_and_readings():
    """eq. (20): 3 w(1) = 1.02314 (docs/model.md); the two readings of eq. (16) agree at k = 1, 1.5."""
    assert 3 * K.dense_packing_w(1.0) == pytest.approx(1.023139, abs=1e-6)
    for k in (1.0, 1.5):
        assert K.dense_packing_w(k, reading="printed") == pytest.approx(K.dense_packing_w(k, reading="eq15"))
    assert K.dense_packing_w(1.2, reading="printed") != pytest.approx(K.dense_packing_w(1.2, reading="eq15"))


def test_required_sound_speed_eq25():
    """docs/model.md: about 18 m/s for n = 11, d = 0.016 m, k = 1 (the hydrostatic
    report prints 18.14 m/s, README); a closed form, so to 4 digits."""
    c = K.required_sound_speed(11, 0.016, 9.81)
    assert c == pytest.approx(18.14, abs=5e-3)


@pytest.mark.parametrize("kind", list(K.KERNELS))
@pytest.mark.parametrize("dim", [1, 2, 3])
def test_kernel_from_q_squared_matches_kernel_of_q(kind, dim):
    """The density pass evaluates W from q^2 (no square root for the composite kernel
    and poly6): the same function up to round-off, also zero beyond the support."""
    k = K.KERNELS[kind]
    R = K.SUPPORT[k]
    for q in np.linspace(0.0, R * 1.1, 997):
        want = K.kernel_f.py_func(k, dim, q)
        got = K.kernel_f_q2.py_func(k, dim, q * q)
        assert got == pytest.approx(want, rel=1e-12, abs=1e-15)


@pytest.mark.parametrize("kind", list(K.KERNELS))
@pytest.mark.parametrize("dim", [1, 2, 3])
def test_derivative_over_q_times_q_is_the_derivative(kind, dim):
    """kernel_df_over_q(q) q = kernel_df(q) (round-off), inside and beyond the support,
    for both derivatives of the composite kernel."""
    kk = K.KERNELS[kind]
    R = K.SUPPORT[kk]
    derivs = ("analytic", "composite") if kind == "composite" else ("analytic",)
    for deriv in derivs:
        dv = K.DERIVATIVES[deriv]
        for q in np.concatenate([np.linspace(1e-3, 1.2 * R, 41), [0.5 * R, R, R * (1 + 1e-12)]]):
            got = K.kernel_df_over_q.py_func(kk, dv, dim, q, 1 / 1.3) * q
            ref = K.kernel_df.py_func(kk, dv, dim, q, 1 / 1.3)
            assert got == pytest.approx(ref, rel=1e-13, abs=1e-15)


@pytest.mark.parametrize("kind", [k for k, v in K.KERNELS.items() if K.SUPPORT[v] > 1.0])
@pytest.mark.parametrize("dim", [1, 2, 3])
def test_wide_kernels_have_zero_gradient_at_the_origin(kind, dim):
    """The engine's wide-kernel path (pairs.pair_kernels) gives a coincident pair
    grad W = (dW/dr)/r x_ij = 0 with no direction: that needs f'(0) = 0 and a finite
    f'(q)/q at q = 0."""
    kk = K.KERNELS[kind]
    assert K.kernel_df.py_func(kk, 0, dim, 0.0, 1.0) == 0.0
    assert math.isfinite(K.kernel_df_over_q.py_func(kk, 0, dim, 0.0, 1.0))
    # measured up to 1.5e-6 relative (2026-12-18): the first-order term of f'(q)/q at q = 1e-6
    # (a kernel constant of order 1 times q); the bound 1e-5 is ten times q, for any kernel
    assert K.kernel_df_over_q.py_func(kk, 0, dim, 0.0, 1.0) == pytest.approx(
        K.kernel_df_over_q.py_func(kk, 0, dim, 1e-6, 1.0), rel=1e-5)
