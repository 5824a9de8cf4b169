"""The 6-DOF plant (``plant.model: "6dof"``): Fossen's rigid body in water with thruster lag.

State: eta = [x, y, z, phi, theta, psi] (earth frame NED, m and rad), nu = [u, v, w, p, q, r]
(body frame, m/s and rad/s), f (N,) the thrusters' forces (N). Equations (Fossen, Handbook of
Marine Craft Hydrodynamics and Motion Control, 2021, eqs. 2.40, 3.44, 6.43, 8.1)::

    eta_dot = [R_zyx(phi, theta, psi) nu_1; T_zyx(phi, theta) nu_2]
    M_RB nu_dot + C_RB(nu) nu + M_A nu_r_dot + C_A(nu_r) nu_r + D(nu_r) nu_r + g(eta) = tau
    nu_r = nu - [R^T V_c; 0],   tau = B f + tau_d,   f_dot = (f_cmd - f) / T_i

V_c is an irrotational current, constant in the earth frame: its body-frame value turns with
the vehicle, d/dt(R^T V_c) = -omega x R^T V_c, so nu_r_dot = nu_dot + [omega x R^T V_c; 0] and
the plant solves M nu_dot = tau - C_RB(nu) nu - C_A(nu_r) nu_r - D nu_r - g - M_A [omega x
R^T V_c; 0] with M = M_RB + M_A. Rigid body with nu, added mass with nu_r (mixing the two is a
common slip). The Coriolis vectors use Fossen's m2c form of a symmetric M = [M11 M12; M21 M22]:
C(nu) nu = [nu_2 x (M11 nu_1 + M12 nu_2); nu_1 x (M11 nu_1 + M12 nu_2) + nu_2 x (M21 nu_1 +
M22 nu_2)], which for M_A carries the Munk moment and for both gives nu^T C(nu) nu = 0.
D(nu_r) nu_r = (D_lin + D_quad |nu_r|) nu_r per DOF; g(eta) is Fossen's eq. 4.6 from W, B,
r_g and r_b. R_zyx is singular at theta = +-90 deg (T_zyx divides by cos theta).

A thruster with time constant T_i = 0 has no lag: its force is its command (its state entry is
kept equal to it). ``hold`` freezes chosen DOFs (their accelerations are zero, the others
solve the free block of M): with roll and pitch held and the Coriolis terms off, the 6-DOF
FALCON is the decoupled 4-DOF plant (a test shows it).

Integration: classical RK4 of the whole state (eta, nu, f) with f_cmd, tau_d and the current
held over the step, compiled like the 4-DOF plant (``uuv_dash.jit``).
"""

from __future__ import annotations

from math import cos, sin, tan

import numpy as np

from uuv_dash.jit import floats, kernel
from uuv_dash.vehicles import Vehicle, thrust_matrix6

Array = np.ndarray


