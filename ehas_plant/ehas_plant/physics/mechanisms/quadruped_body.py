"""The quadruped as a mechanism of the coupled stepper: a rigid body on four legs and four foot contacts.

Kind ``MECH_QUADRUPED`` of :func:`ehas_plant.physics.stepper.mechanism_rates` (twelve actuators, leg-major
lower/upper/transverse, :data:`ehas_kinematics.quadruped.ACTUATOR_NAMES`). Thesis 2.4, 2.7, ch. 5; spec
manipulators 0.3, 1.2, 1.4, 2.4, 2.5, 2.7, 8. Rig section: :mod:`ehas_plant.rig.quadruped_mechanism`.

Coordinates and state
---------------------
Body: position p of the body centre C in {W} and ZYX Euler angles (roll phi, pitch vartheta, yaw psi),
R = Rz(psi) Ry(vartheta) Rx(phi) (spec 0.3 frames; the thesis' body stays level, here it is free, [A]).
Legs: per leg j the joint angles (alpha_j, beta_j) of the leg plane (spec 0.1, 2.2) and the roll theta_j
(spec 2.4), all three functions of the leg's strokes (2.13a-c; :mod:`ehas_kinematics.leg_kernel`,
theta = asin((L_t^2 - at_c^2 - at_r^2)/(2 at_c at_r)), the 2.13c acos form minus pi/2). The stepper's
state is the strokes and their rates, the chamber pressures, then this mechanism's twelve::

    x[4n:4n+3]  p (world) [m]          x[4n+6:4n+9]   v_b, C's velocity in body axes [m/s]
    x[4n+3:4n+6] (phi, vartheta, psi)  x[4n+9:4n+12]  w_b, the body's angular velocity in body axes [rad/s]
    x[4n+12:4n+20] per foot its friction bristles' deflection z_j (X, Y in {W}) [m]

Geometry of a point (spec 2.5 with the body's rotation): a leg-plane point P = (P_x, P_z) of leg j is, in
body axes relative to C, c = o_j + Q_j P with o_j the anchor (5.5, spec 2.5 step 2) and
Q_j P = (sigma_j P_x, -sin(s_yj theta_j) P_z, cos(s_yj theta_j) P_z) the roll about t_j (parallel to X through
a_j; spec 2.4, 2.5 step 4 exact form, 2.14c without the small angle); in {W} it is p + R c.

Bodies and lumping [A]
----------------------
* The body: ``geometry.masses.body_mass`` (spec 1.2: frame, manifold, the twelve valves, the hips and the
  transverse cylinders, default 60 kg) at C + (body_com_x, _y, _z), principal inertias along the body axes
  (``bodies.body_inertia_*``). The hip systems H_j and the transverse cylinders are part of it (spec 1.2),
  so their own roll inertia about t_j is lumped into the body (they rotate with theta_j on the real robot;
  their masses are not given).
* Per leg the Table 2.2 bodies (``geometry.masses``, spec 1.1, 7 G3): upper member M (COM at hc_u on h-k),
  lower member L (kc_l on k-f), lower cylinder body (l_c c_c from l_c on the cylinder axis), lower piston
  + rod (l_r c_p from l_r); optionally the upper cylinder's body and piston (spec 7 G4, 0 kg by default).
  Each is a slender rod along its own axis (the leg's [A], serial_leg.yaml): inertia I about every axis
  through its COM perpendicular to it, none about it.
* Every body is represented **exactly** by point masses: a slender rod (m, I) by m/2 at COM +- sqrt(I/m) e
  (same mass, COM and inertia tensor I (1 - e e^T)); the body by M/6 at C_com +- d_k e_k with
  2 (M/6) d_k^2 = (I_a + I_b - I_k)/2 (its second moments; the tensor diag(I_X, I_Y, I_Z)). So the mass
  matrix comes from point Jacobians alone.

Equations of motion (Kane's / d'Alembert's, generalized speeds u = (v_b, w_b, alpha_j', beta_j', theta_j'))
--------------------------------------------------------------------------------------------------------
For a point mass m at c (body axes) the partial velocities are e_k (v_b), e_k x c (w_b) and, for a leg
point, Q dP/dalpha, Q dP/dbeta, s_y e_X x Q P (theta); together V (3 x 18). Its acceleration in body axes
is V u' + a_vp with the velocity-product part

    a_vp = w_b x v_b + w_b x (w_b x c) + 2 w_b x c' + c_vp,
    c'   = Q (P_a alpha' + P_b beta') + s_y theta' e_X x Q P,
    c_vp = s_y theta' e_X x c' + s_y theta' e_X x Q (P_a alpha' + P_b beta') + Q P_vp

(P_vp the leg-plane velocity products of spec 2.7 / leg_links: on M -(P - h) beta'^2, on L
-(k - h) beta'^2 - (P - k) alpha'^2, the cylinder parts through their axis e'' at q'' = 0). Then

    M u' = Q_g + Q_act + Q_contact + Q_hose - h,   M = sum m V^T V,  h = sum m V^T a_vp,  Q_g = sum m V^T R^T g

with Q_act the actuator forces through the strokes' Jacobian (spec 2.7 "take moments directly": alpha:
dy_l/dalpha F_l; beta: dy_l/dbeta F_l + dy_u/dbeta F_u; theta: dy_t/dtheta F_t, dy_t/dtheta =
at_c at_r cos theta / L_t, spec 2.4), Q_contact = sum_j V_fj^T R^T F_j (foot tips f_j), Q_hose the hose force
at C. The actuator forces are internal: they act on the body only through M's coupling, which is how the
body pose follows from the contact forces. The strokes' accelerations follow as on the leg,
y_l'' = J_la alpha'' + J_lb beta'' + y_l,vp, y_u'' = J_ub beta'' + y_u,vp, y_t'' = dy_t/dtheta theta'' +
d^2y_t/dtheta^2 theta'^2; p' = R v_b and the Euler rates from w_b (ZYX kinematics). ``suspended`` [A]
holds v_b = w_b = 0 (the body's rows replaced by u_b' = 0).

Contact (spec 8 [A], :class:`ehas_plant.rig.quadruped_mechanism.FootContact`): per foot tip f_j in {W},
penetration d = Z_g - Z_f; for d > 0: F_n = max(0, k d - c min(d / d_c, 1) Z_f'). Friction through each
foot's bristle deflection z_j (X, Y in {W}; state x[4n+12+2(j-1) : +2]): z' = v_t - alpha s0 |v_t| z / g,
g = mu (F_n + f_on), F_t = -min(1, F_n / f_on) (s0 z + s1 z') (Coulomb regularised by the pad's tangential
compliance, without Stribeck; alpha of the elastoplastic law, 0 below the breakaway deflection and while the
bristle unloads, or 1 (LuGre): FootContact's doc). The forces are continuous
at touchdown (the damping fades in over d_c, the friction over f_on) and at lift-off (F_n reaches zero
there); what remains are kinks of the right-hand side, which the stepper's RK4 crosses at its fixed step
(docs/quadruped_plant.md measures the error across them).
"""
from __future__ import annotations

