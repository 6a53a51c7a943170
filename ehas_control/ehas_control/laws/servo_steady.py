"""Steady law of the leaky zero-lap servo valve and its cylinder (manipulators spec 3.2).

Incompressible, quasi-static (m_eff y'' = 0), opening u = -V in the extension-positive
sense (spec 0.2), four metering edges with the signed root sq(x) = sgn(x) sqrt(|x|)::

    g_PA = c_vA max(u,0) + c_lA      g_AT = c_vA max(-u,0) + c_lA
    g_PB = c_vB max(-u,0) + c_lB     g_BT = c_vB max(u,0) + c_lB
    q_A = g_PA sq(P_p - P_c) - g_AT sq(P_c)          (net into the cap chamber)
    q_B = g_BT sq(P_r) - g_PB sq(P_p - P_r)          (net out of the rod chamber)
    q_A - A_c y' - c_lc (P_c - P_r) = 0,   q_B - A_r y' - c_lc (P_c - P_r) = 0
    P_c A_c - P_r A_r = F                            (F: every rod force, compressive positive)

:func:`steady_opening` inverts it: the opening u that holds a velocity y' against F.
P_r is eliminated through the force balance, u through the cap balance (q_A is
piecewise linear and increasing in u), and the rod balance, increasing in P_c, is
solved by bisection in P_c (spec 3.2 "solution procedure"). :func:`steady_gain` is
g = dy'/du of the same law at a solved point, by implicit differentiation
(manipulators spec 3.6 "clean equivalent").

Guard [A] (``ControllerSettings.pressure_margin``): P_c and P_r are kept at least
``margin`` inside [0, P_p]; where the velocity needs a chamber at tank or supply
pressure (beyond the valve's steady capability) the bracket end is returned with
``converged = False``. SI units: m, s, Pa, N, V, m^3/s.
"""
from __future__ import annotations

import math

from ehas_plant.physics.jit import scalar_law

from ehas_plant.physics.hydraulics import signed_sqrt

__all__ = ['port_flows', 'steady_opening', 'steady_gain']



@scalar_law
def port_flows(u, pc, pr, pp, cva, cvb, cla, clb):
    """(q_A, q_B) [m^3/s] of the four-edge law (spec 3.2, thesis 2.7a-d, 4.6a,b) at opening u [V]."""
    up = u if u > 0.0 else 0.0
    un = -u if u < 0.0 else 0.0
    qa = (cva * up + cla) * signed_sqrt(pp - pc) - (cva * un + cla) * signed_sqrt(pc)
    qb = (cvb * up + clb) * signed_sqrt(pr) - (cvb * un + clb) * signed_sqrt(pp - pr)
    return qa, qb


@scalar_law
def _cap_opening(yd1, pc, pr, pp, ac, cva, cla, clc):
    """u [V] that meets the cap balance q_A = A_c y' + c_lc (P_c - P_r) (spec 3.2), 0 < P_c < P_p."""
    need = ac * yd1 + clc * (pc - pr)
    q0 = cla * (math.sqrt(pp - pc) - math.sqrt(pc))       # q_A at u = 0: the two leaking edges
    if need >= q0:
        return (need - q0) / (cva * math.sqrt(pp - pc))   # P->A metering, dq_A/du = c_vA sqrt(P_p - P_c)
    return (need - q0) / (cva * math.sqrt(pc))            # A->T metering, dq_A/du = c_vA sqrt(P_c)


@scalar_law
def _rod_residual(pc, yd1, force, pp, ac, ar, cva, cvb, cla, clb, clc):
    """Rod balance q_B - A_r y' - c_lc (P_c - P_r) at P_c, with P_r and u from the force and cap balances."""
    pr = (pc * ac - force) / ar
    u = _cap_opening(yd1, pc, pr, pp, ac, cva, cla, clc)
    qb = port_flows(u, pc, pr, pp, cva, cvb, cla, clb)[1]
    return qb - ar * yd1 - clc * (pc - pr), u, pr


