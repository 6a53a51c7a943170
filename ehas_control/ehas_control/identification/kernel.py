"""Numba kernel of the identification model (thesis ch. 2 plant, cost (3.12d)).

The packed model vector, the pump/valve draw (2.5a-c), the right-hand side (2.1b),
(2.2a,b), (2.3a-d), (2.4a-f), the fixed-step RK4/Euler open-loop simulation and the
batched Is (3.12d). The column constants are module globals that numba reads as
compile-time constants: they stay in this module with the ``cache=True`` kernels.
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np
from numba import prange

from ehas_plant.physics.jit import compiled

from ehas_plant.physics.hydraulics import bell_leakage, orifice, orifice_and_slope, stribeck_friction
from ehas_plant.rig.params import HydraulicModel


# columns of the packed model vector (numba reads module globals as compile-time constants)
(_AC, _AR, _M, _K, _F0, _STROKE, _V0C, _V0R, _BETA, _FC, _FS, _VS, _SIG, _STRIB, _CVA, _CVB, _CLA, _CLB,
 _BELL, _QL0, _QL1, _AL, _VMAX, _QP0, _PCI, _QC, _DPT, _PP0, _QMAX, _CLC) = range(30)
_NCOL = 30

#: HydraulicModel field path -> column of the packed vector (the decision parameters' columns).
_PATH_COLUMN = {
    'cylinder.mass': _M, 'cylinder.spring_rate': _K, 'cylinder.spring_preload': _F0, 'cylinder.stroke': _STROKE,
    'cylinder.dead_volume_cap': _V0C, 'cylinder.dead_volume_rod': _V0R, 'bulk_modulus': _BETA,
    'friction.coulomb': _FC, 'friction.static': _FS, 'friction.stribeck_velocity': _VS, 'friction.viscous': _SIG,
    'valve.valve_coefficient_a': _CVA, 'valve.valve_coefficient_b': _CVB, 'valve.leakage_coefficient_a': _CLA,
    'valve.leakage_coefficient_b': _CLB, 'valve.bell_leak_amplitude': _QL0, 'valve.bell_leak_floor': _QL1,
    'valve.bell_leak_width': _AL, 'valve.max_voltage': _VMAX, 'pump.nominal_flow': _QP0,
    'pump.cutin_pressure': _PCI, 'pump.characteristic_flow': _QC,
    'cylinder.piston_leakage_coefficient': _CLC,
}
# columns that must be > 0 for a physical candidate (else cost = inf)
_POSITIVE = np.array([_AC, _AR, _M, _STROKE, _V0C, _V0R, _BETA, _VS, _CVA, _CVB, _VMAX, _QP0, _PCI, _QC, _DPT])
_NONNEGATIVE = np.array([_K, _FC, _FS, _SIG, _CLA, _CLB, _QL0, _QL1, _AL, _CLC])



def _pack_model(model: HydraulicModel, transition_pressure: float) -> np.ndarray:
    """Packed model vector of one HydraulicModel (derived columns filled by :func:`_finish`)."""
    c = model.cylinder
    x = np.zeros(_NCOL)
    x[_AC], x[_AR] = c.cap_area, c.rod_area
    for path, col in _PATH_COLUMN.items():
        obj: Any = model
        for part in path.split('.'):
            obj = getattr(obj, part)
        x[col] = float(obj)
    x[_STRIB] = 1.0 if model.friction_model == 'stribeck' else 0.0
    x[_BELL] = 1.0 if model.leakage_model == 'bell' else 0.0
    x[_DPT] = transition_pressure
    return x


def _finish(P: np.ndarray) -> np.ndarray:
    """Fill the derived columns in place: breakaway (F_c for Coulomb), P_p0 and the starved flow of (2.5a)."""
    coul = P[:, _STRIB] == 0.0
    P[coul, _FS] = P[coul, _FC]
    with np.errstate(all='ignore'):
        P[:, _PP0] = P[:, _PCI] * (2.0 - 1.0 / np.tanh(P[:, _QP0] / P[:, _QC]))
        P[:, _QMAX] = P[:, _QP0] - P[:, _QC] * math.atanh(0.5)
    return P


@compiled(error_model='numpy')
def _draw(w: float, pp: float, pc: float, pr: float, p: np.ndarray, qla: float,
          qlb: float) -> tuple[float, float, float, float, float, float]:
    """Valve draw from the pump Q_p (2.5b,c), dQ_p/dP_p, r(P_p - P_c), r(P_p - P_r) and the roots' slopes.

    ``qla, qlb``: the bell leakage (independent of P_p); unused by the orifice law.
    """
    dpt = p[_DPT]
    if p[_BELL] > 0.0:
        if w >= 0.0:
            ra, dra = orifice_and_slope(pp - pc, dpt)
            return p[_CVA] * w * ra + qlb, p[_CVA] * w * dra, ra, 0.0, dra, 0.0
        rb, drb = orifice_and_slope(pp - pr, dpt)
        return -p[_CVB] * w * rb + qla, -p[_CVB] * w * drb, 0.0, rb, 0.0, drb
    ra, dra = orifice_and_slope(pp - pc, dpt)
    rb, drb = orifice_and_slope(pp - pr, dpt)
    if w >= 0.0:
        return p[_CVA] * w * ra + p[_CLB] * rb, p[_CVA] * w * dra + p[_CLB] * drb, ra, rb, dra, drb
    return -p[_CVB] * w * rb + p[_CLA] * ra, -p[_CVB] * w * drb + p[_CLA] * dra, ra, rb, dra, drb


@compiled(error_model='numpy')
def _pump(w: float, pc: float, pr: float, p: np.ndarray, q_guess: float, qla: float,
          qlb: float) -> tuple[float, float, float, float]:
    """Pump pressure and flow on the VD curve (2.5a) meeting the valve draw (2.5b,c).

    Newton in the flow Q: h(Q) = draw(f1(Q)) - Q, h' <= -1 (as the rig's solver),
    warm-started. A Newton step below 1e-4 Q_p0 is accepted and its pressure and
    roots are advanced to the new iterate to first order (their error, and the
    residual, are O(step^2 / Q_c), i.e. below ~1e-10 m^3/s): one curve evaluation
    per call when warm. Returns (P_p, Q, r(P_p - P_c), r(P_p - P_r)). If the valve
    draws nothing at the cut-off pressure the pump destrokes (Q = 0) and P_p rises
    until the draw vanishes; if it draws more than the curve's zero-pressure flow
    the pump is starved (P_p = 0).
    """
    qp0, qc, pci, qmax = p[_QP0], p[_QC], p[_PCI], p[_QMAX]
    lo, hi = 0.0, qmax
    q = q_guess if 0.0 < q_guess < qmax else 0.5 * qmax
    tol = 1e-4 * qp0
    low_checked = False
    high_checked = False
    pp, ra, rb = 0.0, 0.0, 0.0
    for _ in range(100):
        e = math.exp(2.0 * (q - qp0) / qc)
        pp = pci * (2.0 + (e + 1.0) / (e - 1.0))
        draw, ddraw, ra, rb, dra, drb = _draw(w, pp, pc, pr, p, qla, qlb)
        hq = draw - q
        if hq > 0.0:
            lo = q
        else:
            hi = q
        slope = 4.0 * e / ((e - 1.0) * (e - 1.0)) * pci / qc       # -dP_p/dQ = P_ci / (Q_c sinh^2 z)
        qn = q + hq / (ddraw * slope + 1.0)
        if abs(qn - q) <= tol and lo <= qn <= hi:
            dpp = -slope * (qn - q)
            return pp + dpp, qn, ra + dra * dpp, rb + drb * dpp
        if not (lo < qn < hi):
            if qn <= 0.0 and not low_checked:
                low_checked = True
                if _draw(w, p[_PP0], pc, pr, p, qla, qlb)[0] <= 0.0:
                    a = p[_PP0]
                    b = max(max(pc, pr), a) + 1.0
                    for _i in range(80):
                        mid = 0.5 * (a + b)
                        if _draw(w, mid, pc, pr, p, qla, qlb)[0] > 0.0:
                            b = mid
                        else:
                            a = mid
                    pp = 0.5 * (a + b)
                    res = _draw(w, pp, pc, pr, p, qla, qlb)
                    return pp, 0.0, res[2], res[3]
            if qn >= qmax and not high_checked:
                high_checked = True
                res = _draw(w, 0.0, pc, pr, p, qla, qlb)
                if res[0] >= qmax:
                    return 0.0, qmax, res[2], res[3]
            qn = 0.5 * (lo + hi)
            if hi - lo <= 1e-7 * qp0:
                return pp, q, ra, rb
        q = qn
    return pp, q, ra, rb


@compiled(error_model='numpy')
def _rhs(y: float, v: float, pc: float, pr: float, w: float, p: np.ndarray, q_guess: float,
         out: np.ndarray) -> tuple[float, float]:
    """Write (y', v', P_c', P_r') into ``out``; return (P_p, Q_p)."""
    dpt = p[_DPT]
    bell = p[_BELL] > 0.0
    qla, qlb = 0.0, 0.0
    if bell:
        qla, qlb = bell_leakage(pc, pr, p[_QL0], p[_QL1], p[_AL])
    pp, q, ra, rb = _pump(w, pc, pr, p, q_guess, qla, qlb)
    if w >= 0.0:                                   # extension: P->A, B->T metered; leak A->T, P->B
        rpr = orifice(pr, dpt)
        if not bell:
            qla = p[_CLA] * orifice(pc, dpt)
            qlb = p[_CLB] * rb
        qa = p[_CVA] * w * ra - qla                 # (2.4c)
        qb = p[_CVB] * w * rpr - qlb                # (2.4e)
    else:                                          # retraction: A->T, P->B metered; leak P->A, B->T
        rpc = orifice(pc, dpt)
        if not bell:
            qla = p[_CLA] * ra
            qlb = p[_CLB] * orifice(pr, dpt)
        qa = p[_CVA] * w * rpc + qla                # (2.4d), physical sign (A1)
        qb = p[_CVB] * w * rb + qlb                 # (2.4f)
    ac, ar = p[_AC], p[_AR]
    fnet = pc * ac - pr * ar - (p[_K] * y + p[_F0])
    if v == 0.0:                                   # stuck: friction balances up to breakaway
        fb = p[_FS]
        ff = fnet if -fb <= fnet <= fb else (fb if fnet > 0.0 else -fb)
    elif p[_STRIB] > 0.0:
        ff = stribeck_friction(v, p[_FC], p[_FS], p[_VS], p[_SIG])     # (2.2a)
    else:
        ff = (p[_FC] if v > 0.0 else -p[_FC]) + p[_SIG] * v             # (2.2b)
    acc = (fnet - ff) / p[_M]
    if v == 0.0 and ((y <= 0.0 and acc < 0.0) or (y >= p[_STROKE] and acc > 0.0)):
        acc = 0.0                                  # resting on an end stop
    vc = p[_V0C] + ac * y
    vr = p[_V0R] - ar * y
    if vc < 0.02 * p[_V0C]:
        vc = 0.02 * p[_V0C]
    if vr < 0.02 * p[_V0R]:
        vr = 0.02 * p[_V0R]
    qlc = p[_CLC] * (pc - pr)                      # piston (cross-port) leak, laminar, cap -> rod (4.7j,k)
    dpc = p[_BETA] * (qa - ac * v - qlc) / vc      # (2.4a) less the piston leak
    dpr = p[_BETA] * (ar * v - qb + qlc) / vr      # (2.4b) plus the piston leak
    if pc <= 0.0 and dpc < 0.0:
        dpc = 0.0
    if pr <= 0.0 and dpr < 0.0:
        dpr = 0.0
    out[0] = v
    out[1] = acc
    out[2] = dpc
    out[3] = dpr
    return pp, q


@compiled(error_model='numpy')
def _simulate(p: np.ndarray, volts: np.ndarray, ymeas: np.ndarray, dt: float, nsub: int, euler: bool,
              traj: np.ndarray) -> float:
    """Run one candidate over the recording; return Is (3.12d) or inf. ``nsub`` steps per tick, classical
    RK4 (or explicit Euler, the thesis' ODE1, if ``euler``). Writes (y, v, P_c, P_r, P_p, Q_p) per tick
    into ``traj`` when it has one row per tick (pass a (0, 6) array otherwise)."""
    n = volts.shape[0]
    write = traj.shape[0] == n
    ac, ar = p[_AC], p[_AR]
    y = 0.0
    v = 0.0
    pc = p[_PP0] * ar / (ac + ar)
    pr = p[_PP0] * ac / (ac + ar)
    k1 = np.empty(4)
    k2 = np.empty(4)
    k3 = np.empty(4)
    k4 = np.empty(4)
    q = 0.0
    pp = p[_PP0]
    h = dt / nsub
    vmax = p[_VMAX]
    fb = p[_FS]
    stroke = p[_STROKE]
    cost = 0.0
    for i in range(n):
        if write:
            pp, q = _rhs(y, v, pc, pr, min(max(volts[i], -vmax), vmax), p, q, k1)
            traj[i, 0] = y
            traj[i, 1] = v
            traj[i, 2] = pc
            traj[i, 3] = pr
            traj[i, 4] = pp
            traj[i, 5] = q
        cost += abs(y - ymeas[i])
        w = volts[i]
        if w > vmax:
            w = vmax
        elif w < -vmax:
            w = -vmax
        for _s in range(nsub):
            _pp, q = _rhs(y, v, pc, pr, w, p, q, k1)
            if euler:
                yn = y + h * k1[0]
                vn = v + h * k1[1]
                pcn = pc + h * k1[2]
                prn = pr + h * k1[3]
            else:
                _rhs(y + 0.5 * h * k1[0], v + 0.5 * h * k1[1], pc + 0.5 * h * k1[2], pr + 0.5 * h * k1[3], w, p,
                     q, k2)
                _rhs(y + 0.5 * h * k2[0], v + 0.5 * h * k2[1], pc + 0.5 * h * k2[2], pr + 0.5 * h * k2[3], w, p,
                     q, k3)
                _rhs(y + h * k3[0], v + h * k3[1], pc + h * k3[2], pr + h * k3[3], w, p, q, k4)
                h6 = h / 6.0
                yn = y + h6 * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0])
                vn = v + h6 * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1])
                pcn = pc + h6 * (k1[2] + 2.0 * k2[2] + 2.0 * k3[2] + k4[2])
                prn = pr + h6 * (k1[3] + 2.0 * k2[3] + 2.0 * k3[3] + k4[3])
            if pcn < 0.0:
                pcn = 0.0
            if prn < 0.0:
                prn = 0.0
            if (v > 0.0 and vn < 0.0) or (v < 0.0 and vn > 0.0):
                fn = pcn * ac - prn * ar - (p[_K] * yn + p[_F0])
                if -fb <= fn <= fb:
                    vn = 0.0                       # stick at the reversal
            if yn < 0.0:
                yn = 0.0
                if vn < 0.0:
                    vn = 0.0
            elif yn > stroke:
                yn = stroke
                if vn > 0.0:
                    vn = 0.0
            y, v, pc, pr = yn, vn, pcn, prn
        if not (math.isfinite(y) and math.isfinite(v) and math.isfinite(pc) and math.isfinite(pr)
                and math.isfinite(q)):
            return np.inf
    return cost * dt


@compiled(parallel=True, error_model='numpy')
def _batch_cost(P: np.ndarray, volts: np.ndarray, ymeas: np.ndarray, dt: float, nsub: int,
                euler: bool) -> np.ndarray:
    """Is of every row of ``P`` (numba-parallel over the candidates)."""
    m = P.shape[0]
    out = np.empty(m)
    for j in prange(m):
        out[j] = _simulate(P[j], volts, ymeas, dt, nsub, euler, np.empty((0, 6)))
    return out
