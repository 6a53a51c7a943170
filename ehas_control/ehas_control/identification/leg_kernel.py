"""Numba kernel of the serial leg's identification model (thesis 4.5a-4.6b, spec manipulators 3.2, 3.7).

The thesis identifies the leg's friction (F_c, alpha_v of 4.5d) by replaying the recorded voltage of a
PID run into simulations of its actuator model and minimising I_s (spec 3.7). The model here is the
thesis' model of one valve-cylinder actuator, not the emulated rig's kernel:

* incompressible oil (spec 3.1 item 1): no chamber states, the chamber flows balance the piston's
  displacement and the piston leak at every instant;
* constant supply P_p (spec 3.1 item 2: fixed-displacement pump, P_p = P_RV);
* zero-lap valve with leakage on all four edges (spec 3.2 edge laws = thesis 4.6a,b), opening
  u = s_w V limited to +-V_max, spool dynamics neglected (spec 3.1 item 7);
* the actuator's force balance with the suspended load F_ld along the rod (4.5a,b with the link inertia
  and weights as a load, see :mod:`.leg_problem`) and friction F_f = F_c tanh(v / v_f) + alpha_v v
  (4.5d with the tanh regularisation of spec 3.2; v_f a named model parameter);
* inelastic end stops at 0 and the stroke [A] (position clamped), as the bench's kernel.

Per tick k (voltage V_k held over [t_k, t_k+1), the load F_k an input) the unknowns (P_c, P_r, v) solve

    r1 = q_A(P_c) - A_c v - c_lc (P_c - P_r) = 0         (cap chamber continuity, spec 3.2)
    r2 = q_B(P_r) - A_r v - c_lc (P_c - P_r) = 0         (rod chamber continuity)
    r3 = P_c A_c - P_r A_r - F_k - F_f(v) = 0            (force balance, 4.5a,b quasi-static)

    q_A = g_PA r(P_p - P_c) - g_AT r(P_c),   q_B = g_BT r(P_r) - g_PB r(P_p - P_r)        (4.6a,b)

by Newton's method on all three (analytic Jacobian, warm-started from the previous tick, residual line
search); should it not converge, by bisection on v (r3 decreases strictly in v) with a Newton solve of
r1, r2 in the pressures inside. Then y_k+1 = y_k + dt v_k: the quasi-static velocity is constant over the
tick (its inputs are), so this is the exact integral, the thesis' ODE1 step being exact here. Pressures
are not floored (no cavitation in the model [A]; the orifice root r() is signed, with the rig's laminar
core below dp_t, :func:`ehas_plant.physics.hydraulics.orifice_and_slope`).

Parameter rows are the plant's packed servo actuator rows (:func:`ehas_plant.physics.actuator.pack_servo_actuator`,
indices ``A_*``) of the model's known values; the candidate's friction (F_c, alpha_v) is passed beside them.
"""
from __future__ import annotations

import math

import numpy as np
from numba import prange

from ehas_plant.physics.jit import compiled

from ehas_plant.physics.hydraulics import orifice_and_slope
from ehas_plant.physics.actuator import (A_AC, A_AR, A_CLA, A_CLB, A_CLC, A_CVA, A_CVB, A_DPT, A_SIGN, A_STROKE,
                                         A_VF, A_VMAX)


#: Newton's step tolerances: velocity [m/s] and pressures [Pa]
V_TOL = 1e-10
P_TOL = 1e-2
NEWTON_ITERATIONS = 40
#: bisection bracket of the fallback [m/s] (far above any velocity the valve can give the leg)
V_BRACKET = 2.0


@compiled(error_model='numpy')
def _flows(u: float, pp: float, pc: float, pr: float, a: np.ndarray) -> tuple[float, float, float, float]:
    """(q_A, dq_A/dP_c, q_B, dq_B/dP_r) of the zero-lap valve (4.6a,b; spec 3.2 edge laws)."""
    dpt = a[A_DPT]
    up = u if u > 0.0 else 0.0
    un = -u if u < 0.0 else 0.0
    g_pa = a[A_CVA] * up + a[A_CLA]
    g_at = a[A_CVA] * un + a[A_CLA]
    g_pb = a[A_CVB] * un + a[A_CLB]
    g_bt = a[A_CVB] * up + a[A_CLB]
    r1, s1 = orifice_and_slope(pp - pc, dpt)
    r2, s2 = orifice_and_slope(pc, dpt)
    r3, s3 = orifice_and_slope(pr, dpt)
    r4, s4 = orifice_and_slope(pp - pr, dpt)
    return g_pa * r1 - g_at * r2, -g_pa * s1 - g_at * s2, g_bt * r3 - g_pb * r4, g_bt * s3 + g_pb * s4


