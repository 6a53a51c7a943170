"""The emulated valve-cylinder-pump actuator: the rig's physics, integrated with a fixed step.

State ``x = [y, v, P_c, P_r, x_s, x_s']``: piston position and velocity (2.1a,b),
cap and rod chamber pressures (2.4a,b), spool position and rate (in command volts;
the spool lag is a rig effect [A] the thesis' model neglects). The pump pressure
P_p is algebraic: at every evaluation it solves supply(P_p) = valve draw(P_p)
(spec 1.7 option A; (2.5a) with (2.5b,c)).

Equations (thesis numbering; see ``docs/plant.md``):

* piston   m v' = P_c A_c - P_r A_r - (k y + F_s0) - F_f + F_stop        (2.1b)
* friction F_f Stribeck (2.2a) or Coulomb (2.2b), Karnopp stick band     [A]
* flows    extension  Q_A = c_vA w r(P_p-P_c) - Q_lA, Q_B = c_vB w r(P_r) - Q_lB      (2.4c,e)
           retraction Q_A = c_vA w r(P_c) + Q_lA,   Q_B = c_vB w r(P_p-P_r) + Q_lB    (2.4d,f)
           r() the orifice root with a laminar core [A]; w the open spool (overlap [A])
* leakage  orifice (2.3c,d) or bell (2.3a,b), physical topology (spec 1.5)
* piston leakage q_lc = c_lc (P_c - P_r), cap -> rod chamber, laminar (4.7j,k; spec manipulators 3.2);
           c_lc = 0 on the single-cylinder rig (Ch. 2/3 neglect it), > 0 through ageing
* chambers P_c' = beta (Q_A - A_c v - q_lc)/(V_0c + A_c y),  P_r' = beta (A_r v - Q_B + q_lc)/(V_0r - A_r y)
           (2.4a,b) with the cross-port term of (4.7j,k)
* pump     VD: Q = (2.5a) inverted, relief above its VD setting; FD: Q_p0, relief at P_rv  (2.5a), (3.17e)

Integration: classical RK4 with step ``h`` (``timing.plant_substep``); after each
step the Karnopp stick state and the pressure floor are applied.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from .jit import compiled, inlined

from .ageing import AgeingProfile, apply_ageing
from ..errors import SimulationError
from .roots import safeguarded_step
from .hydraulics import bell_leakage, orifice, orifice_and_slope, pump_cutoff_pressure, stribeck_friction
from ..rig.params import HydraulicModel, RigEffects

__all__ = ['PARAM_NAMES', 'pack_params', 'CylinderPlant', 'PlantOutputs', 'initial_state',
           'derivatives', 'STATE_NAMES']

STATE_NAMES = ('position', 'velocity', 'cap_pressure', 'rod_pressure', 'spool', 'spool_rate')

PARAM_NAMES = (
    'cap_area', 'rod_area', 'mass', 'spring_rate', 'spring_preload', 'stroke', 'dead_volume_cap',
    'dead_volume_rod', 'bulk_modulus', 'coulomb', 'static', 'stribeck_velocity', 'viscous', 'stribeck',
    'cv_a', 'cv_b', 'cl_a', 'cl_b', 'bell', 'bell_amplitude', 'bell_floor', 'bell_width', 'max_voltage',
    'nominal_flow', 'cutin_pressure', 'characteristic_flow', 'relief_fd', 'fd_mode', 'spool_omega',
    'spool_zeta', 'overlap', 'transition', 'stick_velocity', 'stop_stiffness', 'stop_damping',
    'relief_vd', 'relief_gradient', 'min_pressure', 'cutoff_pressure', 'starved_flow', 'piston_leakage',
)
# indices into the parameter vector (numba reads module globals as compile-time constants)
_CAP_AREA, _ROD_AREA, _MASS, _SPRING_RATE, _SPRING_PRELOAD, _STROKE = 0, 1, 2, 3, 4, 5
_V0C, _V0R, _BETA, _FC, _FS, _VS, _SIGMA, _STRIBECK = 6, 7, 8, 9, 10, 11, 12, 13
_CVA, _CVB, _CLA, _CLB, _BELL, _QL0, _QL1, _AL, _VMAX = 14, 15, 16, 17, 18, 19, 20, 21, 22
_QP0, _PCI, _QC, _PRV, _FD = 23, 24, 25, 26, 27
_WN, _ZETA, _OVERLAP, _DPT, _VSTICK, _KSTOP, _CSTOP, _PRV_VD, _GRV, _PMIN, _PP0, _QMAX = (
    28, 29, 30, 31, 32, 33, 34, 35, 36, 37, 38, 39)
_CLC = 40


def pack_params(model: HydraulicModel, effects: RigEffects, pump_mode: str = 'vd') -> np.ndarray:
    """Flatten a true-rig model and its effects into the kernel's parameter vector."""
    c, f, v, p = model.cylinder, model.friction, model.valve, model.pump
    if pump_mode not in ('vd', 'fd'):
        raise ValueError(f'pump_mode {pump_mode!r}; valid choices are [\'vd\', \'fd\']')
    values = dict(
        cap_area=c.cap_area, rod_area=c.rod_area, mass=c.mass, spring_rate=c.spring_rate,
        spring_preload=c.spring_preload, stroke=c.stroke, dead_volume_cap=c.dead_volume_cap,
        dead_volume_rod=c.dead_volume_rod, bulk_modulus=model.bulk_modulus, coulomb=f.coulomb,
        static=f.static if model.friction_model == 'stribeck' else f.coulomb,
        stribeck_velocity=f.stribeck_velocity, viscous=f.viscous,
        stribeck=1.0 if model.friction_model == 'stribeck' else 0.0,
        cv_a=v.valve_coefficient_a, cv_b=v.valve_coefficient_b, cl_a=v.leakage_coefficient_a,
        cl_b=v.leakage_coefficient_b, bell=1.0 if model.leakage_model == 'bell' else 0.0,
        bell_amplitude=v.bell_leak_amplitude, bell_floor=v.bell_leak_floor, bell_width=v.bell_leak_width,
        max_voltage=v.max_voltage, nominal_flow=p.nominal_flow, cutin_pressure=p.cutin_pressure,
        characteristic_flow=p.characteristic_flow, relief_fd=p.relief_pressure,
        fd_mode=1.0 if pump_mode == 'fd' else 0.0, spool_omega=2.0 * math.pi * effects.spool_bandwidth,
        spool_zeta=effects.spool_damping, overlap=effects.overlap_voltage,
        transition=effects.orifice_transition_pressure, stick_velocity=effects.stick_velocity,
        stop_stiffness=effects.end_stop_stiffness, stop_damping=effects.end_stop_damping,
        relief_vd=effects.relief_pressure_vd, relief_gradient=effects.relief_gradient,
        min_pressure=effects.min_pressure,
        cutoff_pressure=pump_cutoff_pressure(p.cutin_pressure, p.nominal_flow, p.characteristic_flow),
        starved_flow=p.nominal_flow - p.characteristic_flow * math.atanh(0.5),   # (2.5a) at P_p = 0
        piston_leakage=c.piston_leakage_coefficient,
    )
    if effects.overlap_voltage >= v.max_voltage:
        raise ValueError('overlap_voltage must be below max_voltage')
    return np.array([values[n] for n in PARAM_NAMES], dtype=np.float64)


