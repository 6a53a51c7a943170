"""Independent reference of the single-cylinder plant, for verifying the RK4 kernel.

Written from the specification (docs model_single_cylinder.md section 1) and the
physics stated in the kernel's docstrings, in plain Python/numpy/scipy. It calls
nothing in ``ehas_plant.physics.cylinder_plant`` or ``ehas_plant.physics.hydraulics``; it reads the
rig's parameter dataclasses only.

Physics (state x = [y, v, P_c, P_r, x_s, x_s']):

* piston  m v' = P_c A_c - P_r A_r - (k y + F_s0) + F_stop - F_f              (2.1b)
* friction Stribeck (2.2a) or Coulomb (2.2b) while sliding; *ideal* stick at
  v = 0 while |net force| <= breakaway (F_s, or F_c for Coulomb): the limit of the
  kernel's Karnopp band, integrated as separate phases (see ``ReferencePlant``)
* spool   x_s'' = w_n^2 (u - x_s) - 2 zeta w_n x_s'   (2nd-order lag [A])
* opening w = sgn(x_s)(min(|x_s|, V_max) - x_ov) V_max/(V_max - x_ov), 0 inside the overlap
* orifice root r(dp) = sgn(dp) sqrt|dp|, linear dp/sqrt(dp_t) for |dp| < dp_t
* flows   w >= 0: Q_A = c_vA w r(P_p-P_c) - Q_lA, Q_B = c_vB w r(P_r) - Q_lB,
                  Q_p = c_vA w r(P_p-P_c) + Q_lB, leak A->T and P->B        (2.4c,e), (2.5b)
          w < 0:  Q_A = c_vA w r(P_c) + Q_lA,   Q_B = c_vB w r(P_p-P_r) + Q_lB,
                  Q_p = -c_vB w r(P_p-P_r) + Q_lA, leak P->A and B->T        (2.4d,f), (2.5c)
  orifice leakage Q_lA, Q_lB = c_l r(drop across the closed land)            (2.3c,d)
  bell leakage (2.3a,b) with the chamber pressures floored at 1 Pa, same topology
* piston leakage q_lc = c_lc (P_c - P_r), laminar, cap -> rod chamber (4.7j,k; spec manipulators 3.2)
* chambers P_c' = beta (Q_A - A_c v - q_lc)/(V_0c + A_c y), P_r' = beta (A_r v - Q_B + q_lc)/(V_0r - A_r y),
  a chamber at the floor P_min does not fall further                         (2.4a,b)
* pump    P_p algebraic, valve draw(P_p) = supply(P_p) by ``scipy.optimize.brentq``:
  supply = Q_pump(P_p) - G_rv max(P_p - P_rv, 0), Q_pump the inverse of (2.5a) in
  VD mode (Q_p0 - Q_c artanh(1/(2 - P/P_ci)) below P_p0, 0 above, its P = 0 value
  below 0; relief at the VD setting), Q_p0 in FD mode (relief at P_rv); P_p >= 0
  (starved: 0)
* end stops at y = 0 and y = stroke: push-only spring-damper K over + C v.

Not modelled: the kernel's 2 % chamber-volume guard (never reached with the end
stops; test_plant_physics checks that) and the floored phase of a chamber at
P_min (a segment that reaches the floor raises NotImplementedError). Stick is
ideal (at v = 0 exactly), so the kernel's Karnopp band |v| < v_stick differs from
it by O(v_stick) effects.

The right-hand side is smooth between switching surfaces; every surface where it
jumps (v = 0, x_s = +-x_ov, y = 0, y = stroke) ends an integration segment by a
terminal event and the next segment restarts there, so the implicit solver never
steps across a discontinuity. The remaining kinks (laminar/turbulent transition,
P_p0, relief, spool travel limit, stop separation) are continuous and left to the
step-size control.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

__all__ = ['RefParams', 'ReferencePlant', 'reference_initial_state', 'ATOL_SCALE']

#: per-state scale of the absolute tolerance: atol = rtol * ATOL_SCALE
ATOL_SCALE = np.array([0.01, 0.1, 1e6, 1e6, 1.0, 100.0])


@dataclass(frozen=True)
class RefParams:
    """Flat SI parameters of one emulated actuator (true rig values + rig effects + pump mode)."""

    ac: float
    ar: float
    m: float
    k: float
    f0: float
    stroke: float
    v0c: float
    v0r: float
    beta: float
    stribeck: bool
    fc: float
    fs: float
    vs: float
    sigma: float
    cva: float
    cvb: float
    cla: float
    clb: float
    bell: bool
    ql0: float
    ql1: float
    al: float
    vmax: float
    qp0: float
    pci: float
    qc: float
    fd: bool
    prv: float       # relief setting of the active mode
    grv: float
    wn: float
    zeta: float
    ov: float
    dpt: float
    kstop: float
    cstop: float
    pmin: float
    clc: float       # piston (cross-port) leakage coefficient c_lc [m^3/(s Pa)]
    #: derived in ``__post_init__``: P_p0 = P_ci (2 - coth(Q_p0/Q_c)), (2.5a) at zero flow
    cutoff_pressure: float = field(init=False)
    #: derived: (2.5a) inverted at P_p = 0, Q_p0 - Q_c artanh(1/2)
    starved_flow: float = field(init=False)

    @classmethod
    def from_rig(cls, model, effects, pump_mode: str) -> RefParams:
        """From a ``HydraulicModel`` (true values) and ``RigEffects``; areas recomputed from the diameters."""
        c, f, v, p = model.cylinder, model.friction, model.valve, model.pump
        if pump_mode not in ('vd', 'fd'):
            raise ValueError(pump_mode)
        stribeck = model.friction_model == 'stribeck'
        return cls(
            ac=math.pi * c.bore ** 2 / 4.0, ar=math.pi * (c.bore ** 2 - c.rod_diameter ** 2) / 4.0,
            m=c.mass, k=c.spring_rate, f0=c.spring_preload, stroke=c.stroke, v0c=c.dead_volume_cap,
            v0r=c.dead_volume_rod, beta=model.bulk_modulus, stribeck=stribeck, fc=f.coulomb,
            fs=f.static if stribeck else f.coulomb, vs=f.stribeck_velocity, sigma=f.viscous,
            cva=v.valve_coefficient_a, cvb=v.valve_coefficient_b, cla=v.leakage_coefficient_a,
            clb=v.leakage_coefficient_b, bell=model.leakage_model == 'bell', ql0=v.bell_leak_amplitude,
            ql1=v.bell_leak_floor, al=v.bell_leak_width, vmax=v.max_voltage, qp0=p.nominal_flow,
            pci=p.cutin_pressure, qc=p.characteristic_flow, fd=pump_mode == 'fd',
            prv=p.relief_pressure if pump_mode == 'fd' else effects.relief_pressure_vd,
            grv=effects.relief_gradient, wn=2.0 * math.pi * effects.spool_bandwidth,
            zeta=effects.spool_damping, ov=effects.overlap_voltage, dpt=effects.orifice_transition_pressure,
            kstop=effects.end_stop_stiffness, cstop=effects.end_stop_damping, pmin=effects.min_pressure,
            clc=c.piston_leakage_coefficient)

    def __post_init__(self) -> None:
        z = self.qp0 / self.qc
        object.__setattr__(self, 'cutoff_pressure', self.pci * (2.0 - math.cosh(z) / math.sinh(z)))
        object.__setattr__(self, 'starved_flow', self.qp0 - self.qc * math.atanh(0.5))


# ----------------------------------------------------------------------------- component laws

def root(dp: float, dpt: float) -> float:
    """Orifice root with a laminar core: sgn(dp) sqrt|dp|, dp/sqrt(dp_t) inside |dp| < dp_t."""
    if dp >= dpt:
        return math.sqrt(dp)
    if dp <= -dpt:
        return -math.sqrt(-dp)
    return dp / math.sqrt(dpt)


def opening(xs: float, p: RefParams) -> float:
    """Metering opening [V]: overlap removed, rescaled so full travel still gives V_max."""
    a = min(abs(xs), p.vmax)
    if a <= p.ov:
        return 0.0
    return math.copysign((a - p.ov) * p.vmax / (p.vmax - p.ov), xs)


def leakage(w: float, pp: float, pc: float, pr: float, p: RefParams) -> tuple[float, float]:
    """(Q_lA, Q_lB) across the closed lands (extension: A->T, P->B; retraction: P->A, B->T)."""
    if p.bell:
        c = max(pc, 1.0)
        r = max(pr, 1.0)
        z = (r - c) / (r + c)                      # = (1 - Pc/Pr)/(1 + Pc/Pr)
        total = 2.0 * p.ql0 * math.exp(-p.al * z * z) + p.ql1
        sc, sr = math.sqrt(c), math.sqrt(r)
        return total * sc / (sc + sr), total * sr / (sc + sr)
    if w >= 0.0:
        return p.cla * root(pc, p.dpt), p.clb * root(pp - pr, p.dpt)
    return p.cla * root(pp - pc, p.dpt), p.clb * root(pr, p.dpt)


def flows(w: float, pp: float, pc: float, pr: float, p: RefParams) -> tuple[float, float, float]:
    """(Q_A into the cap, Q_B out of the rod chamber, Q_p drawn from the pump line)."""
    qla, qlb = leakage(w, pp, pc, pr, p)
    if w >= 0.0:
        meter_a = p.cva * w * root(pp - pc, p.dpt)
        return meter_a - qla, p.cvb * w * root(pr, p.dpt) - qlb, meter_a + qlb
    meter_b = p.cvb * w * root(pp - pr, p.dpt)    # <= 0: P -> B
    return p.cva * w * root(pc, p.dpt) + qla, meter_b + qlb, -meter_b + qla


def pump_supply(pp: float, p: RefParams) -> float:
    """Flow the pump line offers the valve at P_p: pump delivery minus the relief's return."""
    if p.fd:
        q = p.qp0
    elif pp <= 0.0:
        q = p.starved_flow
    elif pp >= p.cutoff_pressure:
        q = 0.0
    else:
        q = max(p.qp0 - p.qc * math.atanh(1.0 / (2.0 - pp / p.pci)), 0.0)
    if pp > p.prv:
        q -= p.grv * (pp - p.prv)
    return q


