"""Independent reference of the quadruped plant, for verifying the compiled coupled stepper's MECH_QUADRUPED.

Written from the specification (shared/docs/model_manipulators.md 0.3, 1.2, 1.4, 2.4, 2.5, 3.2, 8) and the
mechanism's documented equations (docs/quadruped_plant.md) in plain Python/scipy. It calls nothing of
``ehas_plant.physics`` or ``ehas_kinematics``; it reads the rig's parameter dataclasses, and borrows the
serial-leg reference's own leg-plane geometry and valve/supply laws (tests/reference_leg.py, itself
independent of the kernel). It differs from the kernel in formulation:

* generalized coordinates q = (p, roll, pitch, yaw, then per leg alpha, beta, theta) and their plain time
  derivatives (the kernel: the strokes, and the body's velocity and angular velocity in body axes);
* the rotation built as the matrix product Rz Ry Rx and the roll as a matrix Rx(s_y theta) (the kernel:
  closed forms); theta from the transverse triangle by its own Newton iteration;
* dynamics: Lagrange's equations from the kinetic energy
  T = 1/2 sum (m |c'|^2) + 1/2 sum_rods I |e'|^2 + 1/2 sum_k J_k |(R e_k)'|^2 (a slender rod's rotational
  energy through its unit axis e; the body's through its principal axes with the second moments J_k), the
  Jacobians by complex steps, the velocity products d/ds [J(q + s q') q'] by central differences (the kernel:
  point masses, closed-form partial velocities, Kane's equations);
* the contact forces J_f^T F with the same law; the strokes' forces J_y^T F with J_y by complex steps;
* supply pressure by ``scipy.optimize.brentq`` (reference_leg).
"""
from __future__ import annotations

import math

import numpy as np
from scipy.integrate import solve_ivp

from reference_leg import LegRef, ReferenceLeg, points

__all__ = ['QuadRef', 'ReferenceQuadruped']

_H = 1e-20           # complex step
_EPS = 1e-6          # central-difference step along q' [s]
_SIGNS = ((1, 1), (-1, -1), (1, -1), (-1, 1))


class QuadRef:
    """Flat parameters of the quadruped plant from a rig (mechanism quadruped_body)."""

    def __init__(self, rig) -> None:
        mech = rig.mechanism
        geo = mech.geometry
        g = geo.leg
        ms, b, c, tg = geo.masses, mech.bodies, mech.contact, geo.transverse
        bodies = dict(upper=(ms.upper_member_mass, b.upper_member_inertia),
                      lower=(ms.lower_member_mass, b.lower_member_inertia),
                      lower_body=(ms.lower_cylinder_body_mass, b.lower_cylinder_body_inertia),
                      lower_piston=(ms.lower_piston_mass, b.lower_piston_inertia),
                      upper_body=(b.upper_cylinder_body_mass, b.upper_cylinder_body_inertia),
                      upper_piston=(b.upper_piston_mass, b.upper_piston_inertia),
                      upper_body_com=b.upper_cap_to_body_com, upper_piston_com=b.upper_rod_to_piston_com)
        self.leg = LegRef(hk=g.hk, kf=g.kf, hl_c=g.hl_c, kl_c=g.kl_c, kl_r=g.kl_r, hu_c=g.hu_c, hu_r=g.hu_r,
                          au_c=g.au_c, x_h=g.x_h, z_h=g.z_h, closed_l=g.closed_length_lower,
                          closed_u=g.closed_length_upper, kc_l=g.kc_l, hc_u=g.hc_u, lccc=g.cap_to_body_com,
                          lrcp=g.rod_to_piston_com, bodies=bodies, gravity=mech.gravity,
                          act=tuple(_act(a) for a in rig.actuators), flow=rig.supply.flow,
                          relief=rig.supply.relief_pressure, gradient=rig.supply.relief_gradient)
        self.bodies = bodies
        self.atc, self.atr, self.closed_t = tg.at_c, tg.at_r, tg.closed_length
        self.anchor = [(0.5 * sx * geo.anchor_spacing_x, 0.5 * sy * geo.anchor_spacing_y) for sx, sy in _SIGNS]
        self.sy = [sy for _, sy in _SIGNS]
        self.sigma = [geo.sigma(j) for j in (1, 2, 3, 4)]
        self.body_mass = ms.body_mass
        self.com = np.array([ms.body_com_x, ms.body_com_y, ms.body_com_z])
        ix, iy, iz = b.body_inertia_x, b.body_inertia_y, b.body_inertia_z
        self.second = np.array([0.5 * (iy + iz - ix), 0.5 * (ix + iz - iy), 0.5 * (ix + iy - iz)])
        self.gravity = mech.gravity
        self.k, self.c, self.dc, self.mu, self.ground = (c.stiffness, c.damping, c.damping_depth,
                                                         c.friction_coefficient, c.ground_height)
        self.s0, self.s1, self.fon = c.tangential_stiffness, c.tangential_damping, c.friction_onset_force
        self.elastoplastic, self.breakaway = c.friction_model == 'elastoplastic', c.breakaway_ratio
        self.suspended = mech.suspended