@inlined
def _opening(xs: float, p: np.ndarray) -> float:
    """Metering opening w [V] of a spool at x_s: overlap removed, full signal kept [A].

    w = sgn(x_s) (|x_s| - x_ov) V_max / (V_max - x_ov), zero inside the overlap,
    with |x_s| limited to V_max (the spool's travel).
    """
    vmax = p[_VMAX]
    a = abs(xs)
    if a > vmax:
        a = vmax
    ov = p[_OVERLAP]
    if a <= ov:
        return 0.0
    w = (a - ov) * vmax / (vmax - ov)
    return w if xs > 0.0 else -w


@inlined
def _leakage(w: float, pp: float, pc: float, pr: float, p: np.ndarray) -> tuple[float, float]:
    """Leakage magnitudes (Q_lA, Q_lB) across the closed land of each port (spec 1.5).

    Orifice law (2.3c,d): extension A->T and P->B; retraction P->A and B->T.
    Bell law (2.3a,b): the total (2.3a) split by (2.3b), same topology.
    Signed through the orifice root so a clearance may pass flow either way.
    """
    dpt = p[_DPT]
    if p[_BELL] > 0.0:
        return bell_leakage(pc, pr, p[_QL0], p[_QL1], p[_AL])
    if w >= 0.0:
        return p[_CLA] * orifice(pc, dpt), p[_CLB] * orifice(pp - pr, dpt)
    return p[_CLA] * orifice(pp - pc, dpt), p[_CLB] * orifice(pr, dpt)


