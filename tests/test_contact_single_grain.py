"""One disc (and, at the end, one sphere) on a rigid floor with the exact normal force (sph_service/contact/
single_grain.py): the laws' composition against the mechanics of a rolling disc.
Parameters: the paper's glass bead (d = 0.016 m, rho0 = 2600 kg/m^3, c_s = 60 m/s),
k_t = (2/7) k_eq, k_r = 2.25 mu_r^2 R^2 k_eq, dashpots at 0.3 of critical,
dt = C_u d / c_s with C_u = 0.2."""

import math

import pytest

from sph_service.engine.effects.dashpot_calibration import equivalent_normal_stiffness
from sph_service.contact.single_grain import roll_on_floor

D, G, C = 0.016, 9.81, 60.0
M = 2600.0 * D * D
R = D / 2
I = M * D * D / 8
K_EQ = equivalent_normal_stiffness(M, D, C, 2)
K_T = 2.0 / 7.0 * K_EQ
GAMMA_T = 2 * 0.3 * math.sqrt(K_T / (1 / M + R * R / I))
DT = 0.2 * D / C


def _rolling(mu_r):
    k_r = 2.25 * mu_r**2 * R**2 * K_EQ
    return k_r, 0.3 * 2 * math.sqrt((I + M * R * R) * k_r)


def test_rolling_disc_stops_where_rolling_resistance_predicts():
    """Rolling without slip at v0, kinetic energy (3/4) m v0^2 (disc), spent by the
    constant plastic torque mu_r R F_n over the rolled angle s/R:
    s = 3 v0^2 / (4 mu_r g). Measured -1.5e-5 (-2.8e-6 m: the elastic wind-up, ~1e-6 m,
    and the time step; 2026-12-18); tolerance 5e-5 (3.4x; 1 % until then). At rest:
    measured |v| 2e-18 m/s, |w| 2e-16 rad/s; 1e-6 and 1e-4 say "at rest", a criterion."""
    mu_r, v0 = 0.1, 0.5
    k_r, c_r = _rolling(mu_r)
    o = roll_on_floor(D, M, v0, -v0 / R, 0.0, G, 0.5, K_T, GAMMA_T, mu_r, k_r, c_r, DT, 1.0)
    assert o["x"][-1] == pytest.approx(3 * v0**2 / (4 * mu_r * G), rel=5e-5)
    assert abs(o["v"][-1]) < 1e-6 and abs(o["w"][-1]) < 1e-4


def test_disc_rolls_down_an_incline_at_two_thirds_g_sin():
    """No rolling resistance, mu_f = 0.5 >= tan(20 deg)/3: rolling without slip,
    a = g sin(theta) / (1 + I/(m R^2)) = (2/3) g sin(theta): measured 8e-7 relative (the
    spring's transient; 2026-12-18), bound 2.5e-6 (3x; 0.5 % until then). No slip: w = -v/R
    measured to 1.7e-16 (round-off), bound 1e-9 (1e-3 until then), room for another
    platform's round-off, as in test_friction.py."""
    o = roll_on_floor(D, M, 0.0, 0.0, 20.0, G, 0.5, K_T, GAMMA_T, 0.0, 0.0, 0.0, DT, 0.3)
    t = o["t"][-1]
    assert 2 * o["x"][-1] / t**2 == pytest.approx(2 / 3 * G * math.sin(math.radians(20)), rel=2.5e-6)
    assert o["w"][-1] == pytest.approx(-o["v"][-1] / R, rel=1e-9)  # no slip


