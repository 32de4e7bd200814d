"""Plain references of the compiled contact laws (:mod:`.laws`) and of the history
table (:mod:`.history`), written with numpy and dicts for clarity, not speed."""

from __future__ import annotations

import math

import numpy as np


def _rotate_into_plane(s, n):
    s = np.asarray(s, float)
    p = s - np.dot(s, n) * n
    lp = np.linalg.norm(p)
    return np.zeros(3) if lp == 0.0 else p * (np.linalg.norm(s) / lp)


def contact_velocity(u_i, u_j, w_i, w_j, n, r):
    n = np.asarray(n, float)
    p_i = -0.5 * r * n  # contact point relative to i's centre
    p_j = 0.5 * r * n  # ... and to j's
    v = (np.asarray(u_i) + np.cross(w_i, p_i)) - (np.asarray(u_j) + np.cross(w_j, p_j))
    vn = float(np.dot(v, n))
    return v - vn * n, vn


def contact_torque(f, n, r):
    return np.cross(-0.5 * r * np.asarray(n, float), f)


def tangential_spring(xi, n, v_t, f_n, k_t, gamma_t, mu_f, dt):
    n = np.asarray(n, float)
    v_t = np.asarray(v_t, float)
    trial = _rotate_into_plane(xi, n) + v_t * dt
    cap = mu_f * abs(f_n)
    spring = -k_t * trial
    if np.linalg.norm(spring) > cap:
        f = cap * spring / np.linalg.norm(spring)
        return f, -f / k_t, 0.0 + 1.0
    if np.linalg.norm(spring - gamma_t * v_t) <= cap:
        return spring - gamma_t * v_t, trial, 0.0
    lo, hi = 0.0, 1.0  # bisection for the dashpot share that reaches the cap
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if np.linalg.norm(spring - mid * gamma_t * v_t) <= cap:
            lo = mid
        else:
            hi = mid
    return spring - lo * gamma_t * v_t, trial, 0.0


def rolling_resistance(mr, n, w_i, w_j, f_n, k_r, mu_r, r_r, c_r, f_visc_limit, dt):
    n = np.asarray(n, float)
    w = np.asarray(w_i, float) - np.asarray(w_j, float)
    w_roll = w - np.dot(w, n) * n
    spring = _rotate_into_plane(mr, n) - k_r * w_roll * dt
    cap = mu_r * r_r * abs(f_n)
    if np.linalg.norm(spring) > cap:
        spring = cap * spring / np.linalg.norm(spring)
        return spring - f_visc_limit * c_r * w_roll, spring, 1.0
    return spring - c_r * w_roll, spring, 0.0


def normal_dashpot(v_n, f_n, delta, p, m_eff, zeta):
    if delta <= 0.0 or f_n <= 0.0:
        return 0.0
    k_loc = p * f_n / delta
    return max(-2.0 * zeta * math.sqrt(m_eff * k_loc) * v_n, -f_n)


def normal_dashpot_implicit(u, f_n, delta, p, m_eff, zeta, dt):
    """f_d = -c w with w = u + f_d dt / (2 m_eff), solved for f_d; capped at -f_n."""
    if delta <= 0.0 or f_n <= 0.0:
        return 0.0
    c = 2.0 * zeta * math.sqrt(m_eff * p * f_n / delta)
    # the linear equation f = -c (u + f dt / (2 m_eff)) for f
    return max(-c * u / (1.0 + c * dt / (2.0 * m_eff)), -f_n)


def moment_of_inertia(m, d, dim):
    return m * d * d / (8.0 if dim == 2 else 10.0)