@inlined
def _valve_flows(w: float, pp: float, pc: float, pr: float, p: np.ndarray) -> tuple[float, float, float]:
    """(Q_A into the cap chamber, Q_B out of the rod chamber, Q_p drawn from the pump), (2.4c-f), (2.5b,c)."""
    dpt = p[_DPT]
    qla, qlb = _leakage(w, pp, pc, pr, p)
    if w >= 0.0:
        qa_m = p[_CVA] * w * orifice(pp - pc, dpt)
        qa = qa_m - qla
        qb = p[_CVB] * w * orifice(pr, dpt) - qlb
        qp = qa_m + qlb
    else:
        qb_m = p[_CVB] * w * orifice(pp - pr, dpt)   # negative: P -> B
        qa = p[_CVA] * w * orifice(pc, dpt) + qla
        qb = qb_m + qlb
        qp = -qb_m + qla
    return qa, qb, qp


@inlined
def _pump_draw(w: float, pp: float, pc: float, pr: float, p: np.ndarray) -> tuple[float, float]:
    """Valve draw from the pump Q_p (2.5b,c) and its slope dQ_p/dP_p."""
    dpt = p[_DPT]
    if p[_BELL] > 0.0:
        qla, qlb = bell_leakage(pc, pr, p[_QL0], p[_QL1], p[_AL])
        if w >= 0.0:
            r, dr = orifice_and_slope(pp - pc, dpt)
            return p[_CVA] * w * r + qlb, p[_CVA] * w * dr
        r, dr = orifice_and_slope(pp - pr, dpt)
        return -p[_CVB] * w * r + qla, -p[_CVB] * w * dr
    if w >= 0.0:
        r, dr = orifice_and_slope(pp - pc, dpt)
        rl, drl = orifice_and_slope(pp - pr, dpt)
        return p[_CVA] * w * r + p[_CLB] * rl, p[_CVA] * w * dr + p[_CLB] * drl
    r, dr = orifice_and_slope(pp - pr, dpt)
    rl, drl = orifice_and_slope(pp - pc, dpt)
    return -p[_CVB] * w * r + p[_CLA] * rl, -p[_CVB] * w * dr + p[_CLA] * drl


@inlined
def _newton_pressure(w: float, pc: float, pr: float, p: np.ndarray, lo: float, hi: float, x: float,
                     supply_fd: float, relief: float) -> float:
    """Root of g(P) = draw(P) - supply_fd + G_rv max(P - P_rv, 0) on [lo, hi] (g increasing).

    Safeguarded Newton (:func:`~ehas_plant.physics.roots.safeguarded_step`).
    """
    if not (lo < x < hi):
        x = 0.5 * (lo + hi)
    tol = 1e-12 * (hi if hi > 1.0 else 1.0)   # ~1e-5 Pa: the residual flow stays below 1e-12 m^3/s
    dx_old = hi - lo
    for _ in range(300):
        g, dg = _pump_draw(w, x, pc, pr, p)
        g -= supply_fd
        if x > relief:
            g += p[_GRV] * (x - relief)
            dg += p[_GRV]
        x, lo, hi, dx_old, done = safeguarded_step(x, g, dg, lo, hi, dx_old, tol)
        if done:
            return x
    return 0.5 * (lo + hi)