@compiled(error_model='numpy')
def _residuals(u: float, load: float, fc: float, av: float, pp: float, pc: float, pr: float, v: float,
               a: np.ndarray) -> tuple[float, float, float, float, float, float]:
    """(r1, r2, r3) of the module docstring and the diagonal slopes dr1/dP_c, dr2/dP_r, dr3/dv."""
    qa, dqa, qb, dqb = _flows(u, pp, pc, pr, a)
    clc = a[A_CLC]
    qlc = clc * (pc - pr)
    vf = a[A_VF]
    th = math.tanh(v / vf)
    r1 = qa - a[A_AC] * v - qlc
    r2 = qb - a[A_AR] * v - qlc
    r3 = pc * a[A_AC] - pr * a[A_AR] - load - fc * th - av * v
    return r1, r2, r3, dqa - clc, dqb + clc, -(fc * (1.0 - th * th) / vf + av)


@compiled(error_model='numpy')
def _merit(r1: float, r2: float, r3: float, a: np.ndarray) -> float:
    """Scaled residual norm: flows in units of A_c x 1 mm/s, force in N."""
    qs = a[A_AC] * 1e-3
    return (r1 / qs) ** 2 + (r2 / qs) ** 2 + r3 * r3


@compiled(error_model='numpy')
def _pressures_at(u: float, pp: float, v: float, pc: float, pr: float,
                  a: np.ndarray) -> tuple[float, float, bool]:
    """P_c, P_r solving r1 = r2 = 0 at a given v (Newton, 2 x 2; the fallback's inner solve)."""
    clc = a[A_CLC]
    for _ in range(60):
        qa, dqa, qb, dqb = _flows(u, pp, pc, pr, a)
        qlc = clc * (pc - pr)
        r1 = qa - a[A_AC] * v - qlc
        r2 = qb - a[A_AR] * v - qlc
        j11, j12, j21, j22 = dqa - clc, clc, -clc, dqb + clc
        det = j11 * j22 - j12 * j21
        if det == 0.0 or not math.isfinite(det):
            return pc, pr, False
        dpc = -(r1 * j22 - j12 * r2) / det
        dpr = -(j11 * r2 - r1 * j21) / det
        pc += dpc
        pr += dpr
        if abs(dpc) <= P_TOL and abs(dpr) <= P_TOL:
            return pc, pr, True
    return pc, pr, False


@compiled(error_model='numpy')
def solve_tick(u: float, load: float, fc: float, av: float, pp: float, pc: float, pr: float, v: float,
               a: np.ndarray) -> tuple[float, float, float, bool]:
    """(P_c, P_r, v, converged) of the quasi-static actuator at opening u and load F (module docstring),
    from the guess (P_c, P_r, v)."""
    ac, ar, clc = a[A_AC], a[A_AR], a[A_CLC]
    r1, r2, r3, d1, d2, d3 = _residuals(u, load, fc, av, pp, pc, pr, v, a)
    m = _merit(r1, r2, r3, a)
    for _ in range(NEWTON_ITERATIONS):
        # J = [[d1, clc, -ac], [-clc, d2, -ar], [ac, -ar, d3]]; solve J dz = -r by Cramer's rule
        j11, j12, j13 = d1, clc, -ac
        j21, j22, j23 = -clc, d2, -ar
        j31, j32, j33 = ac, -ar, d3
        det = (j11 * (j22 * j33 - j23 * j32) - j12 * (j21 * j33 - j23 * j31) + j13 * (j21 * j32 - j22 * j31))
        if det == 0.0 or not math.isfinite(det):
            break
        b1, b2, b3 = -r1, -r2, -r3
        dpc = (b1 * (j22 * j33 - j23 * j32) - j12 * (b2 * j33 - j23 * b3) + j13 * (b2 * j32 - j22 * b3)) / det
        dpr = (j11 * (b2 * j33 - j23 * b3) - b1 * (j21 * j33 - j23 * j31) + j13 * (j21 * b3 - b2 * j31)) / det
        dv = (j11 * (j22 * b3 - b2 * j32) - j12 * (j21 * b3 - b2 * j31) + b1 * (j21 * j32 - j22 * j31)) / det
        if abs(dv) <= V_TOL and abs(dpc) <= P_TOL and abs(dpr) <= P_TOL:
            return pc + dpc, pr + dpr, v + dv, True          # converged: the last (tiny) Newton step
        step = 1.0
        accepted = False
        for _h in range(12):
            npc, npr, nv = pc + step * dpc, pr + step * dpr, v + step * dv
            q1, q2, q3, e1, e2, e3 = _residuals(u, load, fc, av, pp, npc, npr, nv, a)
            nm = _merit(q1, q2, q3, a)
            if nm < m or nm == 0.0:
                accepted = True
                break
            step *= 0.5
        if not accepted:
            break
        pc, pr, v = npc, npr, nv
        r1, r2, r3, d1, d2, d3 = q1, q2, q3, e1, e2, e3
        m = nm
    # fallback: bisection on v (r3 strictly decreasing), pressures by the inner Newton
    lo, hi = -V_BRACKET, V_BRACKET
    qpc, qpr = pc, pr
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        qpc, qpr, ok = _pressures_at(u, pp, mid, qpc, qpr, a)
        if not ok:
            return pc, pr, v, False
        f = qpc * ac - qpr * ar - load - fc * math.tanh(mid / a[A_VF]) - av * mid
        if f > 0.0:
            lo = mid
        else:
            hi = mid
        if hi - lo <= V_TOL:
            break
    return qpc, qpr, 0.5 * (lo + hi), True