def test_block_slides_above_and_sticks_below_the_friction_angle():
    """Rotation locked (a block), mu_f = 0.4 (21.8 deg). At 25 deg: a = g (sin - mu cos)
    from the velocity's slope after the spring's transient: measured 2.5e-13 relative
    (2026-12-18), bound 1e-9 (0.5 % until then; room for another platform's round-off,
    as in test_friction.py). At 15 deg: the displacement stays within twice the spring's
    static deflection m g sin / k_t (undamped overshoot bound) and does not creep:
    unchanged over the last half (measured 0; the bound 1e-3 of the deflection)."""
    o = roll_on_floor(D, M, 0.0, 0.0, 25.0, G, 0.4, K_T, GAMMA_T, 0.0, 0.0, 0.0, DT, 0.3, rotation=False)
    k = len(o["t"]) // 2
    a = (o["v"][-1] - o["v"][k]) / (o["t"][-1] - o["t"][k])
    th = math.radians(25)
    assert a == pytest.approx(G * (math.sin(th) - 0.4 * math.cos(th)), rel=1e-9)
    o = roll_on_floor(D, M, 0.0, 0.0, 15.0, G, 0.4, K_T, GAMMA_T, 0.0, 0.0, 0.0, DT, 0.4, rotation=False)
    static = M * G * math.sin(math.radians(15)) / K_T
    assert max(o["x"]) <= 2 * static
    k = len(o["x"]) // 2
    assert abs(o["x"][-1] - o["x"][k]) < 1e-3 * static


def test_disc_with_rolling_resistance_rests_on_an_incline():
    """mu_r = 0.5 > tan(15 deg) = 0.27, mu_f = 0.4: the disc neither rolls nor slides;
    its centre moves by at most twice the elastic bound F/k_t + R^2 F/k_r
    (F = m g sin theta; the transient may slip plastically within that), then not at all
    (measured 0 over the last half; the bound 1e-3 of the elastic bound)."""
    mu_r = 0.5
    k_r, c_r = _rolling(mu_r)
    o = roll_on_floor(D, M, 0.0, 0.0, 15.0, G, 0.4, K_T, GAMMA_T, mu_r, k_r, c_r, DT, 0.4)
    f = M * G * math.sin(math.radians(15))
    bound = f / K_T + R * R * f / k_r
    assert max(o["x"]) <= 2 * bound
    k = len(o["x"]) // 2
    assert abs(o["x"][-1] - o["x"][k]) < 1e-3 * bound


# ---------------------------------------------------------------- the sphere (3D)
#: a sphere of the same bead: m = rho0 d^3 [kg], I = m d^2/10, k_eq of the 3D lattice;
#: the floor's downhill direction 30 deg from the x axis (not a coordinate axis)
M3 = 2600.0 * D**3
I3 = M3 * D * D / 10
K_EQ3 = equivalent_normal_stiffness(M3, D, C, 3)
K_T3 = 2.0 / 7.0 * K_EQ3
GAMMA_T3 = 2 * 0.3 * math.sqrt(K_T3 / (1 / M3 + R * R / I3))
PHI = 30.0


def _rolling3(mu_r):
    k_r = 2.25 * mu_r**2 * R**2 * K_EQ3
    return k_r, 0.3 * 2 * math.sqrt((I3 + M3 * R * R) * k_r)


def test_rolling_sphere_stops_where_rolling_resistance_predicts():
    """A sphere rolling without slip at v0 along 30 deg: kinetic energy (7/10) m v0^2
    (I = m d^2/10), spent by mu_r R F_n over the rolled angle s/R: s = 7 v0^2/(10 mu_r g).
    Measured -1.7e-5 (2026-12-18; the disc's -1.5e-5: the elastic wind-up and the step),
    tolerance 5e-5 (the disc's, 2.9x). It stays on its line (across: measured 1e-14 m,
    bound 1e-9 of s) and spins about e x n only (measured 3e-12 rad/s off that axis, bound
    1e-9 of v0/R); at rest as the disc (the same criteria)."""
    mu_r, v0 = 0.1, 0.5
    k_r, c_r = _rolling3(mu_r)
    o = roll_on_floor(D, M3, v0, -v0 / R, 0.0, G, 0.5, K_T3, GAMMA_T3, mu_r, k_r, c_r, DT, 1.0, dim=3, phi_deg=PHI)
    s = 7 * v0**2 / (10 * mu_r * G)
    assert o["x"][-1] == pytest.approx(s, rel=5e-5)
    assert max(map(abs, o["across"])) < 1e-9 * s
    assert max(o["w_other"]) < 1e-9 * v0 / R
    assert abs(o["v"][-1]) < 1e-6 and abs(o["w"][-1]) < 1e-4


