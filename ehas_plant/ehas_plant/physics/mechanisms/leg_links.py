"""The serial leg's links as a mechanism: rigid-body forward dynamics in the strokes (spec 1.1, 1.2, 2.2, 2.7, 6.1).

Bodies (planar, in the leg frame of spec 0.1, z up), each a mass m at its COM and an
inertia I about it [A: slender rods, values in the rig file]:

* the upper member M (h-k), rotating about the hip h with beta; COM c_u at hc_u on h-k;
* the lower member L (k-f), rotating about the knee k with alpha (clockwise for +alpha);
  COM c_l at kc_l on k-f;
* each cylinder's body (barrel), pivoting at its cap pin on the cylinder axis, COM at
  ``cap_to_body_com`` from the cap pin; each piston + rod, pinned at its rod pin, COM at
  ``rod_to_piston_com`` from the rod pin towards the cap (spec 1.1 l_c c_c, l_r c_p; the
  Table 2.2 'N' read as kg, spec 7 G3). The thesis gives these for the lower cylinder;
  the upper cylinder's are rig-file parameters (0 kg by default: spec 7 G4, "not used").

Geometry from :mod:`ehas_kinematics.leg_kernel` (the packed LegGeometry ``g``):
``angles_from_strokes`` (spec 2.2) and ``leg_points`` (spec 0.1, 1.1). The points'
derivatives follow from the rigid rotations: a point P on M has dP/dbeta = R(P - h),
a point on L dP/dalpha = -R(P - k) and dP/dbeta = R(k - h), R(x, z) = (-z, x); their
velocity-product (centripetal) accelerations are -(P - h) beta'^2 and
-(k - h) beta'^2 - (P - k) alpha'^2. A cylinder axis e = D/|D|, D = rod pin - cap pin:
de/dq = (dD/dq - e (e . dD/dq))/L and, at q'' = 0, e'' = (a_D - 2 e' L' - e (e' . D' + e . a_D))/L,
its angular rate e x e'.

Equations of motion (Kane / d'Alembert, generalized coordinates q = (alpha, beta)):

    M(q) q'' = Q_g(q) + J_y^T F + J_f^T F_floor - h(q, q')
    M = sum_b m_b J_b^T J_b + I_b j_b^T j_b,   h = sum_b m_b J_b^T a_b + I_b j_b^T w_b,   Q_g = sum_b m_b J_b^T (0, -g)

with J_b, j_b the COM-position and angle Jacobians, a_b, w_b their velocity-product
accelerations, J_y = d(y_l, y_u)/dq the stroke Jacobian (spec 2.1 velocities, 2.7
"take moments directly": the cylinder forces F act through J_y^T), F the actuator
forces along the strokes. The plant integrates the strokes: q' = J_y^{-1} y', and
y'' = J_y q'' + (J_y' q'), so both cylinders' accelerations come out coupled.

Optional floor [A], off by default (the serial bench hangs its foot in the air, spec 8):
a push-only normal spring-damper on the foot tip below ``floor_height``, frictionless.
"""
from __future__ import annotations

import math

import numpy as np
from ..jit import compiled, inlined


from ehas_kinematics.leg_kernel import (G_LCCC, G_LRCP, G_SIZE, N_POINTS, P_CL, P_CU, P_F, P_H, P_K, P_LC, P_LR,
                                        P_UC, P_UR, angles_from_strokes, leg_points)

__all__ = ['MECH_NAMES', 'N_MP', 'pack_leg_mechanism', 'leg_accelerations', 'LEG_ROLES', 'LEG_CHANNELS',
           'leg_outputs']

#: actuator order the mechanism expects (rig file actuator names)
LEG_ROLES = ('lower', 'upper')
#: mechanism output channels (SI): foot tip in the leg frame [m], joint angles [rad]
LEG_CHANNELS = ('foot/x', 'foot/z', 'joint/alpha', 'joint/beta')

