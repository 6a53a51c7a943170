"""Independent reference of the serial-leg plant, for verifying the compiled coupled stepper.

Written from the specification (shared/docs/model_manipulators.md 0.1, 1.1, 2.1, 3.2, 4.5d)
in plain Python/scipy. It calls nothing of ``ehas_plant.physics`` or
``ehas_kinematics``; it reads the rig's parameter dataclasses only. It differs from
the kernel in formulation, not only in code:

* generalized coordinates: the joint angles q = (alpha, beta) and their rates (the
  kernel integrates the strokes);
* geometry: the points are built from the link table by rotating unit vectors
  (l_c at delta from k->h towards k->f, u_c at phi from h->a towards +x, spec 1.1,
  2.1 steps 7 and 9), the strokes from the pin distances;
* dynamics: Lagrange's equations from the kinetic energy
  T = 1/2 sum_b (m_b |c_b'|^2 + I_b w_b^2), with the COM-velocity and angular-rate
  Jacobians by complex-step differentiation and the velocity-product terms
  d/ds [J(q + s q') q'] by central differences of those Jacobians; the kernel uses
  closed-form rigid-rotation derivatives;
* supply pressure by ``scipy.optimize.brentq`` on the flow balance.

Physics (spec 3.2 with the compressible chambers of its variant, the rig file's values):

* opening u = s_w V (|u| <= V_max); edges g_PA = c_vA max(u,0) + c_lA, g_AT = c_vA max(-u,0) + c_lA,
  g_PB = c_vB max(-u,0) + c_lB, g_BT = c_vB max(u,0) + c_lB; q_A = g_PA r(P_p-P_c) - g_AT r(P_c),
  q_B = g_BT r(P_r) - g_PB r(P_p-P_r); r the orifice root with a laminar core below dp_t
* supply Q_p = sum (g_PA r(P_p-P_c) + g_PB r(P_p-P_r)) + G_rv max(P_p - P_rv, 0), P_p >= 0
* chambers P_c' = beta (q_A - A_c y' - c_lc (P_c - P_r))/(V_0c + A_c y),
  P_r' = beta (A_r y' - q_B + c_lc (P_c - P_r))/(V_0r - A_r y); floor at P_min
* cylinder force F = P_c A_c - P_r A_r - F_c tanh(y'/v_f) - alpha_v y' + stop (push-only spring-damper)
* links: M(q) q'' = -dV/dq + J_y^T F - (velocity-product terms), V = sum m_b g z_b
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

__all__ = ['LegRef', 'ReferenceLeg']

_EPS_CS = 1e-20          # complex-step size [rad]
_EPS_FD = 1e-6           # central-difference step along q' for the velocity products [s]


@dataclass(frozen=True)
class LegRef:
    """Flat SI parameters of the leg plant (geometry, bodies, two actuators, supply)."""

    hk: float
    kf: float
    hl_c: float
    kl_c: float
    kl_r: float
    hu_c: float
    hu_r: float
    au_c: float
    x_h: float
    z_h: float
    closed_l: float
    closed_u: float
    kc_l: float
    hc_u: float
    lccc: float
    lrcp: float
    bodies: dict
    gravity: float
    act: tuple            # two dicts (lower, upper)
    flow: float
    relief: float
    gradient: float

    @staticmethod
    def from_rig(rig) -> 'LegRef':
        g = rig.mechanism.geometry
        b = rig.mechanism.bodies
        acts = []
        for a in rig.actuators:
            c, f, v, e = a.plant.cylinder, a.plant.friction, a.plant.valve, a.effects
            acts.append(dict(ac=math.pi * c.bore ** 2 / 4, ar=math.pi * (c.bore ** 2 - c.rod_diameter ** 2) / 4,
                             stroke=c.stroke, v0c=c.dead_volume_cap, v0r=c.dead_volume_rod,
                             beta=a.plant.bulk_modulus, fc=f.coulomb, visc=f.viscous, vf=e.friction_velocity,
                             cva=v.valve_coefficient_a, cvb=v.valve_coefficient_b, cla=v.leakage_coefficient_a,
                             clb=v.leakage_coefficient_b, clc=c.piston_leakage_coefficient, vmax=v.max_voltage,
                             sign=float(v.wiring_sign), dpt=e.orifice_transition_pressure,
                             kstop=e.end_stop_stiffness, cstop=e.end_stop_damping, pmin=e.min_pressure))
        bodies = dict(
            upper=(b.upper_member_mass, b.upper_member_inertia),
            lower=(b.lower_member_mass, b.lower_member_inertia),
            lower_body=(b.lower_cylinder_body_mass, b.lower_cylinder_body_inertia),
            lower_piston=(b.lower_piston_mass, b.lower_piston_inertia),
            upper_body=(b.upper_cylinder_body_mass, b.upper_cylinder_body_inertia),
            upper_piston=(b.upper_piston_mass, b.upper_piston_inertia),
            upper_body_com=b.upper_cap_to_body_com, upper_piston_com=b.upper_rod_to_piston_com)
        s = rig.supply
        return LegRef(hk=g.hk, kf=g.kf, hl_c=g.hl_c, kl_c=g.kl_c, kl_r=g.kl_r, hu_c=g.hu_c, hu_r=g.hu_r,
                      au_c=g.au_c, x_h=g.x_h, z_h=g.z_h, closed_l=g.closed_length_lower,
                      closed_u=g.closed_length_upper, kc_l=g.kc_l, hc_u=g.hc_u, lccc=g.cap_to_body_com,
                      lrcp=g.rod_to_piston_com, bodies=bodies, gravity=rig.mechanism.gravity, act=tuple(acts),
                      flow=s.flow, relief=s.relief_pressure, gradient=s.relief_gradient)


# ---------------------------------------------------------------- geometry (complex-safe, vectorised)
def _rot(v, ang):
    c, s = np.cos(ang), np.sin(ang)
    return (c * v[0] - s * v[1], s * v[0] + c * v[1])


def _add(a, b, k=1.0):
    return (a[0] + k * b[0], a[1] + k * b[1])


def _sub(a, b):
    return (a[0] - b[0], a[1] - b[1])


def _norm(v):
    return np.sqrt(v[0] * v[0] + v[1] * v[1])


def _cross(a, b):
    return a[0] * b[1] - a[1] * b[0]


def points(p: LegRef, alpha, beta) -> dict:
    """Every point of the leg at (alpha, beta) (spec 0.1, 1.1); complex-safe, elementwise over arrays."""
    alpha = np.asarray(alpha, dtype=complex)
    beta = np.asarray(beta, dtype=complex)
    delta = math.acos((p.hk ** 2 + p.kl_c ** 2 - p.hl_c ** 2) / (2 * p.hk * p.kl_c))
    ah = math.hypot(p.x_h, p.z_h)
    phi = math.acos((ah ** 2 + p.hu_c ** 2 - p.au_c ** 2) / (2 * ah * p.hu_c))
    zero = np.zeros_like(alpha)
    h = (zero + p.x_h, zero + p.z_h)
    u_hk = (np.sin(beta), -np.cos(beta))
    k = _add(h, u_hk, p.hk)
    u_kf = (-np.sin(alpha), -np.cos(alpha))
    f = _add(k, u_kf, p.kf)
    u_kh = (-u_hk[0], -u_hk[1])
    # l_c: rotated by delta from k->h towards k->f (the sign of the turn from k->h to k->f)
    turn = np.where(_cross(u_kh, u_kf).real > 0, 1.0, -1.0)
    lc = _add(k, _rot(u_kh, turn * delta), p.kl_c)
    lr = _add(k, u_kf, p.kl_r)
    # u_c: at phi from h->a towards +x (clockwise from the upward h->a when h is below a)
    u_ha = (zero - p.x_h / ah, zero - p.z_h / ah)
    uc = _add(h, _rot(u_ha, -phi), p.hu_c)
    ur = _add(h, u_hk, p.hu_r)
    cu = _add(h, u_hk, p.hc_u)
    cl = _add(k, u_kf, p.kc_l)
    dl = _sub(lr, lc)
    nl = _norm(dl)
    el = (dl[0] / nl, dl[1] / nl)
    du = _sub(ur, uc)
    nu = _norm(du)
    eu = (du[0] / nu, du[1] / nu)
    return dict(f=f, cu=cu, cl=cl, cc=_add(lc, el, p.lccc), cp=_add(lr, el, -p.lrcp),
                ucc=_add(uc, eu, p.bodies['upper_body_com']), ucp=_add(ur, eu, -p.bodies['upper_piston_com']),
                y_l=nl - p.closed_l, y_u=nu - p.closed_u, dir_m=_sub(k, h), dir_l=_sub(f, k), dir_cl=dl, dir_cu=du)


#: body name -> (COM point, direction vector for its angle)
_BODIES = {'upper': ('cu', 'dir_m'), 'lower': ('cl', 'dir_l'), 'lower_body': ('cc', 'dir_cl'),
           'lower_piston': ('cp', 'dir_cl'), 'upper_body': ('ucc', 'dir_cu'), 'upper_piston': ('ucp', 'dir_cu')}


_POINTS = ('f', 'cu', 'cl', 'cc', 'cp', 'ucc', 'ucp', 'dir_m', 'dir_l', 'dir_cl', 'dir_cu')
#: row of each point's x (z is the next row) and of each stroke in the stacked array of :func:`jacobians`
ROW = {name: 2 * i for i, name in enumerate(_POINTS)}
ROW['y_l'] = 2 * len(_POINTS)
ROW['y_u'] = ROW['y_l'] + 1
_N_ROWS = ROW['y_u'] + 1


def jacobians(p: LegRef, q, shifts=(0.0,), qd=None) -> list:
    """Complex-step d/dq (exact to rounding) of every point and stroke at q + s q' for s in ``shifts``.

    Returns per shift (values (R,), Jacobian (R, 2), angle Jacobians {body: (2,)}), rows :data:`ROW`.
    """
    qd = np.zeros(2) if qd is None else qd
    alphas, betas = [], []
    for sft in shifts:
        a0, b0 = q[0] + sft * qd[0], q[1] + sft * qd[1]
        alphas += [a0, a0 + 1j * _EPS_CS, a0]
        betas += [b0, b0, b0 + 1j * _EPS_CS]
    pts = points(p, np.array(alphas), np.array(betas))
    stack = np.empty((_N_ROWS, 3 * len(shifts)), dtype=complex)
    for name in _POINTS:
        stack[ROW[name]] = pts[name][0]
        stack[ROW[name] + 1] = pts[name][1]
    stack[ROW['y_l']] = pts['y_l']
    stack[ROW['y_u']] = pts['y_u']
    out = []
    for n in range(len(shifts)):
        val = stack[:, 3 * n].real
        jac = np.stack([stack[:, 3 * n + 1].imag, stack[:, 3 * n + 2].imag], axis=1) / _EPS_CS
        ang = {}
        for body, (_, dname) in _BODIES.items():
            r = ROW[dname]
            dv, jd = val[r:r + 2], jac[r:r + 2]
            ang[body] = (dv[0] * jd[1] - dv[1] * jd[0]) / (dv @ dv)
        out.append((val, jac, ang))
    return out


class ReferenceLeg:
    """The leg plant integrated by Radau; state X = [alpha, beta, alpha', beta', P_cl, P_cu, P_rl, P_ru]."""

    def __init__(self, p: LegRef, x0_strokes_state: np.ndarray, pp0: float, rtol: float = 1e-10) -> None:
        """``x0_strokes_state``: the kernel-layout rest state [y_l, y_u, v_l, v_u, P_c.., P_r..] (v = 0)."""
        self.p = p
        self.rtol = rtol
        y = x0_strokes_state
        q = self._angles_from_strokes(y[0], y[1])
        self.X = np.array([q[0], q[1], 0.0, 0.0, y[4], y[5], y[6], y[7]])
        self.pp = pp0
        self.t = 0.0
        self.nfev = 0
        self.rhs(0.0, self.X, (0.0, 0.0))      # P_p of the plant at rest before its first command (0 V)

    def _angles_from_strokes(self, yl, yu):
        """Newton on the reference's own strokes(q) (it has no closed form of its own)."""
        q = np.array([0.46, 0.65])
        for _ in range(50):
            val, jac, _ = jacobians(self.p, q)[0]
            r = np.array([val[ROW['y_l']] - yl, val[ROW['y_u']] - yu])
            jy = jac[ROW['y_l']:ROW['y_l'] + 2]
            dq = np.linalg.solve(jy, r)
            q = q - dq
            if np.max(np.abs(dq)) < 1e-15:
                break
        return q

    @staticmethod
    def orifice(dp, dpt):
        if dp >= dpt:
            return math.sqrt(dp)
        if dp <= -dpt:
            return -math.sqrt(-dp)
        return dp / math.sqrt(dpt)

    def _edges(self, a, u):
        up, un = max(u, 0.0), max(-u, 0.0)
        return (a['cva'] * up + a['cla'], a['cva'] * un + a['cla'], a['cvb'] * un + a['clb'], a['cvb'] * up + a['clb'])

    def supply_pressure(self, us, pcs, prs):
        p = self.p

        def balance(pp):
            total = p.gradient * max(pp - p.relief, 0.0) - p.flow
            for a, u, pc, pr in zip(p.act, us, pcs, prs):
                g_pa, _, g_pb, _ = self._edges(a, u)
                total += g_pa * self.orifice(pp - pc, a['dpt']) + g_pb * self.orifice(pp - pr, a['dpt'])
            return total
        if balance(0.0) >= 0.0:
            return 0.0
        hi = max(p.relief, *pcs, *prs) + 2.0 * p.flow / p.gradient
        return brentq(balance, 0.0, hi, xtol=1e-9, rtol=1e-15, maxiter=500)

    def _mechanics(self, q, qd):
        """(M, velocity-product generalized force h, -dV/dq, stroke Jacobian (2,2), strokes, stroke rates, values)."""
        p = self.p
        eps = _EPS_FD
        (val, jac, ang), (_, jp, angp), (_, jm, angm) = jacobians(p, q, (0.0, eps, -eps), qd)
        m = np.zeros((2, 2))
        hvec = np.zeros(2)
        qg = np.zeros(2)
        for b, (com, _) in _BODIES.items():
            mass, inertia = p.bodies[b]
            if mass == 0.0 and inertia == 0.0:
                continue
            r = ROW[com]
            jc = jac[r:r + 2]
            ja = ang[b]
            ac = ((jp[r:r + 2] - jm[r:r + 2]) @ qd) / (2 * eps)       # d/ds [J(q + s q') q']
            aa = ((angp[b] - angm[b]) @ qd) / (2 * eps)
            m += mass * jc.T @ jc + inertia * np.outer(ja, ja)
            hvec += mass * jc.T @ ac + inertia * ja * aa
            qg += -mass * p.gravity * jc[1, :]
        ry = ROW['y_l']
        jy = jac[ry:ry + 2]
        y = val[ry:ry + 2].copy()
        return m, hvec, qg, jy, y, jy @ qd, val

    def rhs(self, t, X, coil):
        self.nfev += 1
        p = self.p
        q, qd = X[0:2], X[2:4]
        pc, pr = X[4:6], X[6:8]
        m, hvec, qg, jy, y, yd, _ = self._mechanics(q, qd)
        us = [min(max(a['sign'] * v, -a['vmax']), a['vmax']) for a, v in zip(p.act, coil)]
        pp = self.supply_pressure(us, pc, pr)
        force = np.zeros(2)
        dp = np.zeros(4)
        for i, a in enumerate(p.act):
            g_pa, g_at, g_pb, g_bt = self._edges(a, us[i])
            qa = g_pa * self.orifice(pp - pc[i], a['dpt']) - g_at * self.orifice(pc[i], a['dpt'])
            qb = g_bt * self.orifice(pr[i], a['dpt']) - g_pb * self.orifice(pp - pr[i], a['dpt'])
            stop = 0.0
            if y[i] < 0.0:
                stop = max(-a['kstop'] * y[i] - a['cstop'] * yd[i], 0.0)
            elif y[i] > a['stroke']:
                stop = min(-a['kstop'] * (y[i] - a['stroke']) - a['cstop'] * yd[i], 0.0)
            force[i] = (pc[i] * a['ac'] - pr[i] * a['ar'] - a['fc'] * math.tanh(yd[i] / a['vf'])
                        - a['visc'] * yd[i] + stop)
            qlc = a['clc'] * (pc[i] - pr[i])
            vc = max(a['v0c'] + a['ac'] * y[i], 0.02 * a['v0c'])
            vr = max(a['v0r'] - a['ar'] * y[i], 0.02 * a['v0r'])
            dpc = a['beta'] * (qa - a['ac'] * yd[i] - qlc) / vc
            dpr = a['beta'] * (a['ar'] * yd[i] - qb + qlc) / vr
            if pc[i] <= a['pmin'] and dpc < 0.0:
                dpc = 0.0
            if pr[i] <= a['pmin'] and dpr < 0.0:
                dpr = 0.0
            dp[i] = dpc
            dp[2 + i] = dpr
        qdd = np.linalg.solve(m, qg + jy.T @ force - hvec)
        self.pp = pp
        return np.concatenate([qd, qdd, dp])

    def advance(self, coil, dt: float) -> None:
        """Hold ``coil`` over dt: one Radau segment (the right-hand side is smooth inside a tick)."""
        atol = self.rtol * np.array([1e-2, 1e-2, 1e-1, 1e-1, 1e6, 1e6, 1e6, 1e6])
        sol = solve_ivp(self.rhs, (self.t, self.t + dt), self.X, method='Radau', rtol=self.rtol, atol=atol,
                        args=(tuple(coil),))
        if not sol.success:
            raise RuntimeError(sol.message)
        self.X = sol.y[:, -1].copy()
        self.t += dt
        self.rhs(self.t, self.X, tuple(coil))     # P_p at the new state

    def outputs(self) -> dict:
        q, qd = self.X[0:2], self.X[2:4]
        m, hvec, qg, jy, y, yd, val = self._mechanics(q, qd)
        return dict(y=y, v=yd, pc=self.X[4:6].copy(), pr=self.X[6:8].copy(), pp=self.pp,
                    foot=val[ROW['f']:ROW['f'] + 2].copy(), alpha=q[0], beta=q[1])
