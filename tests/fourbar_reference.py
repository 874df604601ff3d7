"""Test-only: the motor-driven four-bar in one minimal coordinate, the crank angle.

Independent of emdyn's multibody code: link positions come from the circle-intersection
closed form, the equation of motion from Lagrange's equation with the kinetic energy
``T = 1/2 M(theta) theta'^2`` (M from the closed-form velocities), integrated by scipy's
Radau at tight tolerance. Parameters are read from the spec's own numbers.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
from scipy.integrate import solve_ivp


def _circle_intersection(A, O, r_a, r_o, sign):  # noqa: E741 (the centres A and O of the figure)
    d_vec = O - A
    d = ca.sqrt(ca.dot(d_vec, d_vec))
    a = (r_a**2 - r_o**2 + d**2) / (2 * d)
    h = ca.sqrt(r_a**2 - a**2)
    mid = A + a * d_vec / d
    perp = ca.vertcat(-d_vec[1], d_vec[0]) / d
    return mid + sign * h * perp


def fourbar_solution(spec, t_eval, v_terminal=12.0):
    """Crank angle [rad] and rate of specs/fourbar.yaml at ``t_eval`` [s]."""
    L1, L2, L3, L0 = 0.1, 0.35, 0.3, 0.4
    m1, m2, m3 = (spec.body(n).mass for n in ("crank", "coupler", "rocker"))
    g = -spec.gravity[1]
    mot = spec.motors[0]
    N = mot.gear
    th = ca.SX.sym("th")
    A = ca.vertcat(L1 * ca.cos(th), L1 * ca.sin(th))
    O4 = ca.DM([L0, 0.0])
    B = _circle_intersection(A, O4, L2, L3, +1.0)  # the branch above the ground line
    centres = [A / 2, (A + B) / 2, (B + O4) / 2]
    angles = [th, ca.atan2(B[1] - A[1], B[0] - A[0]), ca.atan2(O4[1] - B[1], O4[0] - B[0])]
    masses, lengths = [m1, m2, m3], [L1, L2, L3]
    M = N**2 * mot.rotor_inertia
    V = 0
    for c, phi, m, L in zip(centres, angles, masses, lengths):
        dc = ca.jacobian(c, th)
        dphi = ca.jacobian(phi, th)
        M += m * ca.dot(dc, dc) + m * L**2 / 12 * dphi**2
        V += m * g * c[1]
    dM, dV = ca.jacobian(M, th), ca.jacobian(V, th)
    f = ca.Function("f", [th], [M, dM, dV])

    def rhs(_t, y):
        theta, omega, cur = y
        Mv, dMv, dVv = (float(v) for v in f(theta))
        w_m = N * omega
        tau = N * (mot.Kb * cur - mot.damping * w_m - mot.static_friction * np.tanh(w_m / mot.friction_smoothing))
        # d/dt(M w) - 1/2 M' w^2 + V' = tau  ->  M w' + 1/2 M' w^2 + V' = tau
        acc = (tau - 0.5 * dMv * omega**2 - dVv) / Mv
        di = (v_terminal - mot.Ra * cur - mot.Ka * w_m) / mot.La
        return [omega, acc, di]

    sol = solve_ivp(rhs, (0.0, float(t_eval[-1])), [np.pi / 2, 0.0, 0.0], method="Radau", t_eval=t_eval,
                    rtol=1e-12, atol=1e-13)
    assert sol.success, sol.message
    return sol.y[0], sol.y[1]