MECH_NAMES = ('upper_member_mass', 'upper_member_inertia', 'lower_member_mass', 'lower_member_inertia',
              'lower_body_mass', 'lower_body_inertia', 'lower_piston_mass', 'lower_piston_inertia',
              'upper_body_mass', 'upper_body_inertia', 'upper_body_com', 'upper_piston_mass',
              'upper_piston_inertia', 'upper_piston_com', 'gravity', 'floor', 'floor_height', 'floor_stiffness',
              'floor_damping')
_O = G_SIZE
(M_MU, M_IU, M_ML, M_IL, M_MCL, M_ICL, M_MPL, M_IPL, M_MCU, M_ICU, M_DCU, M_MPU, M_IPU, M_DPU, M_GRAV, M_FLOOR,
 M_FZ, M_FK, M_FC) = range(_O, _O + len(MECH_NAMES))
N_MP = _O + len(MECH_NAMES)


def pack_leg_mechanism(g: np.ndarray, m, floor_height: float) -> np.ndarray:
    """Mechanism row: the packed geometry ``g``, then the masses, gravity and floor of a
    :class:`ehas_plant.rig.mechanisms.LegMechanism`; ``floor_height`` the floor's z [m]."""
    b = m.bodies
    values = dict(
        upper_member_mass=b.upper_member_mass, upper_member_inertia=b.upper_member_inertia,
        lower_member_mass=b.lower_member_mass, lower_member_inertia=b.lower_member_inertia,
        lower_body_mass=b.lower_cylinder_body_mass, lower_body_inertia=b.lower_cylinder_body_inertia,
        lower_piston_mass=b.lower_piston_mass, lower_piston_inertia=b.lower_piston_inertia,
        upper_body_mass=b.upper_cylinder_body_mass, upper_body_inertia=b.upper_cylinder_body_inertia,
        upper_body_com=b.upper_cap_to_body_com, upper_piston_mass=b.upper_piston_mass,
        upper_piston_inertia=b.upper_piston_inertia, upper_piston_com=b.upper_rod_to_piston_com,
        gravity=m.gravity, floor=1.0 if m.floor.enabled else 0.0, floor_height=floor_height,
        floor_stiffness=m.floor.stiffness, floor_damping=m.floor.damping,
    )
    out = np.empty(N_MP)
    out[:G_SIZE] = g
    out[G_SIZE:] = [values[n] for n in MECH_NAMES]
    return out


@inlined
def _point_body(m, inertia, jax, jaz, jbx, jbz, ja, jb, ax, az, w, grav):
    """Contributions of one body to (M00, M01, M11, h0, h1, Qg0, Qg1)."""
    return (m * (jax * jax + jaz * jaz) + inertia * ja * ja,
            m * (jax * jbx + jaz * jbz) + inertia * ja * jb,
            m * (jbx * jbx + jbz * jbz) + inertia * jb * jb,
            m * (jax * ax + jaz * az) + inertia * ja * w,
            m * (jbx * ax + jbz * az) + inertia * jb * w,
            -m * grav * jaz, -m * grav * jbz)