class Plant6:
    """The compiled 6-DOF plant of one vehicle.

    ``coriolis`` False drops C_RB and C_A (a test switch, not a model); ``hold`` lists DOF
    indices (0-5) whose velocity stays as it is (their acceleration is zero)."""

    def __init__(self, vehicle: Vehicle, coriolis: bool = True, hold: tuple[int, ...] = ()
                 ) -> None:
        self.vehicle = vehicle
        self.coriolis = bool(coriolis)
        self.m_rb = floats(vehicle.m_rb())
        self.m_a = floats(vehicle.m_a())
        self.M = self.m_rb + self.m_a
        free = [i for i in range(6) if i not in hold]
        minv = np.zeros((6, 6))
        minv[np.ix_(free, free)] = np.linalg.inv(self.M[np.ix_(free, free)])
        self.m_inv = floats(minv)
        self.lin = floats(vehicle.linear_damping)
        self.quad = floats(vehicle.quadratic_damping)
        self.restoring = floats([vehicle.weight, vehicle.buoyancy, *vehicle.cg, *vehicle.cb])
        self.B = floats(thrust_matrix6(vehicle.units))
        self.tc = floats([u.time_constant for u in vehicle.units])
        self.n = len(vehicle.units)

    @property
    def params(self) -> tuple[Array, ...]:
        """The kernels' parameter tuple: M^-1, M_RB, M_A, D_lin, D_quad, restoring (W, B, r_g,
        r_b), B (6, N), time constants (N,)."""
        return (self.m_inv, self.m_rb, self.m_a, self.lin, self.quad, self.restoring, self.B,
                self.tc)

    def step(self, eta: Array, nu: Array, f: Array, f_cmd: Array, dt: float,
             current: Array | None = None, tau_d: Array | None = None
             ) -> tuple[Array, Array, Array]:
        """One RK4 step over ``dt`` (s) with the command f_cmd (N,) held; returns new copies of
        (eta (6,), nu (6,), f (N,)). ``current`` (3,) earth frame m/s, ``tau_d`` (6,)."""
        x = np.concatenate((floats(eta), floats(nu), floats(f)))
        rk4_step6(x, floats(f_cmd), float(dt), self.params,
                  np.zeros(3) if current is None else floats(current), current is not None,
                  np.zeros(6) if tau_d is None else floats(tau_d), self.coriolis)
        return x[:6].copy(), x[6:12].copy(), x[12:].copy()

    def rates(self, eta: Array, nu: Array, f: Array, f_cmd: Array,
              current: Array | None = None, tau_d: Array | None = None) -> Array:
        """d/dt [eta; nu; f], shape (12 + N,)."""
        x = np.concatenate((floats(eta), floats(nu), floats(f)))
        out = np.empty_like(x)
        rates6(x, floats(f_cmd), self.params,
               np.zeros(3) if current is None else floats(current), current is not None,
               np.zeros(6) if tau_d is None else floats(tau_d), self.coriolis, out)
        return out

    def coriolis_force(self, nu: Array, nu_r: Array) -> Array:
        """C_RB(nu) nu + C_A(nu_r) nu_r, shape (6,)."""
        out = np.zeros(6)
        add_coriolis(self.m_rb, floats(nu), out)
        add_coriolis(self.m_a, floats(nu_r), out)
        return out


@kernel
def add_coriolis(m: Array, nu: Array, out: Array) -> None:
    """out += C(nu) nu of the symmetric (6, 6) ``m`` in Fossen's m2c form (module docstring)."""
    a = np.zeros(3)
    b = np.zeros(3)
    for i in range(3):
        for j in range(6):
            a[i] += m[i, j] * nu[j]
            b[i] += m[i + 3, j] * nu[j]
    v1, v2 = nu[:3], nu[3:]
    # nu_2 x a, then nu_1 x a + nu_2 x b
    out[0] += v2[1] * a[2] - v2[2] * a[1]
    out[1] += v2[2] * a[0] - v2[0] * a[2]
    out[2] += v2[0] * a[1] - v2[1] * a[0]
    out[3] += v1[1] * a[2] - v1[2] * a[1] + v2[1] * b[2] - v2[2] * b[1]
    out[4] += v1[2] * a[0] - v1[0] * a[2] + v2[2] * b[0] - v2[0] * b[2]
    out[5] += v1[0] * a[1] - v1[1] * a[0] + v2[0] * b[1] - v2[1] * b[0]