@inlined
def solve_pump_pressure(w: float, pc: float, pr: float, p: np.ndarray, guess_p: float,
                        guess_q: float) -> tuple[float, float]:
    """Pump pressure and the pump's delivery (P_p, Q) (spec 1.7 option A).

    Q is what leaves the pump (what its outlet flowmeter reads): in VD mode the
    valve's draw, in FD mode always Q_p0 (the relief valve returns the excess).

    FD: delivery Q_p0, the relief valve at P_rv takes the excess; Newton in P_p.
    VD: on the compensator curve the unknown is the flow Q, P_p = f1(Q) (2.5a):
    h(Q) = draw(f1(Q)) - Q has h' <= -1, so a warm-started Newton converges in one
    or two iterations, where Newton in P_p (through the steep inverse curve) does not.
    If the valve draws nothing at the cut-off pressure the pump destrokes (Q = 0)
    and P_p rises until the draw vanishes (or the VD relief opens).
    """
    # above max(P_c, P_r) the draw is >= 0, so g > 0 once the relief passes 2 Q_p0: the bracket's top
    top = max(pc, pr)
    if p[_FD] > 0.0:
        hi = max(top, p[_PRV]) + 2.0 * p[_QP0] / p[_GRV]
        pp = _newton_pressure(w, pc, pr, p, 0.0, hi, guess_p, p[_QP0], p[_PRV])
        return pp, p[_QP0]   # the pump delivers Q_p0; what the valve does not take the relief returns
    qp0, qc, pci, qmax = p[_QP0], p[_QC], p[_PCI], p[_QMAX]
    lo, hi = 0.0, qmax
    q = guess_q if 0.0 < guess_q < qmax else 0.5 * qmax
    # Newton's error after a step of size d is ~ c d^2: a step below 1e-6 Q_p0 leaves ~1e-12 relative
    tol = 1e-6 * qp0
    checked_low = False
    checked_high = False
    for _ in range(200):
        # one exponential gives both coth(z) = (e + 1)/(e - 1) and 1/sinh^2(z) = 4 e/(e - 1)^2, e = exp(2 z)
        e = math.exp(2.0 * (q - qp0) / qc)
        em1 = e - 1.0
        pp = pci * (2.0 + (e + 1.0) / em1)
        draw, ddraw = _pump_draw(w, pp, pc, pr, p)
        hq = draw - q
        if hq > 0.0:
            lo = q
        else:
            hi = q
        # -f1'(Q) = P_ci 4 e / (Q_c (e - 1)^2) = P_ci / (Q_c sinh^2 z), the slope of (2.5a)
        slope = pci * 4.0 * e / (qc * em1 * em1)
        qn = q + hq / (ddraw * slope + 1.0)
        if abs(qn - q) <= tol:
            # Newton's error after this step is ~ c (1e-6 Q_p0)^2: (f1(qn), qn) is balanced. f1(qn) to first
            # order from f1(q) (no second exponential): the dropped term f1'' (qn - q)^2 / 2 is of the same order
            return pp - slope * (qn - q), qn
        if qn <= lo or qn >= hi:
            if qn <= 0.0 and not checked_low:
                checked_low = True
                if _pump_draw(w, p[_PP0], pc, pr, p)[0] <= 0.0:
                    # no draw at the cut-off pressure: the pump destrokes, P_p rises until the draw vanishes
                    hi_p = max(top, p[_PRV_VD]) + 2.0 * qp0 / p[_GRV]
                    pp = _newton_pressure(w, pc, pr, p, p[_PP0], hi_p,
                                          guess_p if guess_p > p[_PP0] else p[_PP0] * 1.0001, 0.0, p[_PRV_VD])
                    return pp, 0.0
            if qn >= qmax and not checked_high:
                checked_high = True
                if _pump_draw(w, 0.0, pc, pr, p)[0] >= qmax:
                    return 0.0, qmax   # starved: the pump cannot hold any pressure
            qn = 0.5 * (lo + hi)
            if hi - lo <= tol:
                return pp, q
        q = qn
    return pp, q


@inlined
def _friction(v: float, f_net: float, p: np.ndarray) -> float:
    """Friction force: (2.2a) or (2.2b) outside the stick band; Karnopp inside it [A].

    Inside |v| < v_stick the friction balances the net force up to breakaway
    (F_s for Stribeck, F_c for Coulomb) and saturates there.
    """
    if abs(v) < p[_VSTICK]:
        fb = p[_FS]
        if f_net > fb:
            return fb
        if f_net < -fb:
            return -fb
        return f_net
    if p[_STRIBECK] > 0.0:
        return stribeck_friction(v, p[_FC], p[_FS], p[_VS], p[_SIGMA])
    s = 1.0 if v > 0.0 else -1.0
    return p[_FC] * s + p[_SIGMA] * v