@compiled(error_model='numpy')
def simulate_actuator(a: np.ndarray, fc: float, av: float, pp: float, coil: np.ndarray, load: np.ndarray,
                      ymeas: np.ndarray, y0: float, dt: float, traj: np.ndarray) -> float:
    """Open-loop replay of one actuator: Is = dt sum_k |y_model(t_k) - y[k]| [m s] (3.12d), or inf.

    ``coil[k]`` held over [t_k, t_k+1), ``load[k]`` the rod load over it, ``ymeas[k]`` measured at t_k,
    ``y0`` the model's start. Writes (y, v, P_c, P_r) per tick into ``traj`` when it has a row per tick.
    """
    n = coil.shape[0]
    write = traj.shape[0] == n
    ac, ar = a[A_AC], a[A_AR]
    pc = pp * ar / (ac + ar)
    pr = pp * ac / (ac + ar)
    v = 0.0
    y = y0
    stroke = a[A_STROKE]
    vmax = a[A_VMAX]
    cost = 0.0
    for k in range(n):
        cost += abs(y - ymeas[k])
        u = a[A_SIGN] * coil[k]
        if u > vmax:
            u = vmax
        elif u < -vmax:
            u = -vmax
        pc, pr, v, ok = solve_tick(u, load[k], fc, av, pp, pc, pr, v, a)
        if not (ok and math.isfinite(v) and math.isfinite(pc) and math.isfinite(pr)):
            return np.inf
        if write:
            traj[k, 0] = y
            traj[k, 1] = v
            traj[k, 2] = pc
            traj[k, 3] = pr
        y += dt * v
        if y < 0.0:
            y = 0.0
        elif y > stroke:
            y = stroke
    return cost * dt


@compiled(parallel=True, error_model='numpy')
def batch_cost(rows: np.ndarray, friction: np.ndarray, pp: np.ndarray, coil: np.ndarray, load: np.ndarray,
               ymeas: np.ndarray, y0: np.ndarray, dt: float) -> np.ndarray:
    """Per candidate j and actuator i: Is of ``simulate_actuator`` with friction[j, i] = (F_c, alpha_v).

    ``rows`` (n_act, N_AP), ``pp`` (n_act,), ``coil``, ``load``, ``ymeas`` (n_act, n_ticks) C-contiguous,
    ``y0`` (n_act,).
    Returns (n_candidates, n_act), numba-parallel over the candidate x actuator pairs.
    """
    m = friction.shape[0]
    na = rows.shape[0]
    out = np.empty((m, na))
    for jj in prange(m * na):
        j = jj // na
        i = jj % na
        out[j, i] = simulate_actuator(rows[i], friction[j, i, 0], friction[j, i, 1], pp[i], coil[i], load[i],
                                      ymeas[i], y0[i], dt, np.empty((0, 4)))
    return out