import math

import numpy as np
from ..jit import compiled, inlined

from ehas_kinematics.leg_kernel import (G_HCU, G_KCL, G_KF, G_LCCC, G_LRCP, G_SIZE, N_POINTS, P_H, P_K, P_LC,
                                        P_LR, P_UC, P_UR, angles_from_strokes, leg_points)


__all__ = ['N_BODY_STATE', 'N_QUAD_ACTUATORS', 'QUADRUPED_CHANNELS', 'pack_quadruped_mechanism',
           'quadruped_rates', 'quadruped_outputs', 'hose_force', 'MP_HOSE']

#: the mechanism's entries in the state after the actuators' 4 n: the body's 12, the feet's bristles 8
N_BODY_STATE = 20
N_QUAD_ACTUATORS = 12
_NU = 18                      # generalized speeds: body 6 + 4 legs x 3

# ---- packed mechanism row (after the leg geometry g[:G_SIZE]) ----
_NAMES = ('at_c', 'at_r', 'closed_t',
          'ox1', 'oy1', 'ox2', 'oy2', 'ox3', 'oy3', 'ox4', 'oy4',
          'sig1', 'sig2', 'sig3', 'sig4', 'sy1', 'sy2', 'sy3', 'sy4',
          'body_mass', 'com_x', 'com_y', 'com_z', 'body_dx', 'body_dy', 'body_dz',
          'm_u', 'd_u', 'm_l', 'd_l', 'm_cl', 'd_cl', 'm_pl', 'd_pl', 'm_cu', 'd_cu', 'off_cu', 'm_pu', 'd_pu', 'off_pu',
          'gravity', 'k_c', 'c_c', 'depth_c', 'mu', 's0', 's1', 'f_on', 'ground', 'suspended', 'hose_x', 'hose_y', 'hose_z', 'elastoplastic',
          'breakaway')
_IX = {name: G_SIZE + i for i, name in enumerate(_NAMES)}
N_MP = G_SIZE + len(_NAMES)
MP_ATC, MP_ATR, MP_CLT = _IX['at_c'], _IX['at_r'], _IX['closed_t']
MP_O = _IX['ox1']             # anchors (ox, oy) x 4
MP_SIG = _IX['sig1']
MP_SY = _IX['sy1']
MP_BM = _IX['body_mass']
MP_COM = _IX['com_x']
MP_BD = _IX['body_dx']
MP_LINKS = _IX['m_u']         # (mass, half-spread) x 4, then the upper cylinder's (m, d, offset) x 2
MP_GRAV = _IX['gravity']
MP_K, MP_C, MP_DC, MP_MU, MP_S0, MP_S1, MP_FON, MP_GROUND = (_IX[k] for k in ('k_c', 'c_c', 'depth_c', 'mu', 's0', 's1',
                                                                              'f_on', 'ground'))
MP_SUSP = _IX['suspended']
MP_EP, MP_BA = _IX['elastoplastic'], _IX['breakaway']
MP_HOSE = _IX['hose_x']

#: mechanism output channels (SI): body pose and velocity in {W}, per foot its position, contact force, state
QUADRUPED_CHANNELS = (('body/x', 'body/y', 'body/z', 'body/roll', 'body/pitch', 'body/yaw',
                       'body/vx', 'body/vy', 'body/vz')
                      + tuple(f'foot_{j}/{c}' for j in (1, 2, 3, 4)
                              for c in ('x', 'y', 'z', 'fx', 'fy', 'fz', 'contact'))
                      + ('hose/fx', 'hose/fy', 'hose/fz'))


def _spread(mass: float, inertia: float) -> float:
    """Half-spread sqrt(I/m) of the two point masses m/2 that carry a slender rod's inertia (0 if m = 0)."""
    return math.sqrt(inertia / mass) if mass > 0.0 else 0.0