@inlined
def _end_stop(y: float, v: float, p: np.ndarray) -> float:
    """Contact force of the end stops at y = 0 and y = stroke (push only) [A]."""
    if y < 0.0:
        f = -p[_KSTOP] * y - p[_CSTOP] * v
        return f if f > 0.0 else 0.0
    over = y - p[_STROKE]
    if over > 0.0:
        f = -p[_KSTOP] * over - p[_CSTOP] * v
        return f if f < 0.0 else 0.0
    return 0.0


@inlined
def _supply_and_flows(xs: float, pc: float, pr: float, p: np.ndarray, guess_p: float,
                      guess_q: float) -> tuple[float, float, float, float, float]:
    """(P_p, Q pump delivery, Q_A, Q_B, Q_p valve draw) at spool x_s and chamber pressures P_c, P_r."""
    w = _opening(xs, p)
    pp, q_supply = solve_pump_pressure(w, pc, pr, p, guess_p, guess_q)
    qa, qb, qp = _valve_flows(w, pp, pc, pr, p)
    return pp, q_supply, qa, qb, qp


@inlined
def derivatives(x: np.ndarray, u: float, p: np.ndarray, guess_p: float, guess_q: float,
                dx: np.ndarray) -> tuple[float, float, float]:
    """Write dx/dt into ``dx``; return (P_p, Q_p valve draw, Q pump delivery) at this state."""
    y, v, pc, pr, xs, xsd = x[0], x[1], x[2], x[3], x[4], x[5]
    pp, q_supply, qa, qb, qp = _supply_and_flows(xs, pc, pr, p, guess_p, guess_q)
    ac, ar = p[_CAP_AREA], p[_ROD_AREA]
    f_net = pc * ac - pr * ar - (p[_SPRING_RATE] * y + p[_SPRING_PRELOAD]) + _end_stop(y, v, p)
    ff = _friction(v, f_net, p)
    acc = (f_net - ff) / p[_MASS]
    # numerical guard only (never reached with the end stops): keep chamber volumes positive
    vol_c = p[_V0C] + ac * y
    vol_r = p[_V0R] - ar * y
    floor_c = 0.02 * p[_V0C]
    floor_r = 0.02 * p[_V0R]
    if vol_c < floor_c:
        vol_c = floor_c
    if vol_r < floor_r:
        vol_r = floor_r
    # piston (cross-port) leakage, laminar, from the cap to the rod chamber (4.7j,k; spec manipulators 3.2)
    qlc = p[_CLC] * (pc - pr)
    dpc = p[_BETA] * (qa - ac * v - qlc) / vol_c      # (2.4a) less the piston leak
    dpr = p[_BETA] * (ar * v - qb + qlc) / vol_r      # (2.4b) plus the piston leak
    pmin = p[_PMIN]
    if pc <= pmin and dpc < 0.0:
        dpc = 0.0
    if pr <= pmin and dpr < 0.0:
        dpr = 0.0
    wn = p[_WN]
    dx[0] = v
    dx[1] = acc
    dx[2] = dpc
    dx[3] = dpr
    dx[4] = xsd
    dx[5] = wn * wn * (u - xs) - 2.0 * p[_ZETA] * wn * xsd
    return pp, qp, q_supply


@compiled
def _rk4_step(x: np.ndarray, u: float, p: np.ndarray, h: float, g: np.ndarray, k: np.ndarray,
              xt: np.ndarray, vst: np.ndarray) -> None:
    """One classical RK4 step in place; ``g`` = [P_p, Q] warm start, updated; ``k`` (4, 6) scratch;
    ``vst`` receives the velocities of the three inner stages.

    The four stages are one loop around one call of :func:`derivatives`, so the inlined right-hand side is one
    copy in the compiled step (four copies took 58 s of CPU to compile against 20 s, for 6 % more speed).
    Stage s > 0 starts from x + c_s h k_(s-1), c = 1/2, 1/2, 1: the same floats as the four calls written out."""
    gp, gq = g[0], g[1]
    for i in range(6):
        xt[i] = x[i]
    for s in range(4):
        if s > 0:
            c = 1.0 if s == 3 else 0.5
            for i in range(6):
                xt[i] = x[i] + c * h * k[s - 1, i]
            vst[s - 1] = xt[1]
        gp, _qp, gq = derivatives(xt, u, p, gp, gq, k[s])
    for i in range(6):
        x[i] += h / 6.0 * (k[0, i] + 2.0 * k[1, i] + 2.0 * k[2, i] + k[3, i])
    g[0] = gp
    g[1] = gq