@kernel
def rates6(x: Array, f_cmd: Array, params: tuple, current: Array, has_current: bool,
           tau_d: Array, coriolis: bool, out: Array) -> None:
    """d/dt of the state x = [eta (6), nu (6), f (N)] into ``out`` (12 + N,); see the module
    docstring for the equations and :attr:`Plant6.params` for ``params``."""
    m_inv, m_rb, m_a, lin, quad, rest, b6, tc = params
    n = b6.shape[1]
    phi, theta, psi = x[3], x[4], x[5]
    cf, sf, ct, st, cp, sp = cos(phi), sin(phi), cos(theta), sin(theta), cos(psi), sin(psi)
    r = np.empty((3, 3))  # R_zyx (Fossen eq. 2.18): body -> earth
    r[0, 0], r[0, 1], r[0, 2] = cp * ct, -sp * cf + cp * st * sf, sp * sf + cp * cf * st
    r[1, 0], r[1, 1], r[1, 2] = sp * ct, cp * cf + sf * st * sp, -cp * sf + st * sp * cf
    r[2, 0], r[2, 1], r[2, 2] = -st, ct * sf, ct * cf
    nu = x[6:12]
    for i in range(3):
        out[i] = r[i, 0] * nu[0] + r[i, 1] * nu[1] + r[i, 2] * nu[2]
    p, q, rr = nu[3], nu[4], nu[5]
    out[3] = p + (q * sf + rr * cf) * tan(theta)  # T_zyx (eq. 2.28)
    out[4] = q * cf - rr * sf
    out[5] = (q * sf + rr * cf) / ct

    nu_r = nu.copy()
    vcb = np.zeros(3)
    if has_current:  # R^T V_c
        for i in range(3):
            vcb[i] = r[0, i] * current[0] + r[1, i] * current[1] + r[2, i] * current[2]
            nu_r[i] -= vcb[i]
    rhs = tau_d.copy()
    for i in range(n):  # thrust: lagged state, or the command itself
        if tc[i] > 0.0:
            fi = x[12 + i]
            out[12 + i] = (f_cmd[i] - fi) / tc[i]
        else:
            fi = f_cmd[i]
            out[12 + i] = 0.0
        for j in range(6):
            rhs[j] += b6[j, i] * fi
    if coriolis:
        c = np.zeros(6)
        add_coriolis(m_rb, nu, c)
        add_coriolis(m_a, nu_r, c)
        for j in range(6):
            rhs[j] -= c[j]
    for j in range(6):
        rhs[j] -= (lin[j] + quad[j] * abs(nu_r[j])) * nu_r[j]
    # g(eta), Fossen eq. 4.6
    w, bu = rest[0], rest[1]
    xg, yg, zg, xb, yb, zb = rest[2], rest[3], rest[4], rest[5], rest[6], rest[7]
    rhs[0] -= (w - bu) * st
    rhs[1] -= -(w - bu) * ct * sf
    rhs[2] -= -(w - bu) * ct * cf
    rhs[3] -= -(yg * w - yb * bu) * ct * cf + (zg * w - zb * bu) * ct * sf
    rhs[4] -= (zg * w - zb * bu) * st + (xg * w - xb * bu) * ct * cf
    rhs[5] -= -(xg * w - xb * bu) * ct * sf - (yg * w - yb * bu) * st
    if has_current:  # M_A [omega x R^T V_c; 0]: the current turning in body axes
        wv = np.array([q * vcb[2] - rr * vcb[1], rr * vcb[0] - p * vcb[2],
                       p * vcb[1] - q * vcb[0]])
        for j in range(6):
            rhs[j] -= m_a[j, 0] * wv[0] + m_a[j, 1] * wv[1] + m_a[j, 2] * wv[2]
    for j in range(6):
        acc = 0.0
        for k in range(6):
            acc += m_inv[j, k] * rhs[k]
        out[6 + j] = acc


@kernel
def rk4_step6(x: Array, f_cmd: Array, dt: float, params: tuple, current: Array,
              has_current: bool, tau_d: Array, coriolis: bool) -> None:
    """One classical RK4 step of :func:`rates6` over ``dt`` (s), advancing x (12 + N,) in
    place with f_cmd (N,), the current (3,) and tau_d (6,) held. A thruster without lag ends
    the step with its command as its state."""
    m = x.shape[0]
    k1, k2, k3, k4 = np.empty(m), np.empty(m), np.empty(m), np.empty(m)
    y = np.empty(m)
    args = (params, current, has_current, tau_d, coriolis)
    rates6(x, f_cmd, *args, k1)
    h = 0.5 * dt
    for i in range(m):
        y[i] = x[i] + h * k1[i]
    rates6(y, f_cmd, *args, k2)
    for i in range(m):
        y[i] = x[i] + h * k2[i]
    rates6(y, f_cmd, *args, k3)
    for i in range(m):
        y[i] = x[i] + dt * k3[i]
    rates6(y, f_cmd, *args, k4)
    sixth = dt / 6.0
    for i in range(m):
        x[i] = x[i] + sixth * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
    tc = params[7]
    for i in range(tc.shape[0]):
        if tc[i] <= 0.0:
            x[12 + i] = f_cmd[i]