def pack_quadruped_mechanism(mech) -> np.ndarray:
    """Mechanism row of a :class:`ehas_plant.rig.quadruped_mechanism.QuadrupedMechanism` (masses: geometry.masses)."""
    geo = mech.geometry
    ms, b, c, tg = geo.masses, mech.bodies, mech.contact, geo.transverse
    mbody = ms.body_mass
    ix, iy, iz = b.body_inertia_x, b.body_inertia_y, b.body_inertia_z
    second = (0.5 * (iy + iz - ix), 0.5 * (ix + iz - iy), 0.5 * (ix + iy - iz))   # sum m x_k^2 about the COM
    v = dict(at_c=tg.at_c, at_r=tg.at_r, closed_t=tg.closed_length,
             body_mass=mbody, com_x=ms.body_com_x, com_y=ms.body_com_y, com_z=ms.body_com_z,
             body_dx=math.sqrt(3.0 * max(second[0], 0.0) / mbody), body_dy=math.sqrt(3.0 * max(second[1], 0.0) / mbody),
             body_dz=math.sqrt(3.0 * max(second[2], 0.0) / mbody),
             m_u=ms.upper_member_mass, d_u=_spread(ms.upper_member_mass, b.upper_member_inertia),
             m_l=ms.lower_member_mass, d_l=_spread(ms.lower_member_mass, b.lower_member_inertia),
             m_cl=ms.lower_cylinder_body_mass, d_cl=_spread(ms.lower_cylinder_body_mass, b.lower_cylinder_body_inertia),
             m_pl=ms.lower_piston_mass, d_pl=_spread(ms.lower_piston_mass, b.lower_piston_inertia),
             m_cu=b.upper_cylinder_body_mass, d_cu=_spread(b.upper_cylinder_body_mass, b.upper_cylinder_body_inertia),
             off_cu=b.upper_cap_to_body_com,
             m_pu=b.upper_piston_mass, d_pu=_spread(b.upper_piston_mass, b.upper_piston_inertia),
             off_pu=b.upper_rod_to_piston_com,
             gravity=mech.gravity, k_c=c.stiffness, c_c=c.damping, depth_c=c.damping_depth, mu=c.friction_coefficient,
             s0=c.tangential_stiffness, s1=c.tangential_damping, f_on=c.friction_onset_force, ground=c.ground_height, suspended=1.0 if mech.suspended else 0.0,
             hose_x=0.0, hose_y=0.0, hose_z=0.0, elastoplastic=1.0 if c.friction_model == 'elastoplastic' else 0.0,
             breakaway=c.breakaway_ratio)
    for j in (1, 2, 3, 4):
        ox, oy, _ = geo.anchor_offset(j)
        v[f'ox{j}'], v[f'oy{j}'] = ox, oy
        v[f'sig{j}'] = float(geo.sigma(j))
        v[f'sy{j}'] = float(np.sign(oy))
    out = np.empty(N_MP)
    out[:G_SIZE] = geo.leg.pack()
    out[G_SIZE:] = [v[n] for n in _NAMES]
    return out


# ------------------------------------------------------------------------------------------- kernels
@inlined
def _elastoplastic_alpha(ratio: float, breakaway: float, loading: float) -> float:
    """alpha of the elastoplastic bristle law (FootContact doc) at |z| = ``ratio`` z_ss, z_ba = ``breakaway``
    z_ss, times ``loading`` = max(0, cos) of the angle between v_t and z (0: the bristle unloads), so that
    alpha is continuous in the direction of v_t."""
    if loading <= 0.0 or ratio <= breakaway:
        return 0.0
    if ratio >= 1.0:
        return loading
    return (0.5 + 0.5 * math.sin(math.pi * (ratio - 0.5 * (1.0 + breakaway)) / (1.0 - breakaway))) * loading


@inlined
def _rotation(phi, th, psi, r):
    """R = Rz(psi) Ry(th) Rx(phi) into r (3, 3)."""
    cf, sf = math.cos(phi), math.sin(phi)
    ct, st = math.cos(th), math.sin(th)
    cp, sp = math.cos(psi), math.sin(psi)
    r[0, 0] = cp * ct
    r[0, 1] = cp * st * sf - sp * cf
    r[0, 2] = cp * st * cf + sp * sf
    r[1, 0] = sp * ct
    r[1, 1] = sp * st * sf + cp * cf
    r[1, 2] = sp * st * cf - cp * sf
    r[2, 0] = -st
    r[2, 1] = ct * sf
    r[2, 2] = ct * cf


@inlined
def _accumulate(mm, f, mass, vv, nv, idx, ax, ay, az, gx, gy, gz):
    """M[idx, idx] += m V^T V and f[idx] += m V^T (g_b - a_vp) for one point mass (V = vv[:, :nv])."""
    bx, by, bz = mass * (gx - ax), mass * (gy - ay), mass * (gz - az)
    for a in range(nv):
        va0, va1, va2 = vv[0, a], vv[1, a], vv[2, a]
        ia = idx[a]
        f[ia] += va0 * bx + va1 * by + va2 * bz
        for b in range(a, nv):
            s = mass * (va0 * vv[0, b] + va1 * vv[1, b] + va2 * vv[2, b])
            mm[ia, idx[b]] += s


@inlined
def _body_columns(vv, cx, cy, cz):
    """Partial velocities of a point c of the body frame: e_k (v_b), e_k x c (w_b)."""
    for r in range(3):
        for col in range(6):
            vv[r, col] = 0.0
    vv[0, 0] = 1.0
    vv[1, 1] = 1.0
    vv[2, 2] = 1.0
    vv[1, 3], vv[2, 3] = -cz, cy           # e_X x c = (0, -c_z, c_y)
    vv[0, 4], vv[2, 4] = cz, -cx           # e_Y x c = (c_z, 0, -c_x)
    vv[0, 5], vv[1, 5] = -cy, cx           # e_Z x c = (-c_y, c_x, 0)