@scalar_law
def steady_opening(yd1, force, pp, ac, ar, cva, cvb, cla, clb, clc, margin):
    """Opening u [V] holding velocity y' [m/s] against the rod force F [N] (spec 3.2 inverted).

    Returns
    -------
    tuple
        (u [V], P_c [Pa], P_r [Pa], converged). ``converged`` is False when no root lies
        in the guarded pressure range (the returned point is then the bracket end) or
        the range is empty (u = nan).
    """
    lo = max(margin, (force + margin * ar) / ac)
    hi = min(pp - margin, ((pp - margin) * ar + force) / ac)
    if not lo < hi:
        return math.nan, math.nan, math.nan, False
    r_lo, u_lo, pr_lo = _rod_residual(lo, yd1, force, pp, ac, ar, cva, cvb, cla, clb, clc)
    if r_lo >= 0.0:
        return u_lo, lo, pr_lo, r_lo == 0.0
    r_hi, u_hi, pr_hi = _rod_residual(hi, yd1, force, pp, ac, ar, cva, cvb, cla, clb, clc)
    if r_hi <= 0.0:
        return u_hi, hi, pr_hi, r_hi == 0.0
    # bisection to floating-point exhaustion (the residual increases with P_c)
    u, pr = u_lo, pr_lo
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if mid <= lo or mid >= hi:
            break
        r, u, pr = _rod_residual(mid, yd1, force, pp, ac, ar, cva, cvb, cla, clb, clc)
        if r == 0.0:
            return u, mid, pr, True
        if r < 0.0:
            lo = mid
        else:
            hi = mid
    pc = 0.5 * (lo + hi)
    r, u, pr = _rod_residual(pc, yd1, force, pp, ac, ar, cva, cvb, cla, clb, clc)
    return u, pc, pr, True


@scalar_law
def steady_gain(u, pc, pr, pp, ac, ar, cva, cvb, cla, clb, clc, force_slope):
    """g = dy'/du [m/(s V)] of the steady law (spec 3.2) at a solved point (u, P_c, P_r).

    Implicit differentiation of the cap and rod balances in (P_c, y') with
    P_r = (A_c P_c - F(y'))/A_r and dF/dy' = ``force_slope`` (the viscous
    coefficient; the Coulomb sign held on its branch). Leak-free with c_lc = 0 it
    reduces to F_x/(0.5 alpha_v |u| + sum A^2 sqrt(dP)/c_v) of thesis (4.10f,g). nan where the
    linearisation is singular (leak-free at rest).
    """
    spc, sqc = math.sqrt(pp - pc), math.sqrt(pc)
    srr, spr = math.sqrt(pr), math.sqrt(pp - pr)
    if u >= 0.0:
        qa_u, qb_u = cva * spc, cvb * srr
        qa_pc = -(cva * u + cla) / (2.0 * spc) - cla / (2.0 * sqc)
        qb_pr = (cvb * u + clb) / (2.0 * srr) + clb / (2.0 * spr)
    else:
        qa_u, qb_u = cva * sqc, cvb * spr
        qa_pc = -cla / (2.0 * spc) - (cva * -u + cla) / (2.0 * sqc)
        qb_pr = clb / (2.0 * srr) + (cvb * -u + clb) / (2.0 * spr)
    k = ac / ar
    r1_pc = qa_pc - clc * (1.0 - k)
    r1_v = -ac - clc * force_slope / ar
    r2_pc = qb_pr * k - clc * (1.0 - k)
    r2_v = -qb_pr * force_slope / ar - ar - clc * force_slope / ar
    det = r1_pc * r2_v - r1_v * r2_pc
    if det == 0.0:                       # leak-free at u = 0: the chamber pressures are undetermined
        return math.nan
    return -(r1_pc * qb_u - r2_pc * qa_u) / det
