"""Scalar kernels of the serial leg's kinematics (spec 0.1, 2.1, 2.2; thesis 4.1, 4.8): scalar laws
(:mod:`ehas_plant.physics.jit`), interpreted from Python, inlined in compiled callers.

Every function takes the packed float64 geometry array ``g`` built by
:meth:`ehas_kinematics.leg.LegGeometry.pack` (layout: the ``G_*`` constants below,
SI units: m, rad) and plain floats, so another engineer's compiled plant kernel can
call them. No allocation except in the caller's ``out`` array.

Frame (spec 0.1): origin at the anchor a, z up, +x towards the knee. The hip h is at
(x_h, z_h). beta is the angle of h->k from the downward vertical towards +x, alpha the
angle of k->f from the downward vertical towards -x::

    k = h + hk (sin beta, -cos beta),   f = k + kf (-sin alpha, -cos alpha)

Cylinder triangles (spec 2.1 steps 7-10). The lower cap pin l_c is fixed on the upper
member at the angle delta from k->h towards k->f; the lower rod pin l_r is on k-f at
kl_r from k. The upper cap pin u_c is fixed at hu_c from h, at the angle phi from h->a
towards +x; the upper rod pin u_r is on h-k at hu_r from h::

    psi_l = pi - (alpha + beta) - delta          (angle l_c-k-l_r, spec 2.1 step 7)
    psi_u = pi - beta - phi - tilt               (angle u_c-h-u_r, spec 2.1 step 9)

``tilt`` is the angle of h->a from the upward vertical towards +x (0 for the thesis'
h directly below a, spec 7 G1); it generalises step 9 to a hip off the vertical.
Stroke y = pin-to-pin length - closed length (spec 0.1).

Outside the triangle inequality (a stroke far beyond its range) the acos arguments
of the forward kinematics are clipped to [-1, 1]: the result is the nearest
degenerate (straight) triangle, never NaN.
"""
from __future__ import annotations

import math

from ehas_plant.physics.jit import scalar_law

__all__ = ['G_HK', 'G_KF', 'G_KLC', 'G_KLR', 'G_HUC', 'G_HUR', 'G_XH', 'G_ZH',
           'G_LL_CLOSED', 'G_LU_CLOSED', 'G_DELTA', 'G_PHI', 'G_TILT', 'G_KCL', 'G_HCU',
           'G_LCCC', 'G_LRCP', 'G_STROKE', 'G_KNEE_BRANCH', 'G_SIZE',
           'P_H', 'P_K', 'P_F', 'P_LC', 'P_LR', 'P_UC', 'P_UR', 'P_CU', 'P_CL', 'P_CC', 'P_CP',
           'N_POINTS',
           'angles_from_strokes', 'strokes_from_angles', 'stroke_jacobian', 'foot', 'leg_points']

# ---- packed geometry array g (float64, length G_SIZE), SI units ----
G_HK = 0            # hk: hip pin -> knee pin [m]
G_KF = 1            # kf: knee pin -> foot tip [m]
G_KLC = 2           # kl_c: knee pin -> lower cap pin [m]
G_KLR = 3           # kl_r: knee pin -> lower rod pin (on k-f) [m]
G_HUC = 4           # hu_c: hip pin -> upper cap pin [m]
G_HUR = 5           # hu_r: hip pin -> upper rod pin (on h-k) [m]
G_XH = 6            # x_h: hip pin x in the leg frame [m]
G_ZH = 7            # z_h: hip pin z in the leg frame [m]
G_LL_CLOSED = 8     # L_l,closed: lower pin-to-pin length at y_l = 0 [m]
G_LU_CLOSED = 9     # L_u,closed: upper pin-to-pin length at y_u = 0 [m]
G_DELTA = 10        # delta = angle(k->h, k->l_c) [rad] (spec 1.1)
G_PHI = 11          # phi = angle(h->a, h->u_c) [rad] (spec 1.1)
G_TILT = 12         # tilt of h->a from the upward vertical towards +x [rad] (0 if x_h = 0)
G_KCL = 13          # kc_l: knee -> COM of the lower member, on k-f [m]
G_HCU = 14          # hc_u: hip -> COM of the upper member, on h-k [m]
G_LCCC = 15         # l_c c_c: lower cap pin -> COM of the lower cylinder body [m]
G_LRCP = 16         # l_r c_p: lower rod pin -> COM of the lower piston + rod [m]
G_STROKE = 17       # usable stroke of both cylinders [m]
G_KNEE_BRANCH = 18  # +1.0 knee towards +x (thesis), -1.0 the mirror IK solution
G_SIZE = 19