@inlined
def _axis(px, pz, pax, paz, pbx, pbz, pvx, pvz, qx, qz, qax, qaz, qbx, qbz, qvx, qvz, ad, bd, out):
    """Cylinder axis between cap pin P and rod pin Q (leg plane): out = (e, de/dalpha, de/dbeta, e_vp) (8),
    returns (stroke Jacobian dL/dalpha, dL/dbeta, L_vp) (spec 2.1 velocities; leg_links)."""
    dx, dz = qx - px, qz - pz
    big = math.sqrt(dx * dx + dz * dz)
    ex, ez = dx / big, dz / big
    dax, daz = qax - pax, qaz - paz
    dbx, dbz = qbx - pbx, qbz - pbz
    avx, avz = qvx - pvx, qvz - pvz
    ddx, ddz = dax * ad + dbx * bd, daz * ad + dbz * bd
    jya = ex * dax + ez * daz
    jyb = ex * dbx + ez * dbz
    ld = ex * ddx + ez * ddz
    edx, edz = (ddx - ex * ld) / big, (ddz - ez * ld) / big
    yvp = edx * ddx + edz * ddz + ex * avx + ez * avz
    out[0], out[1] = ex, ez
    out[2], out[3] = (dax - ex * jya) / big, (daz - ez * jya) / big
    out[4], out[5] = (dbx - ex * jyb) / big, (dbz - ez * jyb) / big
    out[6], out[7] = (avx - 2.0 * edx * ld - ex * yvp) / big, (avz - 2.0 * edz * ld - ez * yvp) / big
    return jya, jyb, yvp


@inlined
def _leg_point(pl, base, axis, s, ad, bd, td, sig, sy, cphi, sphi, ox, oy, wb, vb, vv, c3):
    """A leg point P = base + s axis (leg plane, each 8 values: value, d/dalpha, d/dbeta, velocity product).

    Writes the point's 9 partial velocities into vv (body axes) and c3 = (c, c', a_vp) (9); returns nothing.
    """
    px = base[0] + s * axis[0]
    pz = base[1] + s * axis[1]
    pax = base[2] + s * axis[2]
    paz = base[3] + s * axis[3]
    pbx = base[4] + s * axis[4]
    pbz = base[5] + s * axis[5]
    pvx = base[6] + s * axis[6]
    pvz = base[7] + s * axis[7]
    # c = o + Q P, Q P = (sig P_x, -sin(phi) P_z, cos(phi) P_z), phi = s_y theta
    qpx, qpy, qpz = sig * px, -sphi * pz, cphi * pz
    cx, cy, cz = ox + qpx, oy + qpy, qpz
    _body_columns(vv, cx, cy, cz)
    vv[0, 6], vv[1, 6], vv[2, 6] = sig * pax, -sphi * paz, cphi * paz
    vv[0, 7], vv[1, 7], vv[2, 7] = sig * pbx, -sphi * pbz, cphi * pbz
    vv[0, 8], vv[1, 8], vv[2, 8] = 0.0, -sy * qpz, sy * qpy            # s_y e_X x Q P
    wx = vv[0, 6] * ad + vv[0, 7] * bd                                 # in-plane velocity Q P_q q'
    wy = vv[1, 6] * ad + vv[1, 7] * bd
    wz = vv[2, 6] * ad + vv[2, 7] * bd
    dcx = wx
    dcy = wy + vv[1, 8] * td
    dcz = wz + vv[2, 8] * td
    st = sy * td
    # c_vp = s_y theta' e_X x (c' + w) + Q P_vp
    cvx = sig * pvx
    cvy = -st * (dcz + wz) - sphi * pvz
    cvz = st * (dcy + wy) + cphi * pvz
    w0, w1, w2 = wb[0], wb[1], wb[2]
    # w x v_b + w x (w x c) + 2 w x c' + c_vp
    u0 = w1 * cz - w2 * cy
    u1 = w2 * cx - w0 * cz
    u2 = w0 * cy - w1 * cx
    c3[0], c3[1], c3[2] = cx, cy, cz
    c3[3], c3[4], c3[5] = dcx, dcy, dcz
    c3[6] = (w1 * vb[2] - w2 * vb[1]) + (w1 * u2 - w2 * u1) + 2.0 * (w1 * dcz - w2 * dcy) + cvx
    c3[7] = (w2 * vb[0] - w0 * vb[2]) + (w2 * u0 - w0 * u2) + 2.0 * (w2 * dcx - w0 * dcz) + cvy
    c3[8] = (w0 * vb[1] - w1 * vb[0]) + (w0 * u1 - w1 * u0) + 2.0 * (w0 * dcy - w1 * dcx) + cvz


@inlined
def _cholesky_solve(a, b, n):
    """Solve a x = b in place (b <- x) for symmetric positive definite a (upper triangle given; a overwritten)."""
    for j in range(n):
        s = a[j, j]
        for k in range(j):
            s -= a[k, j] * a[k, j]
        d = math.sqrt(s)
        a[j, j] = d
        for i in range(j + 1, n):
            s = a[j, i]
            for k in range(j):
                s -= a[k, j] * a[k, i]
            a[j, i] = s / d
    for i in range(n):                 # R^T z = b
        s = b[i]
        for k in range(i):
            s -= a[k, i] * b[k]
        b[i] = s / a[i, i]
    for i in range(n - 1, -1, -1):     # R x = z
        s = b[i]
        for k in range(i + 1, n):
            s -= a[i, k] * b[k]
        b[i] = s / a[i, i]


