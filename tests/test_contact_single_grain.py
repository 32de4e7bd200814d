"""One disc on a rigid floor with the exact normal force (sph_service/contact/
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