@inlined
def _cylinder(px, pz, pax, paz, pbx, pbz, pvx, pvz, qx, qz, qax, qaz, qbx, qbz, qvx, qvz, ad, bd,
              m_body, i_body, d_body, m_pist, i_pist, d_pist, grav):
    """One cylinder between cap pin P and rod pin Q (positions, q-partials, velocity products).

    Returns its bodies' contributions (7 values, as :func:`_point_body`), the stroke
    Jacobian (dy/dalpha, dy/dbeta) and the stroke's velocity-product acceleration.
    """
    dx = qx - px
    dz = qz - pz
    big_l = math.sqrt(dx * dx + dz * dz)
    ex = dx / big_l
    ez = dz / big_l
    dax, daz = qax - pax, qaz - paz          # dD/dalpha
    dbx, dbz = qbx - pbx, qbz - pbz          # dD/dbeta
    avx, avz = qvx - pvx, qvz - pvz          # a_D (velocity product)
    ddx = dax * ad + dbx * bd                # D'
    ddz = daz * ad + dbz * bd
    jya = ex * dax + ez * daz
    jyb = ex * dbx + ez * dbz
    ld = ex * ddx + ez * ddz                 # L'
    edx = (ddx - ex * ld) / big_l            # e'
    edz = (ddz - ez * ld) / big_l
    eax = (dax - ex * jya) / big_l           # de/dalpha
    eaz = (daz - ez * jya) / big_l
    ebx = (dbx - ex * jyb) / big_l           # de/dbeta
    ebz = (dbz - ez * jyb) / big_l
    yvp = edx * ddx + edz * ddz + ex * avx + ez * avz      # L'' at q'' = 0
    evx = (avx - 2.0 * edx * ld - ex * yvp) / big_l         # e'' at q'' = 0
    evz = (avz - 2.0 * edz * ld - ez * yvp) / big_l
    ja = ex * eaz - ez * eax                 # d(angle)/dalpha = e x de/dalpha
    jb = ex * ebz - ez * ebx
    w = ex * evz - ez * evx
    b = _point_body(m_body, i_body, pax + d_body * eax, paz + d_body * eaz, pbx + d_body * ebx,
                    pbz + d_body * ebz, ja, jb, pvx + d_body * evx, pvz + d_body * evz, w, grav)
    c = _point_body(m_pist, i_pist, qax - d_pist * eax, qaz - d_pist * eaz, qbx - d_pist * ebx,
                    qbz - d_pist * ebz, ja, jb, qvx - d_pist * evx, qvz - d_pist * evz, w, grav)
    return (b[0] + c[0], b[1] + c[1], b[2] + c[2], b[3] + c[3], b[4] + c[4], b[5] + c[5], b[6] + c[6],
            jya, jyb, yvp)