@compiled
def quadruped_core(mp, x, n, force, dx, diag):
    """The mechanism's rows of dx/dt (module doc); ``diag`` (4, 7) per foot: world (X, Y, Z), force (3), contact."""
    g = mp[:G_SIZE]
    grav = mp[MP_GRAV]
    o = 4 * n
    phi, th, psi = x[o + 3], x[o + 4], x[o + 5]
    vb = x[o + 6:o + 9]
    wb = x[o + 9:o + 12]
    rot = np.empty((3, 3))
    _rotation(phi, th, psi, rot)
    gbx, gby, gbz = -grav * rot[2, 0], -grav * rot[2, 1], -grav * rot[2, 2]      # R^T (0, 0, -g)
    mm = np.zeros((_NU, _NU))
    f = np.zeros(_NU)
    vv = np.empty((3, 9))
    idx = np.empty(9, dtype=np.int64)
    c3 = np.empty(9)
    pts = np.empty((N_POINTS, 2))
    for a in range(6):
        idx[a] = a
    # --- the body's six point masses
    mb = mp[MP_BM] / 6.0
    for k in range(3):
        for sgn in (-1.0, 1.0):
            cx, cy, cz = mp[MP_COM], mp[MP_COM + 1], mp[MP_COM + 2]
            d = sgn * mp[MP_BD + k]
            if k == 0:
                cx += d
            elif k == 1:
                cy += d
            else:
                cz += d
            _body_columns(vv, cx, cy, cz)
            # a_vp = w x v_b + w x (w x c)
            u0 = wb[1] * cz - wb[2] * cy
            u1 = wb[2] * cx - wb[0] * cz
            u2 = wb[0] * cy - wb[1] * cx
            _accumulate(mm, f, mb, vv, 6, idx,
                        (wb[1] * vb[2] - wb[2] * vb[1]) + (wb[1] * u2 - wb[2] * u1),
                        (wb[2] * vb[0] - wb[0] * vb[2]) + (wb[2] * u0 - wb[0] * u2),
                        (wb[0] * vb[1] - wb[1] * vb[0]) + (wb[0] * u1 - wb[1] * u0), gbx, gby, gbz)
    # --- hose tension at C (world force -> body axes), Q = [F_b; 0 x F_b]
    hx, hy, hz = mp[MP_HOSE], mp[MP_HOSE + 1], mp[MP_HOSE + 2]
    f[0] += rot[0, 0] * hx + rot[1, 0] * hy + rot[2, 0] * hz
    f[1] += rot[0, 1] * hx + rot[1, 1] * hy + rot[2, 1] * hz
    f[2] += rot[0, 2] * hx + rot[1, 2] * hy + rot[2, 2] * hz
    # --- the legs
    base = np.empty(8)
    axis = np.empty(8)
    el = np.empty(8)
    eu = np.empty(8)
    jac = np.empty((4, 6))          # per leg: J_la, J_lb, J_ub, y_l,vp, y_u,vp, dy_t/dtheta ... (5: d2y_t)
    d2t = np.empty(4)
    atc, atr = mp[MP_ATC], mp[MP_ATR]
    for j in range(4):
        i0 = 3 * j
        y_l, y_u, y_t = x[i0], x[i0 + 1], x[i0 + 2]
        v_l, v_u, v_t = x[n + i0], x[n + i0 + 1], x[n + i0 + 2]
        alpha, beta = angles_from_strokes(g, y_l, y_u)
        leg_points(g, alpha, beta, pts)
        big_t = y_t + mp[MP_CLT]
        s_t = (big_t * big_t - atc * atc - atr * atr) / (2.0 * atc * atr)
        s_t = 1.0 if s_t > 1.0 else (-1.0 if s_t < -1.0 else s_t)
        theta = math.asin(s_t)                                   # 2.13c (acos - pi/2)
        dyt = atc * atr * math.cos(theta) / big_t                 # dy_t/dtheta (spec 2.4)
        d2yt = -atc * atr * math.sin(theta) / big_t - dyt * dyt / big_t
        hx_, hz_ = pts[P_H, 0], pts[P_H, 1]
        kx, kz = pts[P_K, 0], pts[P_K, 1]
        lcx, lcz = pts[P_LC, 0], pts[P_LC, 1]
        lrx, lrz = pts[P_LR, 0], pts[P_LR, 1]
        ucx, ucz = pts[P_UC, 0], pts[P_UC, 1]
        urx, urz = pts[P_UR, 0], pts[P_UR, 1]
        # joint rates from the stroke rates (stroke Jacobian, spec 2.1 velocities)
        kbx, kbz = -(kz - hz_), kx - hx_
        lcbx, lcbz = -(lcz - hz_), lcx - hx_
        lrax, lraz = (lrz - kz), -(lrx - kx)
        urbx, urbz = -(urz - hz_), urx - hx_
        dlx, dlz = lrx - lcx, lrz - lcz
        ll = math.sqrt(dlx * dlx + dlz * dlz)
        jla = (dlx * lrax + dlz * lraz) / ll
        jlb = (dlx * (kbx - lcbx) + dlz * (kbz - lcbz)) / ll
        dux, duz = urx - ucx, urz - ucz
        lu = math.sqrt(dux * dux + duz * duz)
        jub = (dux * urbx + duz * urbz) / lu
        bd = v_u / jub
        ad = (v_l - jlb * bd) / jla
        td = v_t / dyt
        ad2, bd2 = ad * ad, bd * bd
        kvx, kvz = -(kx - hx_) * bd2, -(kz - hz_) * bd2
        jyl = _axis(lcx, lcz, 0.0, 0.0, lcbx, lcbz, -(lcx - hx_) * bd2, -(lcz - hz_) * bd2,
                    lrx, lrz, lrax, lraz, kbx, kbz, kvx - (lrx - kx) * ad2, kvz - (lrz - kz) * ad2, ad, bd, el)
        jyu = _axis(ucx, ucz, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
                    urx, urz, 0.0, 0.0, urbx, urbz, -(urx - hx_) * bd2, -(urz - hz_) * bd2, ad, bd, eu)
        jac[j, 0], jac[j, 1], jac[j, 2] = jla, jlb, jub
        jac[j, 3], jac[j, 4], jac[j, 5] = jyl[2], jyu[2], dyt
        d2t[j] = d2yt * td * td
        sig, sy = mp[MP_SIG + j], mp[MP_SY + j]
        ox, oy = mp[MP_O + 2 * j], mp[MP_O + 2 * j + 1]
        cphi, sphi = math.cos(sy * theta), math.sin(sy * theta)
        for a in range(3):
            idx[6 + a] = 6 + i0 + a
        # actuator forces through the strokes' Jacobian (spec 2.7)
        f[6 + i0] += jla * force[i0]
        f[7 + i0] += jlb * force[i0] + jub * force[i0 + 1]
        f[8 + i0] += dyt * force[i0 + 2]
        # the links as point pairs: (base, axis, offset along the axis, mass, half-spread)
        sb, cb = math.sin(beta), math.cos(beta)
        sa, ca = math.sin(alpha), math.cos(alpha)
        for item in range(7):
            if item == 0:       # upper member M: h + s u_hk
                base[0], base[1], base[2], base[3], base[4], base[5], base[6], base[7] = hx_, hz_, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
                axis[0], axis[1], axis[2], axis[3] = sb, -cb, 0.0, 0.0
                axis[4], axis[5], axis[6], axis[7] = cb, sb, -sb * bd2, cb * bd2
                off, mass, spread = g[G_HCU], mp[MP_LINKS], mp[MP_LINKS + 1]
            elif item == 1:     # lower member L: k + s u_kf
                base[0], base[1], base[2], base[3], base[4], base[5], base[6], base[7] = kx, kz, 0.0, 0.0, kbx, kbz, kvx, kvz
                axis[0], axis[1], axis[2], axis[3] = -sa, -ca, -ca, sa
                axis[4], axis[5], axis[6], axis[7] = 0.0, 0.0, sa * ad2, ca * ad2
                off, mass, spread = g[G_KCL], mp[MP_LINKS + 2], mp[MP_LINKS + 3]
            elif item == 2:     # lower cylinder body: l_c + s e_l
                base[0], base[1], base[2], base[3] = lcx, lcz, 0.0, 0.0
                base[4], base[5], base[6], base[7] = lcbx, lcbz, -(lcx - hx_) * bd2, -(lcz - hz_) * bd2
                for q in range(8):
                    axis[q] = el[q]
                off, mass, spread = g[G_LCCC], mp[MP_LINKS + 4], mp[MP_LINKS + 5]
            elif item == 3:     # lower piston + rod: l_r - s e_l
                base[0], base[1], base[2], base[3] = lrx, lrz, lrax, lraz
                base[4], base[5], base[6], base[7] = kbx, kbz, kvx - (lrx - kx) * ad2, kvz - (lrz - kz) * ad2
                for q in range(8):
                    axis[q] = el[q]
                off, mass, spread = -g[G_LRCP], mp[MP_LINKS + 6], mp[MP_LINKS + 7]
            elif item == 4:     # upper cylinder body: u_c + s e_u (optional, spec 7 G4)
                base[0], base[1], base[2], base[3], base[4], base[5], base[6], base[7] = ucx, ucz, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
                for q in range(8):
                    axis[q] = eu[q]
                off, mass, spread = mp[MP_LINKS + 10], mp[MP_LINKS + 8], mp[MP_LINKS + 9]
            elif item == 5:     # upper piston + rod: u_r - s e_u
                base[0], base[1], base[2], base[3] = urx, urz, 0.0, 0.0
                base[4], base[5], base[6], base[7] = urbx, urbz, -(urx - hx_) * bd2, -(urz - hz_) * bd2
                for q in range(8):
                    axis[q] = eu[q]
                off, mass, spread = -mp[MP_LINKS + 13], mp[MP_LINKS + 11], mp[MP_LINKS + 12]
            else:               # the foot tip: k + kf u_kf (massless: the contact point)
                base[0], base[1], base[2], base[3], base[4], base[5], base[6], base[7] = kx, kz, 0.0, 0.0, kbx, kbz, kvx, kvz
                axis[0], axis[1], axis[2], axis[3] = -sa, -ca, -ca, sa
                axis[4], axis[5], axis[6], axis[7] = 0.0, 0.0, sa * ad2, ca * ad2
                off, mass, spread = g[G_KF], 0.0, 0.0
            if item < 6:
                if mass <= 0.0:
                    continue
                for sgn in (-1.0, 1.0):
                    _leg_point(pts, base, axis, off + sgn * spread, ad, bd, td, sig, sy, cphi, sphi, ox, oy, wb, vb,
                               vv, c3)
                    _accumulate(mm, f, 0.5 * mass, vv, 9, idx, c3[6], c3[7], c3[8], gbx, gby, gbz)
                continue
            # --- foot contact (spec 8 [A])
            _leg_point(pts, base, axis, off, ad, bd, td, sig, sy, cphi, sphi, ox, oy, wb, vb, vv, c3)
            cx, cy, cz = c3[0], c3[1], c3[2]
            # world velocity R (v_b + w x c + c')
            bvx = vb[0] + wb[1] * cz - wb[2] * cy + c3[3]
            bvy = vb[1] + wb[2] * cx - wb[0] * cz + c3[4]
            bvz = vb[2] + wb[0] * cy - wb[1] * cx + c3[5]
            fx = x[o] + rot[0, 0] * cx + rot[0, 1] * cy + rot[0, 2] * cz
            fy = x[o + 1] + rot[1, 0] * cx + rot[1, 1] * cy + rot[1, 2] * cz
            fz = x[o + 2] + rot[2, 0] * cx + rot[2, 1] * cy + rot[2, 2] * cz
            wvx = rot[0, 0] * bvx + rot[0, 1] * bvy + rot[0, 2] * bvz
            wvy = rot[1, 0] * bvx + rot[1, 1] * bvy + rot[1, 2] * bvz
            wvz = rot[2, 0] * bvx + rot[2, 1] * bvy + rot[2, 2] * bvz
            pen = mp[MP_GROUND] - fz
            fnx, fny, fnz = 0.0, 0.0, 0.0
            touching = 0.0
            fn = 0.0
            if pen > 0.0:
                ramp = pen / mp[MP_DC]
                if ramp > 1.0:
                    ramp = 1.0
                fn = mp[MP_K] * pen - mp[MP_C] * ramp * wvz
                if fn > 0.0:
                    touching = 1.0
                else:
                    fn = 0.0
            # bristle friction (FootContact doc): z' = v_t - alpha s0 |v_t| z / g, g = mu (F_n + f_on),
            # F_t = -w (s0 z + s1 z')
            zx, zy = x[o + 12 + 2 * j], x[o + 13 + 2 * j]
            speed = math.sqrt(wvx * wvx + wvy * wvy)
            rate = 0.0
            if mp[MP_MU] > 0.0:
                g_ss = mp[MP_MU] * (fn + mp[MP_FON])
                rate = mp[MP_S0] * speed / g_ss
                if mp[MP_EP] > 0.0:
                    zn = math.sqrt(zx * zx + zy * zy)
                    cos = (wvx * zx + wvy * zy) / (speed * zn) if speed * zn > 0.0 else 0.0
                    rate *= _elastoplastic_alpha(mp[MP_S0] * zn / g_ss, mp[MP_BA], cos)
            dzx = wvx - rate * zx
            dzy = wvy - rate * zy
            dx[o + 12 + 2 * j] = dzx
            dx[o + 13 + 2 * j] = dzy
            if touching > 0.0:
                wgt = fn / mp[MP_FON]
                if wgt > 1.0:
                    wgt = 1.0
                if mp[MP_MU] > 0.0:
                    fnx = -wgt * (mp[MP_S0] * zx + mp[MP_S1] * dzx)
                    fny = -wgt * (mp[MP_S0] * zy + mp[MP_S1] * dzy)
                fnz = fn
            diag[j, 0], diag[j, 1], diag[j, 2] = fx, fy, fz
            diag[j, 3], diag[j, 4], diag[j, 5], diag[j, 6] = fnx, fny, fnz, touching
            if touching > 0.0:
                fbx = rot[0, 0] * fnx + rot[1, 0] * fny + rot[2, 0] * fnz        # R^T F
                fby = rot[0, 1] * fnx + rot[1, 1] * fny + rot[2, 1] * fnz
                fbz = rot[0, 2] * fnx + rot[1, 2] * fny + rot[2, 2] * fnz
                for a in range(9):
                    f[idx[a]] += vv[0, a] * fbx + vv[1, a] * fby + vv[2, a] * fbz
    if mp[MP_SUSP] > 0.0:
        for a in range(6):
            for b in range(_NU):
                mm[a, b] = 0.0
            mm[a, a] = 1.0
            f[a] = 0.0
    _cholesky_solve(mm, f, _NU)
    # strokes' accelerations
    for j in range(4):
        i0 = 3 * j
        add, bdd, tdd = f[6 + i0], f[7 + i0], f[8 + i0]
        dx[n + i0] = jac[j, 0] * add + jac[j, 1] * bdd + jac[j, 3]
        dx[n + i0 + 1] = jac[j, 2] * bdd + jac[j, 4]
        dx[n + i0 + 2] = jac[j, 5] * tdd + d2t[j]
    # body: p' = R v_b, Euler rates (ZYX) from w_b, then u_b'
    for r in range(3):
        dx[o + r] = rot[r, 0] * vb[0] + rot[r, 1] * vb[1] + rot[r, 2] * vb[2]
    cf, sf = math.cos(phi), math.sin(phi)
    ct = math.cos(th)
    q = wb[1] * sf + wb[2] * cf
    dx[o + 3] = wb[0] + q * math.tan(th)
    dx[o + 4] = wb[1] * cf - wb[2] * sf
    dx[o + 5] = q / ct
    for a in range(6):
        dx[o + 6 + a] = f[a]