def _act(a) -> dict:
    c, f, v, e = a.plant.cylinder, a.plant.friction, a.plant.valve, a.effects
    return dict(ac=math.pi * c.bore ** 2 / 4, ar=math.pi * (c.bore ** 2 - c.rod_diameter ** 2) / 4,
                stroke=c.stroke, v0c=c.dead_volume_cap, v0r=c.dead_volume_rod, beta=a.plant.bulk_modulus,
                fc=f.coulomb, visc=f.viscous, vf=e.friction_velocity, cva=v.valve_coefficient_a,
                cvb=v.valve_coefficient_b, cla=v.leakage_coefficient_a, clb=v.leakage_coefficient_b,
                clc=c.piston_leakage_coefficient, vmax=v.max_voltage, sign=float(v.wiring_sign),
                dpt=e.orifice_transition_pressure, kstop=e.end_stop_stiffness, cstop=e.end_stop_damping,
                pmin=e.min_pressure)


def _rotation(phi, th, psi):
    """R = Rz(psi) Ry(th) Rx(phi) as a product of matrices, (N, 3, 3), complex-safe."""
    n = phi.shape[0]
    one, zero = np.ones(n, dtype=complex), np.zeros(n, dtype=complex)
    rx = np.array([[one, zero, zero], [zero, np.cos(phi), -np.sin(phi)], [zero, np.sin(phi), np.cos(phi)]])
    ry = np.array([[np.cos(th), zero, np.sin(th)], [zero, one, zero], [-np.sin(th), zero, np.cos(th)]])
    rz = np.array([[np.cos(psi), -np.sin(psi), zero], [np.sin(psi), np.cos(psi), zero], [zero, zero, one]])
    rx, ry, rz = (np.moveaxis(m, -1, 0) for m in (rx, ry, rz))
    return rz @ ry @ rx