def test_sphere_rolls_down_an_incline_at_five_sevenths_g_sin():
    """No rolling resistance, mu_f = 0.5 >= (2/7) tan 20 deg, along 30 deg: rolling without
    slip, a = g sin / (1 + I/(m R^2)) = (5/7) g sin: measured 6.0e-7 relative (the disc's
    8e-7: the spring's transient; 2026-12-18), bound 2.5e-6 (the disc's, 4x). No slip:
    w = -v/R measured exactly (0), bound 1e-9; off-axis spin measured 4e-12 rad/s,
    bound 1e-9 of |w|."""
    o = roll_on_floor(D, M3, 0.0, 0.0, 20.0, G, 0.5, K_T3, GAMMA_T3, 0.0, 0.0, 0.0, DT, 0.3, dim=3, phi_deg=PHI)
    t = o["t"][-1]
    assert 2 * o["x"][-1] / t**2 == pytest.approx(5 / 7 * G * math.sin(math.radians(20)), rel=2.5e-6)
    assert o["w"][-1] == pytest.approx(-o["v"][-1] / R, rel=1e-9)
    assert max(o["w_other"]) < 1e-9 * abs(o["w"][-1])


def test_sphere_block_slides_above_and_sticks_below_the_friction_angle():
    """Rotation locked, mu_f = 0.4 (21.8 deg), along 30 deg. At 25 deg a = g (sin - mu cos):
    measured 9e-14 relative (2026-12-18), bound 1e-9 (the disc's). At 15 deg within twice
    the static deflection m g sin / k_t (measured 1.40 of it), unchanged over the last half
    (measured 0; bound 1e-3 of the deflection), and not across the slope (measured 5e-16 of
    the deflection; bound 1e-9)."""
    o = roll_on_floor(D, M3, 0.0, 0.0, 25.0, G, 0.4, K_T3, GAMMA_T3, 0.0, 0.0, 0.0, DT, 0.3, rotation=False, dim=3,
                      phi_deg=PHI)  # fmt: skip
    k = len(o["t"]) // 2
    a = (o["v"][-1] - o["v"][k]) / (o["t"][-1] - o["t"][k])
    th = math.radians(25)
    assert a == pytest.approx(G * (math.sin(th) - 0.4 * math.cos(th)), rel=1e-9)
    o = roll_on_floor(D, M3, 0.0, 0.0, 15.0, G, 0.4, K_T3, GAMMA_T3, 0.0, 0.0, 0.0, DT, 0.4, rotation=False, dim=3,
                      phi_deg=PHI)  # fmt: skip
    static = M3 * G * math.sin(math.radians(15)) / K_T3
    assert max(o["x"]) <= 2 * static
    k = len(o["x"]) // 2
    assert abs(o["x"][-1] - o["x"][k]) < 1e-3 * static
    assert max(map(abs, o["across"])) < 1e-9 * static


def test_sphere_with_rolling_resistance_rests_on_an_incline():
    """mu_r = 0.5 > tan 15 deg, mu_f = 0.4, along 30 deg: the sphere neither rolls nor
    slides; within twice the elastic bound F/k_t + R^2 F/k_r (measured 1.63 of it), then
    not at all (measured 0 over the last half; bound 1e-3 of the elastic bound)."""
    mu_r = 0.5
    k_r, c_r = _rolling3(mu_r)
    o = roll_on_floor(D, M3, 0.0, 0.0, 15.0, G, 0.4, K_T3, GAMMA_T3, mu_r, k_r, c_r, DT, 0.4, dim=3, phi_deg=PHI)
    f = M3 * G * math.sin(math.radians(15))
    bound = f / K_T3 + R * R * f / k_r
    assert max(o["x"]) <= 2 * bound
    k = len(o["x"]) // 2
    assert abs(o["x"][-1] - o["x"][k]) < 1e-3 * bound


def test_roll_on_floor_refuses_a_dimension():
    with pytest.raises(ValueError, match="dim"):
        roll_on_floor(D, M, 0.0, 0.0, 15.0, G, 0.4, K_T, GAMMA_T, 0.0, 0.0, 0.0, DT, 0.01, dim=1)