@compiled
def quadruped_rates(mp, x, n, force, dx):
    """Stepper entry (kind MECH_QUADRUPED): dx[n:2n] and dx[4n:4n+12] (module doc)."""
    diag = np.empty((4, 7))
    quadruped_core(mp, x, n, force, dx, diag)


@compiled
def quadruped_outputs(mp, x, n, out):
    """``out`` = the values of :data:`QUADRUPED_CHANNELS` at state x."""
    o = 4 * n
    diag = np.empty((4, 7))
    dx = np.empty(x.shape[0])
    force = np.zeros(n)
    quadruped_core(mp, x, n, force, dx, diag)
    for r in range(6):
        out[r] = x[o + r]
    for r in range(3):
        out[6 + r] = dx[o + r]
    for j in range(4):
        for c in range(7):
            out[9 + 7 * j + c] = diag[j, c]
    out[37], out[38], out[39] = mp[MP_HOSE], mp[MP_HOSE + 1], mp[MP_HOSE + 2]


# ------------------------------------------------------------------------------------------- hose tension
_HOSE_WEIGHTS = (0.5, 0.3, 0.2)
_HOSE_RATIOS = (1.0, 1.618, 2.718)


class HoseProfile:
    """The hose-tension force of :class:`ehas_plant.rig.quadruped_mechanism.HoseTension` as a function of time."""

    def __init__(self, hose) -> None:
        self.amplitude = np.array([hose.amplitude_x, hose.amplitude_y, hose.amplitude_z], dtype=float)
        self.omega = 2.0 * math.pi * hose.frequency * np.array(_HOSE_RATIOS)
        self.weights = np.array(_HOSE_WEIGHTS)
        self.phase = np.random.default_rng(int(hose.seed)).uniform(0.0, 2.0 * math.pi, (3, 3))   # [axis, term]

    def force(self, t: float) -> np.ndarray:
        """F(t) [N] in {W}, each axis within [0, A_k]."""
        s = np.sin(self.omega[None, :] * t + self.phase) @ self.weights
        return 0.5 * self.amplitude * (1.0 + s)