#: watched quantities of :func:`_watched` (the switching surfaces of the right-hand side)
_W_VELOCITY, _W_OVERLAP_HI, _W_OVERLAP_LO, _W_SPOOL_ZERO, _W_STOP_LOW, _W_STOP_HIGH, _W_BREAKAWAY = 0, 1, 2, 3, 4, 5, 6
#: event location: the crossing's step fraction to this width, in at most this many re-steps [A]
_LOCATE_WIDTH = 1e-7
_LOCATE_STEPS = 12
#: at most this many splits of one step (events in one step, each located)
_MAX_SPLITS = 4


@inlined
def _net_force(x: np.ndarray, p: np.ndarray) -> float:
    """Force on the piston before friction at rest (2.1b): pressures, spring and end-stop contact."""
    return (x[2] * p[_CAP_AREA] - x[3] * p[_ROD_AREA] - (p[_SPRING_RATE] * x[0] + p[_SPRING_PRELOAD])
            + _end_stop(x[0], 0.0, p))


@inlined
def _watched(x: np.ndarray, p: np.ndarray, which: int) -> float:
    """The watched quantity ``which`` at state x: its sign change is a switching surface."""
    if which == _W_VELOCITY:
        return x[1]
    if which == _W_OVERLAP_HI:
        return x[4] - p[_OVERLAP]
    if which == _W_OVERLAP_LO:
        return x[4] + p[_OVERLAP]
    if which == _W_SPOOL_ZERO:
        return x[4]
    if which == _W_STOP_LOW:
        return x[0]
    if which == _W_STOP_HIGH:
        return x[0] - p[_STROKE]
    return abs(_net_force(x, p)) - p[_FS]


@inlined
def _after_step(x: np.ndarray, p: np.ndarray) -> None:
    """Pressure floor, and the Karnopp stick [A]: in the band with net force below breakaway, at rest."""
    if x[2] < p[_PMIN]:
        x[2] = p[_PMIN]
    if x[3] < p[_PMIN]:
        x[3] = p[_PMIN]
    if abs(x[1]) < p[_VSTICK]:
        if abs(_net_force(x, p)) <= p[_FS]:
            x[1] = 0.0


@inlined
def _switch_fraction(x0: np.ndarray, x1: np.ndarray, p: np.ndarray) -> tuple[float, int]:
    """(fraction of the step at which the first switching surface was crossed, which one), or (1, -1).

    Watched: the velocity's sign (friction, 2.2a/b), the spool's entry to or exit
    from the overlap band and its sign (metering branch, 2.4c-f), end-stop contact,
    and, from rest (v = 0, stuck), the breakaway |F_net| = F_s (the Karnopp band's
    kink). Linear interpolation of the watched quantity estimates the crossing;
    :func:`_locate` refines it.
    """
    theta = 1.0
    which = -1
    for w in range(_W_BREAKAWAY):
        a, b = _watched(x0, p, w), _watched(x1, p, w)
        if ((a > 0.0 and b < 0.0) or (a < 0.0 and b > 0.0)) and a / (a - b) < theta:
            theta = a / (a - b)
            which = w
    if x0[1] == 0.0:                    # stuck: the breakaway
        a, b = _watched(x0, p, _W_BREAKAWAY), _watched(x1, p, _W_BREAKAWAY)
        if a < 0.0 < b and a / (a - b) < theta:
            theta = a / (a - b)
            which = _W_BREAKAWAY
    return theta, which