def _mismatch(pp: float, w: float, pc: float, pr: float, p: RefParams) -> float:
    return flows(w, pp, pc, pr, p)[2] - pump_supply(pp, p)


def pump_pressure(w: float, pc: float, pr: float, p: RefParams, hint: list | None = None) -> float:
    """P_p >= 0 with valve draw = supply (draw increases, supply decreases in P_p: one root).

    ``hint`` = [P] (optional, updated): a previous root, used only to narrow brentq's
    bracket (the root found does not depend on it beyond brentq's tolerance).
    """
    if _mismatch(0.0, w, pc, pr, p) >= 0.0:
        return 0.0      # starved
    lo, hi = 0.0, p.prv + 2.0 * p.qp0 / p.grv
    while _mismatch(hi, w, pc, pr, p) <= 0.0:
        hi *= 2.0
    if hint is not None and lo < hint[0] < hi:
        d = 1e-4 * hint[0] + 10.0
        a, b = max(hint[0] - d, lo), min(hint[0] + d, hi)
        while True:
            ga, gb = _mismatch(a, w, pc, pr, p), _mismatch(b, w, pc, pr, p)
            if ga <= 0.0 <= gb:
                lo, hi = a, b
                break
            d *= 16.0
            if ga > 0.0:
                a = max(hint[0] - d, lo)
            if gb < 0.0:
                b = min(hint[0] + d, hi)
    pp = brentq(_mismatch, lo, hi, args=(w, pc, pr, p), xtol=1e-12, rtol=4.0 * np.finfo(float).eps,
                maxiter=500)
    if hint is not None:
        hint[0] = pp
    return pp