class ReferenceQuadruped:
    """Radau on X = [q (18), q' (18), P_c (12), P_r (12), z (8)] (q: p, roll, pitch, yaw, then (alpha, beta,
    theta) x 4; z: each foot's friction bristle deflection, X and Y)."""

    def __init__(self, p: QuadRef, x0_kernel: np.ndarray, pp0: float, rtol: float = 1e-10) -> None:
        self.p = p
        self.rtol = rtol
        self._leg = ReferenceLeg.__new__(ReferenceLeg)     # for its valve and supply laws only
        self._leg.p = p.leg
        n = 12
        q = np.zeros(18)
        q[0:6] = x0_kernel[4 * n:4 * n + 6]
        for j in range(4):
            y = x0_kernel[3 * j:3 * j + 3]
            q[6 + 3 * j:8 + 3 * j] = self._leg._angles_from_strokes(y[0], y[1])
            q[8 + 3 * j] = self._theta(y[2])
        qd = np.zeros(18)
        xk = x0_kernel
        if np.any(xk[n:2 * n] != 0.0) or np.any(xk[4 * n + 6:4 * n + 12] != 0.0):
            # a moving kernel state: p' = R v_b, Euler rates from w_b (ZYX kinematics), then each leg's joint
            # rates from its stroke rates through the reference's own stroke Jacobian
            phi, th, psi = q[3:6]
            rot = _rotation(np.array([phi + 0j]), np.array([th + 0j]), np.array([psi + 0j]))[0].real
            qd[0:3] = rot @ xk[4 * n + 6:4 * n + 9]
            w = xk[4 * n + 9:4 * n + 12]
            c = w[1] * math.sin(phi) + w[2] * math.cos(phi)
            qd[3:6] = (w[0] + c * math.tan(th), w[1] * math.cos(phi) - w[2] * math.sin(phi), c / math.cos(th))
            jy = self.mechanics(q, qd)[2]
            for j in range(4):
                rows, cols = slice(3 * j, 3 * j + 3), slice(6 + 3 * j, 9 + 3 * j)
                qd[cols] = np.linalg.solve(jy[rows, cols], xk[n + 3 * j:n + 3 * j + 3] - jy[rows, 0:6] @ qd[0:6])
        self.X = np.concatenate([q, qd, xk[2 * n:4 * n], xk[4 * n + 12:4 * n + 20]])
        self.t = 0.0
        self.pp = pp0
        self.coil = np.zeros(12)
        self.nfev = 0
        self.jac_every = 20
        self._jac = None
        self._jac_age = 0
        self.rhs(0.0, self.X, self.coil)

    # --------------------------------------------------------------- kinematics
    def _theta(self, y_t):
        """theta of the transverse stroke: Newton on L(theta) = sqrt(at_c^2 + at_r^2 + 2 at_c at_r sin theta)."""
        p = self.p
        big = y_t + p.closed_t
        th = 0.0
        for _ in range(60):
            ell = math.sqrt(p.atc ** 2 + p.atr ** 2 + 2 * p.atc * p.atr * math.sin(th))
            d = p.atc * p.atr * math.cos(th) / ell
            step = (ell - big) / d
            th -= step
            if abs(step) < 1e-16:
                break
        return th

    def _transverse_stroke(self, th):
        p = self.p
        return np.sqrt(p.atc ** 2 + p.atr ** 2 + 2 * p.atc * p.atr * np.sin(th)) - p.closed_t

    def _legs_world(self, qs):
        """World quantities of the four legs at complex samples qs (4, N, 9) = (p, euler, alpha, beta, theta)
        of each leg. Returns name -> (4, N, 3) world vectors (points, unit axes) or (4, N) (strokes)."""
        p = self.p
        nl, ns = qs.shape[0], qs.shape[1]
        flat = qs.reshape(nl * ns, 9)
        pts = points(p.leg, flat[:, 6], flat[:, 7])
        rot = _rotation(flat[:, 3], flat[:, 4], flat[:, 5])
        sy = np.repeat(np.array(p.sy, dtype=float), ns)
        sig = np.repeat(np.array(p.sigma, dtype=float), ns)
        ang = sy * flat[:, 8]
        n = flat.shape[0]
        one, zero = np.ones(n, dtype=complex), np.zeros(n, dtype=complex)
        rroll = np.moveaxis(np.array([[one, zero, zero], [zero, np.cos(ang), -np.sin(ang)],
                                      [zero, np.sin(ang), np.cos(ang)]]), -1, 0)
        full = rot @ rroll
        off = np.repeat(np.array([(ox, oy, 0.0) for ox, oy in p.anchor], dtype=complex), ns, axis=0)
        anchor = np.einsum('nij,nj->ni', rot, off)
        out = {}

        def place(v2, point=True):
            v3 = np.stack([sig * v2[0], zero, v2[1]], axis=-1)
            w = np.einsum('nij,nj->ni', full, v3)
            return (flat[:, 0:3] + anchor + w) if point else w

        for name in ('f', 'cu', 'cl', 'cc', 'cp', 'ucc', 'ucp'):
            out[name] = place(pts[name])
        for name in ('dir_m', 'dir_l', 'dir_cl', 'dir_cu'):
            v = pts[name]
            nrm = np.sqrt(v[0] * v[0] + v[1] * v[1])
            out[name] = place((v[0] / nrm, v[1] / nrm), point=False)
        out['y_l'] = pts['y_l']
        out['y_u'] = pts['y_u']
        out['y_t'] = self._transverse_stroke(flat[:, 8])
        return {k: v.reshape((nl, ns) + v.shape[1:]) for k, v in out.items()}

    def _body_world(self, qs):
        rot = _rotation(qs[:, 3], qs[:, 4], qs[:, 5])
        out = {'com': qs[:, 0:3] + np.einsum('nij,j->ni', rot, self.p.com.astype(complex))}
        for k in range(3):
            out[f'axis{k}'] = rot[:, :, k]
        return out

    @staticmethod
    def _samples(q, qd, cols):
        """Complex samples (3 (m + 1), m) over the coordinates ``cols``: for each shift s in (0, +eps, -eps)
        the point q + s q' and its m complex steps."""
        m = len(cols)
        out = []
        for s in (0.0, _EPS, -_EPS):
            base = (q + s * qd)[cols].astype(complex)
            out.append(base)
            for c in range(m):
                z = base.copy()
                z[c] += 1j * _H
                out.append(z)
        return np.array(out)

    @staticmethod
    def _split(v, m, qdc):
        """(value, Jacobian, velocity product) of one quantity evaluated at :meth:`_samples`."""
        v = v.reshape((3, m + 1) + v.shape[1:])
        jac = np.moveaxis(v[:, 1:].imag / _H, 1, -1)
        return v[0, 0].real, jac[0], (jac[1] - jac[2]) @ qdc / (2 * _EPS)

    # --------------------------------------------------------------- dynamics
    def mechanics(self, q, qd, z=None):
        """(M, Q_g - h + Q_contact, J_y (12, 18), strokes, stroke rates, feet positions (4, 3)); the bristle
        rates z' in ``self.dz`` (z: the bristles' deflections (8), zero if None)."""
        z = np.zeros(8) if z is None else z
        self.dz = np.zeros(8)
        p = self.p
        mm = np.zeros((18, 18))
        f = np.zeros(18)
        jy = np.zeros((12, 18))
        y = np.zeros(12)
        self.stroke_vp = np.zeros(12)
        feet = np.zeros((4, 3))
        body = list(range(6))
        smp = self._samples(q, qd, body)
        bw = self._body_world(smp)
        val, jac, avp = self._split(bw['com'], 6, qd[body])
        mm[np.ix_(body, body)] += p.body_mass * jac.T @ jac
        f[body] += p.body_mass * (jac.T @ np.array([0, 0, -p.gravity]) - jac.T @ avp)
        for k in range(3):
            _, ja, aa = self._split(bw[f'axis{k}'], 6, qd[body])
            mm[np.ix_(body, body)] += p.second[k] * ja.T @ ja
            f[body] -= p.second[k] * ja.T @ aa
        rods = (('upper', 'cu', 'dir_m'), ('lower', 'cl', 'dir_l'), ('lower_body', 'cc', 'dir_cl'),
                ('lower_piston', 'cp', 'dir_cl'), ('upper_body', 'ucc', 'dir_cu'), ('upper_piston', 'ucp', 'dir_cu'))
        allcols = [body + [6 + 3 * j, 7 + 3 * j, 8 + 3 * j] for j in range(4)]
        lw = self._legs_world(np.array([self._samples(q, qd, c) for c in allcols]))
        for j in range(4):
            cols = allcols[j]
            qdc = qd[cols]
            w = {k: self._split(v[j], 9, qdc) for k, v in lw.items()}
            ix = np.ix_(cols, cols)
            for name, com, axis in rods:
                mass, inertia = p.bodies[name]
                if mass <= 0.0:
                    continue
                _, jc, ac = w[com]
                _, je, ae = w[axis]
                mm[ix] += mass * jc.T @ jc + inertia * je.T @ je
                f[cols] += mass * (jc.T @ np.array([0, 0, -p.gravity]) - jc.T @ ac) - inertia * je.T @ ae
            for r, key in enumerate(('y_l', 'y_u', 'y_t')):
                val, jac, vp = w[key]
                self.stroke_vp[3 * j + r] = vp
                y[3 * j + r] = val
                jy[3 * j + r, cols] = jac
            pos, jf, _ = w['f']
            feet[j] = pos
            vel = jf @ qd[cols]
            pen = p.ground - pos[2]
            fn = max(p.k * pen - p.c * min(pen / p.dc, 1.0) * vel[2], 0.0) if pen > 0.0 else 0.0
            zj = z[2 * j:2 * j + 2]
            vt = vel[0:2]
            if p.mu > 0.0:
                z_ss = p.mu * (fn + p.fon) / p.s0                 # the deflection at which the pad slides
                alpha = 1.0
                if p.elastoplastic:                               # Dupont et al.'s elastoplastic law, 2-D
                    r, zb = math.hypot(zj[0], zj[1]), p.breakaway * z_ss
                    speed = math.hypot(vt[0], vt[1])
                    cos = max(float(vt @ zj) / (speed * r), 0.0) if speed * r > 0.0 else 0.0
                    if r <= zb:
                        alpha = 0.0
                    elif r < z_ss:
                        alpha = 0.5 * (1.0 + math.sin(math.pi * (r - 0.5 * (z_ss + zb)) / (z_ss - zb))) * cos
                    else:
                        alpha = cos
                dz = vt - alpha * math.hypot(vt[0], vt[1]) * zj / z_ss
            else:
                dz = vt.copy()
            self.dz[2 * j:2 * j + 2] = dz
            if fn > 0.0:
                ft = -min(1.0, fn / p.fon) * (p.s0 * zj + p.s1 * dz) if p.mu > 0.0 else np.zeros(2)
                f[cols] += jf.T @ np.array([ft[0], ft[1], fn])
        return mm, f, jy, y, jy @ qd, feet

    def rhs(self, t, X, coil):
        p = self.p
        q, qd = X[0:18], X[18:36]
        pc, pr = X[36:48], X[48:60]
        mm, f, jy, y, yd, _ = self.mechanics(q, qd, X[60:68])
        lg = self._leg
        acts = p.leg.act
        us = [min(max(a['sign'] * v, -a['vmax']), a['vmax']) for a, v in zip(acts, coil)]
        pp = lg.supply_pressure(us, pc, pr)
        force = np.zeros(12)
        dp = np.zeros(24)
        for i, a in enumerate(acts):
            g_pa, g_at, g_pb, g_bt = lg._edges(a, us[i])
            qa = g_pa * lg.orifice(pp - pc[i], a['dpt']) - g_at * lg.orifice(pc[i], a['dpt'])
            qb = g_bt * lg.orifice(pr[i], a['dpt']) - g_pb * lg.orifice(pp - pr[i], a['dpt'])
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
            dp[12 + i] = dpr
        rhs = f + jy.T @ force
        if p.suspended:
            mm[0:6, :] = 0.0
            mm[:, 0:6] = 0.0
            mm[0:6, 0:6] = np.eye(6)
            rhs[0:6] = 0.0
        qdd = np.linalg.solve(mm, rhs)
        self.pp = pp
        return np.concatenate([qd, qdd, dp, self.dz])

    def jacobian(self, coil) -> np.ndarray:
        """Forward-difference Jacobian of the right-hand side at the current state (Radau's Newton matrix)."""
        x0 = self.X
        f0 = self.rhs(self.t, x0, coil)
        jac = np.empty((x0.size, x0.size))
        for k in range(x0.size):
            h = 1e-7 * max(abs(x0[k]), 1e3 if 36 <= k < 60 else 1e-3)
            x = x0.copy()
            x[k] += h
            jac[:, k] = (self.rhs(self.t, x, coil) - f0) / h
        return jac

    def advance(self, coil, dt: float) -> None:
        """Hold ``coil`` over dt: one Radau segment. Radau's Newton iteration takes a Jacobian refreshed every
        ``jac_every`` segments (it only affects the iteration's convergence, not the solution's accuracy)."""
        atol = self.rtol * np.concatenate([np.full(18, 1e-2), np.full(18, 1e-1), np.full(24, 1e6), np.full(8, 1e-3)])
        c = np.array(coil, dtype=float)
        if self._jac is None or self._jac_age >= self.jac_every:
            self._jac = self.jacobian(c)
            self._jac_age = 0
        self._jac_age += 1
        sol = solve_ivp(self.rhs, (self.t, self.t + dt), self.X, method='Radau', rtol=self.rtol, atol=atol,
                        args=(c,), jac=self._jac)
        if not sol.success:
            raise RuntimeError(sol.message)
        self.nfev += sol.nfev
        self.X = sol.y[:, -1].copy()
        self.t += dt
        self.rhs(self.t, self.X, c)

    def outputs(self) -> dict:
        q, qd = self.X[0:18], self.X[18:36]
        _, _, jy, y, yd, feet = self.mechanics(q, qd, self.X[60:68])
        return dict(y=y, v=yd, pc=self.X[36:48].copy(), pr=self.X[48:60].copy(), pp=self.pp, body=q[0:6].copy(),
                    feet=feet)
