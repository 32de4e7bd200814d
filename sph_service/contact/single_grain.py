"""One disc (2D) or sphere (3D) on a rigid flat floor, integrated with the compiled
contact laws.

A check of the laws' composition (signs of the contact velocity, torques, springs)
before they enter the stepper: the floor's normal force is given exactly
(F_n = m g cos(theta), the disc stays on the floor), so that only the tangential and
rolling laws act. The floor is the partner j: u_j = 0, w_j = 0, n = +y (from the
floor to the disc), r = d (the mirror ghost's distance; the contact is at the wall,
r/2 = d/2 below the centre), rolling radius R_r = d/2 (a wall contact).

Kick-drift-kick as the stepper (docs/model.md "Time integration"): u and w are kicked by
half steps with the forces and torques of the current state; the springs advance
once per force evaluation, with the velocities of the first half kick.
"""

from __future__ import annotations

import math

from ..engine.effects.contact_laws import contact_torque, contact_velocity, moment_of_inertia, rolling_resistance, tangential_spring


def roll_on_floor(
    d, m, v0, w0, theta_deg, g, mu_f, k_t, gamma_t, mu_r, k_r, c_r, dt, t_end, rotation=True, dim=2, phi_deg=0.0
):  # fmt: skip
    """Integrate one disc (2D, mass m [kg/m], diameter d [m]) on a floor tilted by
    theta [deg] (x along the floor, downhill positive), from velocity v0 [m/s] and
    spin w0 [1/s] (w_z; rolling downhill without slip is w0 = -v0 / (d/2)).

    mu_r = 0 switches rolling resistance off; rotation=False locks the spin (a block).
    Returns a dict of arrays-as-lists: t, x (displacement along the floor [m]), v, w.

    dim=3: a sphere (m [kg], I = m d^2/10) on the floor z = 0 whose downhill direction
    is phi [deg] from the x axis (not a coordinate axis unless phi = 0, 90, ...), with n =
    +z; v0 is along the downhill direction e and w0 is the spin about e x n (the 2D
    w_z's axis: rolling downhill without slip is again w0 = -v0 / (d/2)). x, v, w are
    then the downhill displacement, the downhill velocity and the spin about e x n;
    ``across`` (the displacement across the slope [m]) and ``w_other`` (the largest
    spin component off that axis [1/s]) come with them.
    """
    if dim == 3:
        return _roll_sphere(d, m, v0, w0, theta_deg, g, mu_f, k_t, gamma_t, mu_r, k_r, c_r, dt, t_end, rotation,
                            phi_deg)  # fmt: skip
    if dim != 2:
        raise ValueError(f"dim: {dim} must be 2 or 3")
    th = math.radians(theta_deg)
    g_t = g * math.sin(th)  # along the floor
    f_n = m * g * math.cos(th)
    inertia = moment_of_inertia(m, d, 2)
    n = (0.0, 1.0, 0.0)
    r = d
    zero = (0.0, 0.0, 0.0)
    xi = zero
    mr = zero
    x, v, w = 0.0, v0, w0
    out = {"t": [0.0], "x": [0.0], "v": [v0], "w": [w0]}

    def forces(v, w, xi, mr):
        vt, _ = contact_velocity((v, 0.0, 0.0), zero, (0.0, 0.0, w), zero, n, r)
        f, xi2, _ = tangential_spring(xi, n, vt, f_n, k_t, gamma_t, mu_f, dt)
        tq = contact_torque(f, n, r)[2]
        if mu_r > 0.0:
            m_r, mr2, _ = rolling_resistance(mr, n, (0.0, 0.0, w), zero, f_n, k_r, mu_r, 0.5 * d, c_r, 0.0, dt)
            tq += m_r[2]
        else:
            mr2 = zero
        return f[0] / m + g_t, (tq / inertia if rotation else 0.0), xi2, mr2

    a, alpha, xi, mr = forces(v, w, xi, mr)
    t = 0.0
    steps = int(round(t_end / dt))
    for k in range(steps):
        v += 0.5 * dt * a
        w += 0.5 * dt * alpha
        x += dt * v
        a, alpha, xi, mr = forces(v, w, xi, mr)
        v += 0.5 * dt * a
        w += 0.5 * dt * alpha
        t += dt
        if k % 20 == 0 or k == steps - 1:
            out["t"].append(t)
            out["x"].append(x)
            out["v"].append(v)
            out["w"].append(w)
    return out


def _roll_sphere(d, m, v0, w0, theta_deg, g, mu_f, k_t, gamma_t, mu_r, k_r, c_r, dt, t_end, rotation, phi_deg):
    """roll_on_floor's 3D case (its docstring): the same kick-drift-kick on 3-vectors."""
    th = math.radians(theta_deg)
    ph = math.radians(phi_deg)
    e = (math.cos(ph), math.sin(ph), 0.0)  # downhill
    c = (-math.sin(ph), math.cos(ph), 0.0)  # across
    n = (0.0, 0.0, 1.0)
    axis = (e[1] * n[2] - e[2] * n[1], e[2] * n[0] - e[0] * n[2], e[0] * n[1] - e[1] * n[0])  # e x n
    g_t = tuple(g * math.sin(th) * q for q in e)
    f_n = m * g * math.cos(th)
    inertia = moment_of_inertia(m, d, 3)
    r = d
    zero = (0.0, 0.0, 0.0)
    xi = zero
    mr = zero
    x = [0.0, 0.0, 0.0]
    v = [v0 * q for q in e]
    w = [w0 * q for q in axis]

    def dot(a, b):
        return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]

    def record(out, t):
        out["t"].append(t)
        out["x"].append(dot(x, e))
        out["v"].append(dot(v, e))
        wa = dot(w, axis)
        out["w"].append(wa)
        out["across"].append(dot(x, c))
        out["w_other"].append(max(abs(w[k] - wa * axis[k]) for k in range(3)))

    def forces(v, w, xi, mr):
        vt, _ = contact_velocity(tuple(v), zero, tuple(w), zero, n, r)
        f, xi2, _ = tangential_spring(xi, n, vt, f_n, k_t, gamma_t, mu_f, dt)
        tq = list(contact_torque(f, n, r))
        if mu_r > 0.0:
            m_r, mr2, _ = rolling_resistance(mr, n, tuple(w), zero, f_n, k_r, mu_r, 0.5 * d, c_r, 0.0, dt)
            tq = [tq[k] + m_r[k] for k in range(3)]
        else:
            mr2 = zero
        acc = [f[k] / m + g_t[k] for k in range(2)] + [0.0]  # the floor holds z
        alpha = [tq[k] / inertia if rotation else 0.0 for k in range(3)]
        return acc, alpha, xi2, mr2

    out = {"t": [], "x": [], "v": [], "w": [], "across": [], "w_other": []}
    record(out, 0.0)
    a, alpha, xi, mr = forces(v, w, xi, mr)
    t = 0.0
    steps = int(round(t_end / dt))
    for k in range(steps):
        for q in range(3):
            v[q] += 0.5 * dt * a[q]
            w[q] += 0.5 * dt * alpha[q]
            x[q] += dt * v[q]
        a, alpha, xi, mr = forces(v, w, xi, mr)
        for q in range(3):
            v[q] += 0.5 * dt * a[q]
            w[q] += 0.5 * dt * alpha[q]
        t += dt
        if k % 20 == 0 or k == steps - 1:
            record(out, t)
    return out