@compiled
def _locate(x: np.ndarray, x0: np.ndarray, g: np.ndarray, g0: np.ndarray, u: float, p: np.ndarray, h: float,
            which: int, theta: float, x1: np.ndarray, k: np.ndarray, xt: np.ndarray, vst: np.ndarray) -> float:
    """Step fraction just past the crossing of ``which`` in the step h from x0 (end state x1), found by the
    Illinois regula falsi on RK4 re-steps from x0 (a bracket narrower than _LOCATE_WIDTH or _LOCATE_STEPS
    re-steps); x and g are scratch."""
    lo, f_lo = 0.0, _watched(x0, p, which)
    hi, f_hi = 1.0, _watched(x1, p, which)
    t = theta
    side = 0
    for _ in range(_LOCATE_STEPS):
        if hi - lo <= _LOCATE_WIDTH:
            break
        x[:] = x0
        g[:] = g0
        _rk4_step(x, u, p, t * h, g, k, xt, vst)
        f = _watched(x, p, which)
        if f == 0.0:
            return t
        if (f > 0.0) == (f_lo > 0.0):
            lo, f_lo = t, f
            if side == -1:
                f_hi *= 0.5
            side = -1
        else:
            hi, f_hi = t, f
            if side == 1:
                f_lo *= 0.5
            side = 1
        t = lo + (hi - lo) * f_lo / (f_lo - f_hi)
        if not (lo < t < hi):
            t = 0.5 * (lo + hi)
    return hi


@compiled
def advance(x: np.ndarray, u: float, p: np.ndarray, h: float, n: int, aux: np.ndarray) -> bool:
    """Integrate ``n`` RK4 steps of size ``h`` with the coil voltage ``u`` held; in place.

    A step that crosses a switching surface of the right-hand side (``_switch_fraction``)
    is split at the crossing, located to a small fraction of the step (``_locate``), so the
    discontinuity falls on a step boundary and RK4 keeps its accuracy; the rest of the step
    is checked again (up to ``_MAX_SPLITS`` events a step). Deterministic: same input, same
    splits. ``aux`` = [P_p, Q_p valve draw, Q pump delivery] at the final state (also the
    solver's warm start). Returns False if the state or the outputs became non-finite.
    """
    k = np.empty((4, 6))
    xt = np.empty(6)
    x0 = np.empty(6)
    x1 = np.empty(6)
    g = np.empty(2)
    g[0] = aux[0]
    g[1] = aux[2]
    g0 = np.empty(2)
    vst = np.empty(3)
    for _ in range(n):
        rest = h
        splits = 0
        while rest > 0.0:
            x0[:] = x
            g0[:] = g
            _rk4_step(x, u, p, rest, g, k, xt, vst)
            theta, which = _switch_fraction(x0, x, p)
            v0 = x0[1]
            if theta >= 1.0 and v0 != 0.0 and k[0, 1] * v0 < 0.0:
                # a reversal seen only by the inner stages (the friction flipped there and pushed the
                # end velocity back): split where the decelerating velocity reaches zero
                if vst[0] * v0 < 0.0 or vst[1] * v0 < 0.0 or vst[2] * v0 < 0.0:
                    theta = min(max(-v0 / (rest * k[0, 1]), 0.0), 1.0)
            if theta >= 1.0 or splits >= _MAX_SPLITS:
                _after_step(x, p)
                break
            if which >= 0:
                x1[:] = x
                theta = _locate(x, x0, g, g0, u, p, rest, which, theta, x1, k, xt, vst)
            x[:] = x0
            g[:] = g0
            h1 = theta * rest
            if h1 > 0.0:
                _rk4_step(x, u, p, h1, g, k, xt, vst)
            _after_step(x, p)
            rest -= h1
            splits += 1
    pp, qs, _qa, _qb, qp = _supply_and_flows(x[4], x[2], x[3], p, g[0], g[1])   # the outputs only
    aux[0] = pp
    aux[1] = qp
    aux[2] = qs
    finite = math.isfinite(pp) and math.isfinite(qp) and math.isfinite(qs)
    for i in range(6):
        finite = finite and math.isfinite(x[i])
    return finite


class PlantOutputs(NamedTuple):
    """True physical outputs of the plant at one instant (SI)."""

    position: float
    velocity: float
    cap_pressure: float
    rod_pressure: float
    pump_pressure: float
    pump_flow: float
    valve_flow: float
    spool: float