def hose_force(hose, t: float) -> np.ndarray:
    """Convenience: HoseProfile(hose).force(t)."""
    return HoseProfile(hose).force(t)


# ------------------------------------------------------------------------------------------- rest
def mechanism_accelerations(mp: np.ndarray, x: np.ndarray, n: int, force: np.ndarray) -> np.ndarray:
    """dx/dt of the mechanism's rows at state x under the actuator forces (the chamber rows left zero)."""
    dx = np.zeros(x.shape[0])
    quadruped_core(mp, x, n, np.asarray(force, dtype=float), dx, np.empty((4, 7)))
    return dx


def rest_pose(mp: np.ndarray, geometry, n: int, lift: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(strokes y0, holding actuator forces, the body's 12 state entries) of the robot standing still.

    The strokes are the kinematics' rest rectangle (spec 4.2 start, 5.1: ``QuadrupedGeometry.rest_strokes``),
    v = 0. At v = 0 the friction vanishes (it is regularised), so each foot carries only its normal force;
    the body's height Z and its roll and pitch are the unknowns of the vertical equilibrium on the four
    contact springs (X = Y = yaw = 0: nothing pushes sideways). For a given (Z, roll, pitch) the stroke
    accelerations are affine in the actuator forces, acc = A F + b (as the leg's ``rest_forces``): F solves
    the 12 stroke rows, and (Z, roll, pitch) make the body's Z, roll and pitch accelerations vanish
    (``scipy.optimize.root``). Raises ConfigError without a standing equilibrium. ``suspended`` (``mp``):
    the body is held at z_a + ``lift`` and the legs hang (the feet ``lift`` above the ground): F from the
    stroke rows alone.
    """
    from ...errors import ConfigError
    y0 = np.array(geometry.rest_strokes(), dtype=float)
    m = 4 * n + N_BODY_STATE

    def state(z):
        x = np.zeros(m)
        x[:n] = y0
        x[4 * n + 2] = geometry.anchor_height + z[0]
        x[4 * n + 3] = z[1]
        x[4 * n + 4] = z[2]
        return x

    def forces(x):
        b = mechanism_accelerations(mp, x, n, np.zeros(n))
        a = np.empty((n + 6, n))
        e = np.zeros(n)
        for j in range(n):
            e[:] = 0.0
            e[j] = 1.0
            d = mechanism_accelerations(mp, x, n, e)
            a[:n, j] = d[n:2 * n] - b[n:2 * n]
            a[n:, j] = d[4 * n + 6:4 * n + 12] - b[4 * n + 6:4 * n + 12]
        f = np.linalg.solve(a[:n], -b[n:2 * n])
        return f, b, a

    if mp[MP_SUSP] > 0.0:
        x = state(np.array([lift, 0.0, 0.0]))
        return y0, forces(x)[0], x[4 * n:]
    weight = (mp[MP_BM] + 4.0 * (mp[MP_LINKS] + mp[MP_LINKS + 2] + mp[MP_LINKS + 4] + mp[MP_LINKS + 6]
                                 + mp[MP_LINKS + 8] + mp[MP_LINKS + 11])) * mp[MP_GRAV]

    def residual(z):
        x = state(z)
        f, b, a = forces(x)
        acc = b[4 * n + 6:4 * n + 12] + a[n:] @ f
        return np.array([acc[2], acc[3], acc[4]])        # v_b,z', w_b,x', w_b,y'

    # Newton on (Z - z_a, roll, pitch) with a forward-difference Jacobian (the residual is smooth and nearly
    # linear: the contact springs' load-deflection)
    z = np.array([-weight / (4.0 * mp[MP_K]), 0.0, 0.0])
    r = residual(z)
    for _ in range(30):
        jac = np.empty((3, 3))
        for k in range(3):
            dz = np.zeros(3)
            dz[k] = 1e-7
            jac[:, k] = (residual(z + dz) - r) / 1e-7
        z = z - np.linalg.solve(jac, r)
        r = residual(z)
        if np.max(np.abs(r)) < 1e-10:
            break
    else:
        raise ConfigError(f'no standing equilibrium of the quadruped at its rest strokes (residual {r})')
    x = state(z)
    f, b, a = forces(x)
    acc = b[4 * n + 6:4 * n + 12] + a[n:] @ f
    if np.max(np.abs(acc)) > 1e-6:
        raise ConfigError(f'quadruped rest: the body still accelerates ({acc}) with the holding forces')
    return y0, f, x[4 * n:]