def slip_friction(v: float, s: float, p: RefParams) -> float:
    """Sliding friction with the sliding direction s = +-1 held over a phase (2.2a) or (2.2b)."""
    if p.stribeck:
        return s * (p.fc + (p.fs - p.fc) * math.exp(-(v / p.vs) ** 2)) + p.sigma * v
    return s * p.fc + p.sigma * v


def stop_force(y: float, v: float, p: RefParams) -> float:
    """Push-only end-stop contact force (positive pushes towards extension)."""
    if y < 0.0:
        return max(-p.kstop * y - p.cstop * v, 0.0)
    if y > p.stroke:
        return min(-p.kstop * (y - p.stroke) - p.cstop * v, 0.0)
    return 0.0


def net_force(x, p: RefParams, v: float | None = None) -> float:
    """Every force on the piston except friction (velocity ``v`` for the stop damping; default x[1])."""
    vv = x[1] if v is None else v
    return x[2] * p.ac - x[3] * p.ar - (p.k * x[0] + p.f0) + stop_force(x[0], vv, p)


def algebraic(x, p: RefParams, hint: list | None = None) -> tuple[float, float, float, float]:
    """(P_p, Q_A, Q_B, Q_p) at state x."""
    w = opening(x[4], p)
    pp = pump_pressure(w, x[2], x[3], p, hint)
    qa, qb, qp = flows(w, pp, x[2], x[3], p)
    return pp, qa, qb, qp