@compiled
def advance_bank(x: np.ndarray, u: np.ndarray, p: np.ndarray, h: float, n: int, aux: np.ndarray) -> int:
    """:func:`advance` of each row of ``x``, ``p``, ``aux`` (one independent actuator each) with its coil
    voltage ``u[i]``, in place and in row order, in one call; the first row whose state or outputs became
    non-finite (the rows after it not advanced), else -1."""
    for i in range(x.shape[0]):
        if not advance(x[i], u[i], p[i], h, n, aux[i]):
            return i
    return -1


def initial_state(model: HydraulicModel, pump_mode: str = 'vd') -> np.ndarray:
    """Rest at y = 0 with force-balanced chambers P_c = P_p A_r/(A_c+A_r), P_r = P_p A_c/(A_c+A_r) (spec 1.10)."""
    c, p = model.cylinder, model.pump
    pp = p.relief_pressure if pump_mode == 'fd' else pump_cutoff_pressure(
        p.cutin_pressure, p.nominal_flow, p.characteristic_flow)
    ac, ar = c.cap_area, c.rod_area
    return np.array([0.0, 0.0, pp * ar / (ac + ar), pp * ac / (ac + ar), 0.0, 0.0])


class CylinderPlant:
    """Stateful emulated actuator: ``advance(coil_voltage, dt)`` and ``outputs()``.

    Runs in the plant node's loop and in the offline simulator alike (same calls,
    same numbers). ``ageing`` (:class:`~ehas_plant.physics.ageing.AgeingProfile`) drifts the
    valve leakage, piston leakage, friction and valve coefficients with the plant's own time.
    """

    def __init__(self, model: HydraulicModel, effects: RigEffects, *, pump_mode: str = 'vd',
                 substep: float = 1e-5, ageing: AgeingProfile | None = None) -> None:
        self.model = model
        self.effects = effects
        self.pump_mode = pump_mode
        self.substep = float(substep)
        self.params = pack_params(model, effects, pump_mode)
        #: the healthy parameter vector; ``params`` is rewritten from it each tick when ageing is active
        self.baseline = self.params.copy()
        self.ageing = None if ageing is None or ageing.healthy else ageing
        #: the valve's coil wiring s_w (``valve.wiring_sign``): the spool follows s_w V; +1 on the bench
        self.wiring = float(getattr(model.valve, 'wiring_sign', 1))
        self.x = initial_state(model, pump_mode)
        self.aux = np.zeros(3)
        self.time = 0.0
        self.reset()

    def reset(self, state: np.ndarray | None = None) -> None:
        """Back to rest (or to ``state``) at t = 0."""
        self.x = initial_state(self.model, self.pump_mode) if state is None else np.array(state, dtype=float)
        self.aux[:] = 0.0
        self.aux[0] = self.x[2] + self.x[3]
        self.time = 0.0
        if self.ageing is not None:
            self.params[:] = self.baseline
        advance(self.x, 0.0, self.params, self.substep, 0, self.aux)

    def advance(self, coil_voltage: float, dt: float) -> None:
        """Hold ``coil_voltage`` [V] over ``dt`` [s] (an integer number of substeps)."""
        n = int(round(dt / self.substep))
        if n < 0 or abs(n * self.substep - dt) > 1e-9 * max(dt, self.substep):
            raise ValueError(f'dt = {dt} s is not a whole number of plant substeps ({self.substep} s)')
        u = self.wiring * float(coil_voltage)   # exact for the bench's +1
        if not math.isfinite(u):
            raise SimulationError(f'coil voltage is {u!r}')
        if self.ageing is not None:
            # the rig as aged at the start of this tick, held over it (simulator and plant node alike)
            apply_ageing(self.params, self.baseline, self.ageing, self.time)
        finite = advance(self.x, u, self.params, self.substep, n, self.aux)
        self.time += n * self.substep
        if not finite:
            raise SimulationError(f'plant state became non-finite at t = {self.time:.6f} s: {self.x}')

    def outputs(self) -> PlantOutputs:
        """Physical outputs at the current state."""
        x = self.x
        return PlantOutputs(float(x[0]), float(x[1]), float(x[2]), float(x[3]), float(self.aux[0]),
                            float(self.aux[2]), float(self.aux[1]), float(x[4]))