# ---- rows of the leg_points output array (N_POINTS, 2): (x, z) [m] ----
P_H = 0    # hip pin h
P_K = 1    # knee pin k
P_F = 2    # foot tip f
P_LC = 3   # lower cylinder cap pin l_c
P_LR = 4   # lower cylinder rod pin l_r
P_UC = 5   # upper cylinder cap pin u_c
P_UR = 6   # upper cylinder rod pin u_r
P_CU = 7   # COM of the upper member c_u (hc_u from h on h-k)
P_CL = 8   # COM of the lower member c_l (kc_l from k on k-f)
P_CC = 9   # COM of the lower cylinder body c_c (l_c c_c from l_c along l_c->l_r)
P_CP = 10  # COM of the lower piston + rod c_p (l_r c_p from l_r along l_r->l_c)
N_POINTS = 11



@scalar_law
def _clip_unit(c):
    """Clip an acos argument to [-1, 1] (see the module doc)."""
    if c > 1.0:
        return 1.0
    if c < -1.0:
        return -1.0
    return c


@scalar_law
def angles_from_strokes(g, y_l, y_u):
    """Forward kinematics strokes -> (alpha, beta) [rad] (spec 2.2, thesis 4.8a-d).

    L = y + L_closed; psi_u = acos((hu_c^2 + hu_r^2 - L_u^2)/(2 hu_c hu_r)),
    beta = pi - phi - tilt - psi_u; psi_l = acos((kl_c^2 + kl_r^2 - L_l^2)/(2 kl_c kl_r)),
    alpha = pi - beta - delta - psi_l. Unique: each cylinder triangle keeps its
    mounting side (psi in [0, pi]).
    """
    a_l = g[G_KLC]
    b_l = g[G_KLR]
    a_u = g[G_HUC]
    b_u = g[G_HUR]
    big_l = y_l + g[G_LL_CLOSED]
    big_u = y_u + g[G_LU_CLOSED]
    psi_u = math.acos(_clip_unit((a_u * a_u + b_u * b_u - big_u * big_u) / (2.0 * a_u * b_u)))
    beta = math.pi - g[G_PHI] - g[G_TILT] - psi_u
    psi_l = math.acos(_clip_unit((a_l * a_l + b_l * b_l - big_l * big_l) / (2.0 * a_l * b_l)))
    alpha = math.pi - beta - g[G_DELTA] - psi_l
    return alpha, beta


@scalar_law
def strokes_from_angles(g, alpha, beta):
    """Joint angles -> strokes (y_l, y_u) [m] (spec 2.1 steps 7-11, thesis 4.1f-j)."""
    a_l = g[G_KLC]
    b_l = g[G_KLR]
    a_u = g[G_HUC]
    b_u = g[G_HUR]
    psi_l = math.pi - (alpha + beta) - g[G_DELTA]
    psi_u = math.pi - beta - g[G_PHI] - g[G_TILT]
    big_l = math.sqrt(a_l * a_l + b_l * b_l - 2.0 * a_l * b_l * math.cos(psi_l))
    big_u = math.sqrt(a_u * a_u + b_u * b_u - 2.0 * a_u * b_u * math.cos(psi_u))
    return big_l - g[G_LL_CLOSED], big_u - g[G_LU_CLOSED]