@compiled
def leg_accelerations(mp: np.ndarray, y: np.ndarray, v: np.ndarray, force: np.ndarray, acc: np.ndarray,
                      pts: np.ndarray) -> None:
    """Stroke accelerations ``acc`` = (y_l'', y_u'') of the leg under the actuator forces ``force`` (module doc).

    ``y``, ``v``, ``force``: strokes [m], stroke rates [m/s] and forces along the strokes [N]
    in the order of :data:`LEG_ROLES`; ``pts`` an (N_POINTS, 2) scratch array (left holding
    the leg's points at this state).
    """
    g = mp[:G_SIZE]
    grav = mp[M_GRAV]
    alpha, beta = angles_from_strokes(g, y[0], y[1])
    leg_points(g, alpha, beta, pts)
    hx, hz = pts[P_H, 0], pts[P_H, 1]
    kx, kz = pts[P_K, 0], pts[P_K, 1]
    # stroke Jacobian first (q' from the stroke rates): lower D = l_r - l_c, upper D = u_r - u_c
    lcx, lcz = pts[P_LC, 0], pts[P_LC, 1]
    lrx, lrz = pts[P_LR, 0], pts[P_LR, 1]
    ucx, ucz = pts[P_UC, 0], pts[P_UC, 1]
    urx, urz = pts[P_UR, 0], pts[P_UR, 1]
    # partials: on M  dP/dbeta = R(P - h); on L dP/dalpha = -R(P - k), dP/dbeta = R(k - h); R(x, z) = (-z, x)
    lc_bx, lc_bz = -(lcz - hz), lcx - hx
    lr_ax, lr_az = (lrz - kz), -(lrx - kx)
    kb_x, kb_z = -(kz - hz), kx - hx
    ur_bx, ur_bz = -(urz - hz), urx - hx
    dlx, dlz = lrx - lcx, lrz - lcz
    ll = math.sqrt(dlx * dlx + dlz * dlz)
    jla = (dlx * lr_ax + dlz * lr_az) / ll
    jlb = (dlx * (kb_x - lc_bx) + dlz * (kb_z - lc_bz)) / ll
    dux, duz = urx - ucx, urz - ucz
    lu = math.sqrt(dux * dux + duz * duz)
    jub = (dux * ur_bx + duz * ur_bz) / lu
    bd = v[1] / jub
    ad = (v[0] - jlb * bd) / jla
    bd2 = bd * bd
    ad2 = ad * ad
    # upper member (on M)
    cux, cuz = pts[P_CU, 0], pts[P_CU, 1]
    r = _point_body(mp[M_MU], mp[M_IU], 0.0, 0.0, -(cuz - hz), cux - hx, 0.0, 1.0,
                    -(cux - hx) * bd2, -(cuz - hz) * bd2, 0.0, grav)
    m00, m01, m11, h0, h1, q0, q1 = r
    # lower member (on L); its angle turns by -alpha
    clx, clz = pts[P_CL, 0], pts[P_CL, 1]
    kvx, kvz = -(kx - hx) * bd2, -(kz - hz) * bd2       # knee's velocity product
    r = _point_body(mp[M_ML], mp[M_IL], clz - kz, -(clx - kx), kb_x, kb_z, -1.0, 0.0,
                    kvx - (clx - kx) * ad2, kvz - (clz - kz) * ad2, 0.0, grav)
    m00 += r[0]; m01 += r[1]; m11 += r[2]; h0 += r[3]; h1 += r[4]; q0 += r[5]; q1 += r[6]
    # lower cylinder: cap pin l_c on M, rod pin l_r on L
    c = _cylinder(lcx, lcz, 0.0, 0.0, lc_bx, lc_bz, -(lcx - hx) * bd2, -(lcz - hz) * bd2,
                  lrx, lrz, lr_ax, lr_az, kb_x, kb_z, kvx - (lrx - kx) * ad2, kvz - (lrz - kz) * ad2, ad, bd,
                  mp[M_MCL], mp[M_ICL], g[G_LCCC], mp[M_MPL], mp[M_IPL], g[G_LRCP], grav)
    m00 += c[0]; m01 += c[1]; m11 += c[2]; h0 += c[3]; h1 += c[4]; q0 += c[5]; q1 += c[6]
    yvp_l = c[9]
    # upper cylinder: cap pin u_c fixed, rod pin u_r on M
    c = _cylinder(ucx, ucz, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
                  urx, urz, 0.0, 0.0, ur_bx, ur_bz, -(urx - hx) * bd2, -(urz - hz) * bd2, ad, bd,
                  mp[M_MCU], mp[M_ICU], mp[M_DCU], mp[M_MPU], mp[M_IPU], mp[M_DPU], grav)
    m00 += c[0]; m01 += c[1]; m11 += c[2]; h0 += c[3]; h1 += c[4]; q0 += c[5]; q1 += c[6]
    yvp_u = c[9]
    # actuator forces through J_y^T
    q0 += jla * force[0]
    q1 += jlb * force[0] + jub * force[1]
    if mp[M_FLOOR] > 0.0:
        fx, fz = pts[P_F, 0], pts[P_F, 1]
        fa_z = -(fx - kx)                     # d f_z / d alpha  (f on L)
        fb_z = kb_z                           # d f_z / d beta
        pen = mp[M_FZ] - fz
        if pen > 0.0:
            fn = mp[M_FK] * pen - mp[M_FC] * (fa_z * ad + fb_z * bd)
            if fn > 0.0:
                q0 += fa_z * fn
                q1 += fb_z * fn
    r0 = q0 - h0
    r1 = q1 - h1
    det = m00 * m11 - m01 * m01
    add = (m11 * r0 - m01 * r1) / det
    bdd = (m00 * r1 - m01 * r0) / det
    acc[0] = jla * add + jlb * bdd + yvp_l
    acc[1] = jub * bdd + yvp_u


@compiled
def leg_outputs(mp: np.ndarray, y: np.ndarray, pts: np.ndarray, out: np.ndarray) -> None:
    """``out`` = (x_f, z_f, alpha, beta) at the strokes ``y`` (channels :data:`LEG_CHANNELS`)."""
    g = mp[:G_SIZE]
    alpha, beta = angles_from_strokes(g, y[0], y[1])
    leg_points(g, alpha, beta, pts)
    out[0] = pts[P_F, 0]
    out[1] = pts[P_F, 1]
    out[2] = alpha
    out[3] = beta