def chamber_rates(x, v: float, qa: float, qb: float, p: RefParams) -> tuple[float, float]:
    """(dP_c/dt, dP_r/dt) (2.4a,b) with the piston leak cap -> rod (4.7j,k) and the pressure floor."""
    q_piston = p.clc * (x[2] - x[3])
    dpc = p.beta * (qa - p.ac * v - q_piston) / (p.v0c + p.ac * x[0])
    dpr = p.beta * (p.ar * v - qb + q_piston) / (p.v0r - p.ar * x[0])
    if x[2] <= p.pmin and dpc < 0.0:
        dpc = 0.0
    if x[3] <= p.pmin and dpr < 0.0:
        dpr = 0.0
    return dpc, dpr


def rhs(t: float, x, u: float, phase: int, p: RefParams, hint: list | None = None) -> np.ndarray:
    """dx/dt. ``phase`` = +1 / -1: sliding in that direction; 0: stuck (v = 0, y held)."""
    _pp, qa, qb, _qp = algebraic(x, p, hint)
    if phase == 0:
        v = 0.0
        acc = 0.0
    else:
        v = x[1]
        acc = (net_force(x, p) - slip_friction(v, phase, p)) / p.m
    dpc, dpr = chamber_rates(x, v, qa, qb, p)
    return np.array([v, acc, dpc, dpr, x[5], p.wn * p.wn * (u - x[4]) - 2.0 * p.zeta * p.wn * x[5]])


def reference_initial_state(p: RefParams) -> np.ndarray:
    """Rest at y = 0 with force-balanced chambers at the zero-flow pump pressure (spec 1.10)."""
    pp = p.prv if p.fd else p.cutoff_pressure
    return np.array([0.0, 0.0, pp * p.ar / (p.ac + p.ar), pp * p.ac / (p.ac + p.ar), 0.0, 0.0])


# ----------------------------------------------------------------------------- piecewise integration