@scalar_law
def stroke_jacobian(g, alpha, beta):
    """Exact d(y_l, y_u)/d(alpha, beta): (dyl_dalpha, dyl_dbeta, dyu_dalpha, dyu_dbeta) [m/rad].

    From L^2 = a^2 + b^2 - 2ab cos psi: dL/dpsi = a b sin psi / L (spec 2.1 velocities),
    with dpsi_l/dalpha = dpsi_l/dbeta = -1 and dpsi_u/dbeta = -1, dpsi_u/dalpha = 0.
    The cylinder forces map to joint torques through its transpose.
    """
    a_l = g[G_KLC]
    b_l = g[G_KLR]
    a_u = g[G_HUC]
    b_u = g[G_HUR]
    psi_l = math.pi - (alpha + beta) - g[G_DELTA]
    psi_u = math.pi - beta - g[G_PHI] - g[G_TILT]
    big_l = math.sqrt(a_l * a_l + b_l * b_l - 2.0 * a_l * b_l * math.cos(psi_l))
    big_u = math.sqrt(a_u * a_u + b_u * b_u - 2.0 * a_u * b_u * math.cos(psi_u))
    dl = -a_l * b_l * math.sin(psi_l) / big_l
    du = -a_u * b_u * math.sin(psi_u) / big_u
    return dl, dl, 0.0, du


@scalar_law
def foot(g, alpha, beta):
    """Foot tip (x_f, z_f) [m] (spec 2.2, thesis 4.8e,f)."""
    x_f = g[G_XH] + g[G_HK] * math.sin(beta) - g[G_KF] * math.sin(alpha)
    z_f = g[G_ZH] - g[G_HK] * math.cos(beta) - g[G_KF] * math.cos(alpha)
    return x_f, z_f


@scalar_law
def leg_points(g, alpha, beta, out):
    """Fill ``out`` (N_POINTS, 2) with the leg's points (rows P_*) at (alpha, beta) [m].

    Pins and COMs as defined in spec 0.1 and 1.1 (see the module doc and the P_*
    constants). l_c = k + kl_c (-sin(beta + delta), cos(beta + delta)) and
    u_c = h + hu_c (sin(phi + tilt), cos(phi + tilt)).
    """
    sb = math.sin(beta)
    cb = math.cos(beta)
    sa = math.sin(alpha)
    ca = math.cos(alpha)
    xh = g[G_XH]
    zh = g[G_ZH]
    xk = xh + g[G_HK] * sb
    zk = zh - g[G_HK] * cb
    out[P_H, 0] = xh
    out[P_H, 1] = zh
    out[P_K, 0] = xk
    out[P_K, 1] = zk
    out[P_F, 0] = xk - g[G_KF] * sa
    out[P_F, 1] = zk - g[G_KF] * ca
    bd = beta + g[G_DELTA]
    xlc = xk - g[G_KLC] * math.sin(bd)
    zlc = zk + g[G_KLC] * math.cos(bd)
    xlr = xk - g[G_KLR] * sa
    zlr = zk - g[G_KLR] * ca
    out[P_LC, 0] = xlc
    out[P_LC, 1] = zlc
    out[P_LR, 0] = xlr
    out[P_LR, 1] = zlr
    pt = g[G_PHI] + g[G_TILT]
    out[P_UC, 0] = xh + g[G_HUC] * math.sin(pt)
    out[P_UC, 1] = zh + g[G_HUC] * math.cos(pt)
    out[P_UR, 0] = xh + g[G_HUR] * sb
    out[P_UR, 1] = zh - g[G_HUR] * cb
    out[P_CU, 0] = xh + g[G_HCU] * sb
    out[P_CU, 1] = zh - g[G_HCU] * cb
    out[P_CL, 0] = xk - g[G_KCL] * sa
    out[P_CL, 1] = zk - g[G_KCL] * ca
    ex = xlr - xlc
    ez = zlr - zlc
    n = math.sqrt(ex * ex + ez * ez)
    ex /= n
    ez /= n
    out[P_CC, 0] = xlc + g[G_LCCC] * ex
    out[P_CC, 1] = zlc + g[G_LCCC] * ez
    out[P_CP, 0] = xlr - g[G_LRCP] * ex
    out[P_CP, 1] = zlr - g[G_LRCP] * ez