class ReferencePlant:
    """Piecewise-smooth integration of the reference plant with ``solve_ivp`` (Radau by default).

    Phases: sliding with direction s = +-1 (ends when v crosses 0 against s), or
    stuck (v = 0, y fixed; ends when |net force| reaches the breakaway). At a
    velocity zero crossing the piston sticks if |net force at v = 0| <= breakaway,
    else it slides on in the direction of the net force. Crossings of the spool
    overlap edges and of the stop positions end a segment too (a jump of the
    right-hand side). The state at a segment end is re-integrated from the last
    accepted step (not taken from the dense output).

    ``log`` records every segment end: (t, kind) with kind in 'stick', 'slip+',
    'slip-', 'spool', 'stop'.
    """

    NUDGE = {0: 1e-15, 4: 1e-13}      # push past a crossed surface (state index: amount)

    def __init__(self, p: RefParams, x0=None, *, method: str = 'Radau', rtol: float = 1e-10,
                 atol_scale=ATOL_SCALE, max_segments: int = 10000) -> None:
        self.p = p
        self.x = np.array(reference_initial_state(p) if x0 is None else x0, dtype=float)
        self.t = 0.0
        self.method = method
        self.rtol = rtol
        self.atol = rtol * np.asarray(atol_scale, dtype=float)
        self.max_segments = max_segments
        self.log: list[tuple[float, str]] = []
        self.nfev = 0
        self.floor_hits = 0
        self._hint = [self.x[2] + self.x[3]]
        self.phase = self._phase_at_rest() if self.x[1] == 0.0 else (1 if self.x[1] > 0 else -1)

    # -- phases
    def _phase_at_rest(self) -> int:
        f = net_force(self.x, self.p, v=0.0)
        if abs(f) <= self.p.fs:
            return 0
        return 1 if f > 0.0 else -1

    def _events(self, phase: int):
        p = self.p
        evs = []
        for edge in (p.ov, -p.ov):
            def ev(t, x, *_, edge=edge):
                return x[4] - edge
            ev.terminal = True
            ev.kind = ('spool', 4)
            evs.append(ev)
        if phase == 0:
            def up(t, x, *_):
                return net_force(x, p, v=0.0) - p.fs
            up.terminal, up.direction, up.kind = True, 1.0, ('break', None)

            def down(t, x, *_):
                return net_force(x, p, v=0.0) + p.fs
            down.terminal, down.direction, down.kind = True, -1.0, ('break', None)
            evs += [up, down]
        else:
            def zero(t, x, *_):
                return x[1]
            zero.terminal, zero.direction, zero.kind = True, -float(phase), ('zero', None)
            evs.append(zero)
            for edge in (0.0, p.stroke):
                def stop(t, x, *_, edge=edge):
                    return x[0] - edge
                stop.terminal, stop.kind = True, ('stop', 0)
                evs.append(stop)
        for i in (2, 3):
            def floor(t, x, *_, i=i):
                return x[i] - p.pmin
            floor.terminal, floor.direction, floor.kind = True, -1.0, ('floor', None)
            evs.append(floor)
        return evs

    def _solve(self, t0, t1, x0, u, events=None):
        sol = solve_ivp(rhs, (t0, t1), x0, method=self.method, rtol=self.rtol, atol=self.atol,
                        args=(u, self.phase, self.p, self._hint), events=events, max_step=t1 - t0)
        if sol.status < 0:
            raise RuntimeError(f'reference integration failed at t = {t0}: {sol.message}')
        self.nfev += sol.nfev
        return sol

    def advance(self, u: float, dt: float) -> None:
        """Hold the coil voltage ``u`` over ``dt``."""
        t_end = self.t + dt
        for _ in range(self.max_segments):
            if t_end - self.t <= 1e-15:
                self.t = t_end
                return
            events = self._events(self.phase)
            sol = self._solve(self.t, t_end, self.x, u, events)
            if sol.status == 0:
                self.t, self.x = t_end, sol.y[:, -1].copy()
                return
            t_ev = sol.t[-1]
            fired = [ev for ev, te in zip(events, sol.t_events) if te.size and te[-1] == t_ev]
            if not fired:
                raise RuntimeError('terminal event without a matching event time')
            # accurate state at the event: one fresh short integration from the last accepted step
            if sol.t.size >= 2 and t_ev > sol.t[-2]:
                x_ev = self._solve(sol.t[-2], t_ev, sol.y[:, -2], u).y[:, -1].copy()
            else:
                x_ev = sol.y[:, -1].copy()
            self.t = t_ev
            self.x = x_ev
            self._switch(fired[0], u)
        raise RuntimeError(f'more than {self.max_segments} segments in one advance at t = {self.t}')

    def _switch(self, ev, u) -> None:
        kind, index = ev.kind
        p = self.p
        if kind == 'floor':
            self.floor_hits += 1
            raise NotImplementedError(f'a chamber pressure reached the floor at t = {self.t}: the reference '
                                      'does not model the floored phase')
        if kind in ('spool', 'stop'):
            dx = rhs(self.t, self.x, u, self.phase, p)
            edge = (p.ov if self.x[4] > 0 else -p.ov) if kind == 'spool' else (0.0 if self.x[0] < 0.5 * p.stroke
                                                                               else p.stroke)
            self.x[index] = edge + math.copysign(self.NUDGE[index], dx[index])
            self.log.append((self.t, kind))
            return
        if kind == 'zero':
            self.x[1] = 0.0
        else:   # breakaway from stick
            self.x[1] = 0.0
        f = net_force(self.x, p, v=0.0)
        if kind == 'zero' and abs(f) <= p.fs:
            self.phase = 0
            self.log.append((self.t, 'stick'))
        else:
            self.phase = 1 if f > 0.0 else -1
            self.log.append((self.t, 'slip+' if self.phase > 0 else 'slip-'))

    def outputs(self) -> tuple[float, float, float, float, float]:
        """(y, v, P_c, P_r, P_p) at the current state."""
        pp = algebraic(self.x, self.p)[0]
        return float(self.x[0]), float(self.x[1]), float(self.x[2]), float(self.x[3]), pp
