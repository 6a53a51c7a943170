"""Extended Routh stability test of the CFFPI / OSFFPI error dynamics (thesis sec. 3.6-3.8, spec 4).

Canonical call::

    rig = load_rig('single_cylinder')
    act = rig.actuators[0]
    res = analyze_cycle(rig.controller_model(act, 'osffpi'), rig.controller, 'osffpi',
                        kp=180.0, ki=100.0, amplitude=0.02, frequency=1.0)
    res.stable, res.failures, to_json(res)

Method (spec 4.1-4.4). The actuator model is written as five functions (table 4.1)::

    P_p = f1(Q_p)                          pump curve                              (2.5a)
    Q_p = f2(V, P_p, P_c, P_r)             pump-side valve flow                    (2.5b,c)
    P_c = f3(P_p, a, v, y)                 quasi-static cap pressure               (2.5d,e)
    P_r = f4(P_p, a, v, y)                 quasi-static rod pressure               (2.5f,g)
    y''' = f5(a, v, y, V, P_p, P_c, P_r)   third-order motion                      (2.5l,m)

linearised about the feedforward operating point (y_d, y_d', y_d'', P_pf, P_cf, P_rf, V_f)
(3.13a), the branch following sgn(y_d') (y_d' = 0 counts as extension). Eliminating the
pressure and flow perturbations (3.13b-f) and closing the PI loop v_b = K_P e + K_I int(e)
gives (3.14a)::

    e''' + a2 e'' + a1 e' + a0 e + a_1 int(e) dt = delta

with, in the closed form of spec 4.2::

    G  = f1_Q / (1 - f1_Q (f2_Pp + f2_Pc f3_Pp + f2_Pr f4_Pp))
    H  = f5_Pp + f5_Pc f3_Pp + f5_Pr f4_Pp
    Kc = f5_Pc + H G f2_Pc,  Kr = f5_Pr + H G f2_Pr,  B = f5_V + H G f2_V
    a2 = -(f5_a + Kc f3_a + Kr f4_a)            a1 = -(f5_v + Kc f3_v + Kr f4_v)
    a0 = -(f5_y + Kc f3_y + Kr f4_y) + B K_P    a_1 = B K_I

The characteristic polynomial F(s) = s^4 + a2 s^3 + a1 s^2 + a0 s + a_1 (3.14c) has the Routh
first column (1, a2, r31, r41, a_1) (3.14j, 3.15e) with::

    r31 = a1 - a0/a2,     r41 = a0 - a2 a_1 / r31

and the time-varying criterion (3.15f) asks, at every instant of the demand cycle::

    a2, a1, a0, a_1 > 0,    0 < r31 < a1,    0 < r41 < a0

Model variants (spec 4.1). ``'osffpi'``: orifice leakage (2.3c,d / 2.4h,i) and simple
friction (2.2b), the OSFF identified set, operating point from
:class:`~ehas_control.laws.osff.OrderSeparatedFeedforward`. ``'cffpi'``: bell leakage
(2.3a,b / 2.4g) and Stribeck friction (2.2a) (the Stribeck term enters f5 through
d F_f/dt and f3, f4 through F_f(v)), the CFF identified set, operating point from the
stateful :class:`~ehas_control.laws.cff.ConventionalFeedforward` run through ``warmup_cycles``
cycles before the analysed one.

Conventions chosen here (see the report / spec 6):

* the leakage topology of f2 and f5 is the physical one of spec 1.5 (A->T, P->B when
  extending; P->A, B->T when retracting) for both variants; ``settings.retraction_signs``
  only changes the feedforward, i.e. the operating point;
* f3, f4 are (2.5d-g) with the model's own Omega = c_vB/(lambda c_vA) (0.667) for both
  variants, although the CFF itself assumes Omega = 1;
* inside one linearisation sgn(v) is held at the branch sign, so the Coulomb step does
  not appear in the partials (its effect is the change of operating point across branches);
* Q_pf, the pump-flow operating point, is the feedforward's own flow estimate, so that
  P_pf = f1(Q_pf): (3.7e) for the OSFF, Q_Am + Q_beta + Q_l (3.2r-u) for the CFF;
  f1_Q is set to 0 where the feedforward's pump-pressure floor is active (flat guard);
* ``friction_dynamics='full'`` (default) keeps the Stribeck rate in f5 (spec 1.6, 4.1);
  ``'viscous'`` uses -sigma_v a only, as (2.5l,m) are printed. With 'full' the Stribeck
  slope F_f'(v) < 0 (about 0.04 v_s < |v| < 1.9 v_s) makes a2 < 0 near every velocity
  reversal, so CFFPI fails (3.15f) there; with 'viscous' it passes. Irrelevant for OSFFPI.

``StabilityResult.notes`` flags operating points where the feedforward itself is not smooth
(pump-pressure guard hit, P_pf jumping > 1 MPa between samples): with the rig's CFF set
this happens from about 2.7 Hz at a 1 ms step (the CFF's Q_beta backward-difference loop).

Partial derivatives are analytic (``method='analytic'``, default) or central differences
(``method='numeric'``) with the steps of spec 4.2 (1 kPa, 1e-4 V, 1e-5 m/s, 1e-6 m,
1e-3 m/s^2) and 1e-8 m^3/s for f1 [A]. SI units throughout. No ROS dependency.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, NamedTuple, Sequence

import numpy as np

from ehas_kinematics.plans.demand import SinusoidDemand
from ehas_plant.errors import ConfigError
from ehas_plant.physics.hydraulics import bell_leakage, pump_pressure

from ..laws.cff import VOLUME_FLOOR_FRACTION, ConventionalFeedforward
from ..laws.osff import OrderSeparatedFeedforward

__all__ = ['ModelFunctions', 'OperatingPoint', 'Partials', 'Failure', 'StabilityResult',
           'NUMERIC_STEPS', 'CONDITIONS', 'model_functions', 'operating_points', 'partials',
           'coefficients', 'routh_column', 'criterion', 'analyze_cycle', 'sweep', 'to_json',
           'plot_coefficients', 'plot_routh']

CONTROLLER_TYPES = ('osffpi', 'cffpi')

#: Central-difference steps (spec 4.2; the flow step is [A]).
NUMERIC_STEPS = {'Q': 1e-8, 'P': 1e3, 'V': 1e-4, 'v': 1e-5, 'y': 1e-6, 'a': 1e-3}

#: Conditions of (3.15f), in order, with the text used when one is violated.
CONDITIONS = {
    'a2 > 0': 'a2 <= 0', 'a1 > 0': 'a1 <= 0', 'a0 > 0': 'a0 <= 0', 'a_1 > 0': 'a_1 <= 0',
    'r31 > 0': 'r31 <= 0', 'r31 < a1': 'r31 >= a1', 'r41 > 0': 'r41 <= 0', 'r41 < a0': 'r41 >= a0',
}

_MAX_TEXT_INTERVALS = 8  # intervals spelled out in Failure.text (all are kept in Failure.intervals)
_RAD_FLOOR = 1.0  # Pa, floor of every square-root radicand (never reached at a feedforward point)


def _sqrt(x: float) -> float:
    return math.sqrt(x if x > _RAD_FLOOR else _RAD_FLOOR)


class OperatingPoint(NamedTuple):
    """Feedforward operating point (3.13a) at one instant of the demand cycle.

    Attributes
    ----------
    t : float
        Time within the analysed cycle [s].
    y, v, a, jerk : float
        Demand y_d [m], y_d' [m/s], y_d'' [m/s^2], y_d''' [m/s^3] (3.12a).
    q_pump : float
        Feedforward pump flow Q_pf [m^3/s] ((3.7e) OSFF, (3.2r-u) CFF).
    p_pump, p_cap, p_rod : float
        P_pf, P_cf, P_rf [Pa].
    voltage : float
        Feedforward voltage V_f [V] (3.6a for the OSFF, 3.4a for the CFF).
    extension : bool
        Branch: y_d' >= 0.
    pump_guard : bool
        True where the feedforward's pump-pressure floor replaced f1(Q_pf).
    """

    t: float
    y: float
    v: float
    a: float
    jerk: float
    q_pump: float
    p_pump: float
    p_cap: float
    p_rod: float
    voltage: float
    extension: bool
    pump_guard: bool


class Partials(NamedTuple):
    """First partial derivatives f_{i,x} = d f_i / d x at an operating point (3.13a), SI units."""

    f1_Q: float
    f2_V: float
    f2_Pp: float
    f2_Pc: float
    f2_Pr: float
    f3_Pp: float
    f3_a: float
    f3_v: float
    f3_y: float
    f4_Pp: float
    f4_a: float
    f4_v: float
    f4_y: float
    f5_a: float
    f5_v: float
    f5_y: float
    f5_V: float
    f5_Pp: float
    f5_Pc: float
    f5_Pr: float


@dataclass(frozen=True)
class ModelFunctions:
    """Parameters and the functions f1..f5 of one model variant (spec 4.1). Build with :func:`model_functions`.

    All methods take the branch explicitly (``ext`` = extension, y_d' >= 0); the
    friction sign is held at the branch sign.
    """

    controller_type: str
    leakage: str          # 'orifice' (2.3c,d) or 'bell' (2.3a,b)
    friction: str         # 'coulomb' (2.2b) or 'stribeck' (2.2a)
    ac: float
    ar: float
    lam: float
    omega: float
    v0c: float
    v0r: float
    mass: float
    k: float
    preload: float
    beta: float
    cva: float
    cvb: float
    cla: float
    clb: float
    fc: float
    fs: float
    vs: float
    sigma: float
    ql0: float
    ql1: float
    al: float
    pci: float
    qp0: float
    qc: float
    friction_dynamics: str = 'full'   # 'full': dF_f/dt = F_f'(v) a (spec 1.6); 'viscous': sigma_v a (2.5l,m as printed)

    # ----------------------------------------------------------------- building blocks
    @property
    def d3(self) -> float:
        """D3 = A_c (1 + lambda/Omega^2) of (2.5d-g) [m^2]."""
        return self.ac * (1.0 + self.lam / self.omega ** 2)

    def friction_force(self, v: float, ext: bool) -> tuple[float, float, float]:
        """(F_f, dF_f/dv, d2F_f/dv2) with sgn(v) held at the branch sign; (2.2a) or (2.2b)."""
        s = 1.0 if ext else -1.0
        if self.friction == 'coulomb':
            return self.fc * s + self.sigma * v, self.sigma, 0.0
        u = v / self.vs
        e = math.exp(-u * u)
        ds = self.fs - self.fc
        ff = (self.fc + ds * e) * s + self.sigma * v
        d1 = -2.0 * v / self.vs ** 2 * ds * e * s + self.sigma
        d2 = -2.0 * ds * s / self.vs ** 2 * e * (1.0 - 2.0 * u * u)
        return ff, d1, d2

    def leakage_flows(self, pp: float, pc: float, pr: float, ext: bool):
        """Leakage (Q_lA, Q_lB) [m^3/s] and their gradients d/d(P_p, P_c, P_r).

        Orifice (2.3c,d / 2.4h,i): extension Q_lA = c_lA sqrt(P_c), Q_lB = c_lB sqrt(P_p - P_r);
        retraction Q_lA = c_lA sqrt(P_p - P_c), Q_lB = c_lB sqrt(P_r).
        Bell (2.3a,b / 2.4g): Q_l = 2 Q_l0 exp(-a_l z^2) + Q_l1, z = (P_r - P_c)/(P_r + P_c),
        split Q_lA = sqrt(P_c) Q_l/(sqrt(P_c) + sqrt(P_r)), Q_lB = sqrt(P_r) Q_l/(...).
        """
        if self.leakage == 'orifice':
            if ext:
                ra, rb = _sqrt(pc), _sqrt(pp - pr)
                qla, qlb = self.cla * ra, self.clb * rb
                ga = (0.0, self.cla / (2 * ra), 0.0)
                gb = (self.clb / (2 * rb), 0.0, -self.clb / (2 * rb))
            else:
                ra, rb = _sqrt(pp - pc), _sqrt(pr)
                qla, qlb = self.cla * ra, self.clb * rb
                ga = (self.cla / (2 * ra), -self.cla / (2 * ra), 0.0)
                gb = (0.0, 0.0, self.clb / (2 * rb))
            return qla, qlb, ga, gb
        pc_ = max(pc, _RAD_FLOOR)
        pr_ = max(pr, _RAD_FLOOR)
        s = pc_ + pr_
        z = (pr_ - pc_) / s
        e = math.exp(-self.al * z * z)
        ql = 2.0 * self.ql0 * e + self.ql1
        dql_dz = -4.0 * self.ql0 * self.al * z * e
        dql_c = dql_dz * (-2.0 * pr_ / s ** 2)
        dql_r = dql_dz * (2.0 * pc_ / s ** 2)
        sc, sr = math.sqrt(pc_), math.sqrt(pr_)
        w = sc + sr
        fa, fb = sc / w, sr / w
        dfa_c, dfa_r = sr / (2 * sc * w * w), -sc / (2 * sr * w * w)
        ga = (0.0, dql_c * fa + ql * dfa_c, dql_r * fa + ql * dfa_r)
        gb = (0.0, dql_c * fb - ql * dfa_c, dql_r * fb - ql * dfa_r)
        return ql * fa, ql * fb, ga, gb

    def chamber_flows(self, volt: float, pp: float, pc: float, pr: float, ext: bool):
        """Net cap inflow Q_A, rod outflow Q_B, pump flow Q_p (2.4c-f, 2.5b,c) and gradients d/d(V, P_p, P_c, P_r)."""
        qla, qlb, ga, gb = self.leakage_flows(pp, pc, pr, ext)
        ga = (0.0,) + tuple(ga)
        gb = (0.0,) + tuple(gb)
        if ext:
            ra, rb = _sqrt(pp - pc), _sqrt(pr)
            ma, mb = self.cva * volt * ra, self.cvb * volt * rb
            gma = (self.cva * ra, self.cva * volt / (2 * ra), -self.cva * volt / (2 * ra), 0.0)
            gmb = (self.cvb * rb, 0.0, 0.0, self.cvb * volt / (2 * rb))
            qa = ma - qla                                                 # (2.4c)
            qb = mb - qlb                                                 # (2.4e)
            qp = ma + qlb                                                 # (2.5b)
            gqa = tuple(x - y for x, y in zip(gma, ga))
            gqb = tuple(x - y for x, y in zip(gmb, gb))
            gqp = tuple(x + y for x, y in zip(gma, gb))
        else:
            ra, rb = _sqrt(pc), _sqrt(pp - pr)
            ma, mb = self.cva * volt * ra, self.cvb * volt * rb
            gma = (self.cva * ra, 0.0, self.cva * volt / (2 * ra), 0.0)
            gmb = (self.cvb * rb, self.cvb * volt / (2 * rb), 0.0, -self.cvb * volt / (2 * rb))
            qa = ma + qla                                                 # (2.4d), physical sign
            qb = mb + qlb                                                 # (2.4f), physical sign
            qp = -mb + qla                                                # (2.5c)
            gqa = tuple(x + y for x, y in zip(gma, ga))
            gqb = tuple(x + y for x, y in zip(gmb, gb))
            gqp = tuple(-x + y for x, y in zip(gmb, ga))
        return qa, qb, qp, gqa, gqb, gqp

    # ----------------------------------------------------------------- f1..f5
    def f1(self, q: float) -> float:
        """P_p = P_ci [2 + coth((Q_p - Q_p0)/Q_c)] (2.5a)."""
        return self.pci * (2.0 + 1.0 / math.tanh((q - self.qp0) / self.qc))

    def f2(self, volt: float, pp: float, pc: float, pr: float, ext: bool) -> float:
        """Q_p (2.5b,c) with the branch's pump-side leak (Q_lB extending, Q_lA retracting)."""
        return self.chamber_flows(volt, pp, pc, pr, ext)[2]

    def load_force(self, a: float, v: float, y: float, ext: bool) -> float:
        """F = m a + k y + F_s0 + F_f(v) (spec 1.8)."""
        return self.mass * a + self.k * y + self.preload + self.friction_force(v, ext)[0]

    def f3(self, pp: float, a: float, v: float, y: float, ext: bool) -> float:
        """Quasi-static P_c (2.5d,e): (lambda A_c P_p/Omega^2 + F)/D3 or (lambda A_c P_p + F)/D3."""
        f = self.load_force(a, v, y, ext)
        g = self.lam * self.ac * pp
        return ((g / self.omega ** 2 if ext else g) + f) / self.d3

    def f4(self, pp: float, a: float, v: float, y: float, ext: bool) -> float:
        """Quasi-static P_r (2.5f,g): (A_c P_p/Omega^2 - F/Omega^2)/D3 or (A_c P_p - F/Omega^2)/D3."""
        f = self.load_force(a, v, y, ext)
        g = self.ac * pp
        return ((g / self.omega ** 2 if ext else g) - f / self.omega ** 2) / self.d3

    def volumes(self, y: float) -> tuple[float, float]:
        """Chamber oil volumes V0c + A_c y and V0r - A_r y [m^3] (2.4a,b)."""
        return self.v0c + self.ac * y, self.v0r - self.ar * y

    def friction_rate_gain(self, v: float, ext: bool) -> tuple[float, float]:
        """(g, dg/dv) with dF_f/dt = g(v) a in f5: F_f'(v) ('full') or sigma_v ('viscous')."""
        if self.friction_dynamics == 'viscous':
            return self.sigma, 0.0
        _, d1, d2 = self.friction_force(v, ext)
        return d1, d2

    def f5(self, a: float, v: float, y: float, volt: float, pp: float, pc: float, pr: float, ext: bool) -> float:
        """Jerk (2.5l,m): {A_c dP_c/dt - A_r dP_r/dt - k v - dF_f/dt}/m, dF_f/dt = F_f'(v) a.

        dP_c/dt = beta (Q_A - A_c v)/V_c, dP_r/dt = beta (A_r v - Q_B)/V_r (2.4a,b / 2.5h-k).
        With the Stribeck law, -dF_f/dt carries +2 v a (F_s - F_c)/v_s^2 exp(-(v/v_s)^2) sgn v
        (spec 1.6); ``friction_dynamics = 'viscous'`` keeps only -sigma_v a, as (2.5l,m) print it.
        """
        qa, qb, _, _, _, _ = self.chamber_flows(volt, pp, pc, pr, ext)
        vc, vr = self.volumes(y)
        dpc = self.beta * (qa - self.ac * v) / vc
        dpr = self.beta * (self.ar * v - qb) / vr
        dff = self.friction_rate_gain(v, ext)[0] * a
        return (self.ac * dpc - self.ar * dpr - self.k * v - dff) / self.mass

    # ----------------------------------------------------------------- partials
    def partials_analytic(self, op: OperatingPoint) -> Partials:
        """Analytic f_{i,x} at ``op`` (spec 4.2 'key analytic partials', extended to both branches and the bell/Stribeck laws)."""
        ext = op.extension
        # f1 (2.5a)
        if op.pump_guard:
            f1q = 0.0
        else:
            x = (op.q_pump - self.qp0) / self.qc
            f1q = -(self.pci / self.qc) / math.sinh(x) ** 2
        # f2, f5 pressure/voltage partials
        qa, qb, _, gqa, gqb, gqp = self.chamber_flows(op.voltage, op.p_pump, op.p_cap, op.p_rod, ext)
        vc, vr = self.volumes(op.y)
        bm = self.beta / self.mass
        g5 = [bm * (self.ac * da / vc + self.ar * db / vr) for da, db in zip(gqa, gqb)]
        # f3, f4
        _, dff, _ = self.friction_force(op.v, ext)
        g5f, dg5f = self.friction_rate_gain(op.v, ext)
        d3, om2 = self.d3, self.omega ** 2
        f3pp = (self.lam / om2 if ext else self.lam) * self.ac / d3
        f4pp = (1.0 / om2 if ext else 1.0) * self.ac / d3
        f3a, f3v, f3y = self.mass / d3, dff / d3, self.k / d3
        # f5 motion partials
        dpc = self.beta * (qa - self.ac * op.v) / vc
        dpr = self.beta * (self.ar * op.v - qb) / vr
        f5a = -g5f / self.mass
        f5v = (-self.beta * self.ac ** 2 / vc - self.beta * self.ar ** 2 / vr - self.k - dg5f * op.a) / self.mass
        f5y = (-self.ac ** 2 * dpc / vc - self.ar ** 2 * dpr / vr) / self.mass
        return Partials(f1_Q=f1q, f2_V=gqp[0], f2_Pp=gqp[1], f2_Pc=gqp[2], f2_Pr=gqp[3],
                        f3_Pp=f3pp, f3_a=f3a, f3_v=f3v, f3_y=f3y,
                        f4_Pp=f4pp, f4_a=-f3a / om2, f4_v=-f3v / om2, f4_y=-f3y / om2,
                        f5_a=f5a, f5_v=f5v, f5_y=f5y, f5_V=g5[0], f5_Pp=g5[1], f5_Pc=g5[2], f5_Pr=g5[3])

    def partials_numeric(self, op: OperatingPoint, steps: dict[str, float] | None = None) -> Partials:
        """Central-difference f_{i,x} at ``op`` with the branch held fixed (steps: :data:`NUMERIC_STEPS`)."""
        h = dict(NUMERIC_STEPS if steps is None else steps)
        ext = op.extension
        a, v, y, volt, pp, pc, pr = op.a, op.v, op.y, op.voltage, op.p_pump, op.p_cap, op.p_rod

        def cd(fun, args, i, step):
            lo, hi = list(args), list(args)
            lo[i] -= step
            hi[i] += step
            return (fun(*hi, ext) - fun(*lo, ext)) / (2.0 * step)

        if op.pump_guard:
            f1q = 0.0
        else:
            f1q = (self.f1(op.q_pump + h['Q']) - self.f1(op.q_pump - h['Q'])) / (2.0 * h['Q'])
        a2 = (volt, pp, pc, pr)
        a34 = (pp, a, v, y)
        a5 = (a, v, y, volt, pp, pc, pr)
        s2 = (h['V'], h['P'], h['P'], h['P'])
        s34 = (h['P'], h['a'], h['v'], h['y'])
        s5 = (h['a'], h['v'], h['y'], h['V'], h['P'], h['P'], h['P'])
        d2 = [cd(self.f2, a2, i, s) for i, s in enumerate(s2)]
        d3 = [cd(self.f3, a34, i, s) for i, s in enumerate(s34)]
        d4 = [cd(self.f4, a34, i, s) for i, s in enumerate(s34)]
        d5 = [cd(self.f5, a5, i, s) for i, s in enumerate(s5)]
        return Partials(f1q, *d2, *d3, *d4, *d5)


def model_functions(model, controller_type: str, friction_dynamics: str = 'full') -> ModelFunctions:
    """The f1..f5 of ``controller_type`` with the parameters of ``model`` (spec 4.1).

    Parameters
    ----------
    model : HydraulicModel
        Identified set (``rig.controller_model(actuator, controller_type)``).
    controller_type : {'osffpi', 'cffpi'}
        'osffpi': orifice leakage (2.3c,d), simple friction (2.2b) with F_c (F_s, v_s and the
        bell parameters unused, as in the OSFF). 'cffpi': bell leakage (2.3a,b) and Stribeck
        friction (2.2a) (F_s = F_c if ``model.friction_model`` is 'coulomb', as in the CFF).
    friction_dynamics : {'full', 'viscous'}
        The friction rate in f5: 'full' dF_f/dt = F_f'(v) a, i.e. with the Stribeck term of
        spec 1.6/4.1 (default); 'viscous' sigma_v a only, as (2.5l,m) are printed. F_f(v) in
        f3, f4 is unchanged. The two coincide for the simple friction (OSFFPI).

    Raises
    ------
    ConfigError
        On an unknown ``controller_type``.
    """
    ct = _check_type(controller_type)
    if friction_dynamics not in ('full', 'viscous'):
        raise ConfigError(f"friction_dynamics = {friction_dynamics!r}; valid choices are ['full', 'viscous']")
    cyl, fr, va, pu = model.cylinder, model.friction, model.valve, model.pump
    if ct == 'osffpi':
        leak, fric, fs = 'orifice', 'coulomb', fr.coulomb
    else:
        leak = 'bell'
        fric = 'stribeck' if model.friction_model == 'stribeck' else 'coulomb'
        fs = fr.static if fric == 'stribeck' else fr.coulomb
    return ModelFunctions(
        controller_type=ct, leakage=leak, friction=fric, ac=cyl.cap_area, ar=cyl.rod_area, lam=cyl.area_ratio,
        omega=model.mismatch_factor, v0c=cyl.dead_volume_cap, v0r=cyl.dead_volume_rod, mass=cyl.mass,
        k=cyl.spring_rate, preload=cyl.spring_preload, beta=model.bulk_modulus,
        cva=va.valve_coefficient_a, cvb=va.valve_coefficient_b, cla=va.leakage_coefficient_a,
        clb=va.leakage_coefficient_b, fc=fr.coulomb, fs=fs, vs=fr.stribeck_velocity, sigma=fr.viscous,
        ql0=va.bell_leak_amplitude, ql1=va.bell_leak_floor, al=va.bell_leak_width,
        pci=pu.cutin_pressure, qp0=pu.nominal_flow, qc=pu.characteristic_flow, friction_dynamics=friction_dynamics)


def _check_type(controller_type: str) -> str:
    if controller_type not in CONTROLLER_TYPES:
        raise ConfigError(f'controller_type = {controller_type!r}; valid choices are {list(CONTROLLER_TYPES)}')
    return controller_type


# ----------------------------------------------------------------------------- operating point

def operating_points(model, settings, controller_type: str, amplitude: float, frequency: float,
                     points: int = 400, *, warmup_cycles: float = 1.0, dt: float | None = None) -> list[OperatingPoint]:
    """Feedforward operating points (3.13a) at phases i/points (i = 0..points-1) of one demand cycle (3.12a).

    Parameters
    ----------
    model : HydraulicModel
        Identified set of the controller.
    settings : ControllerSettings
        Feedforward conventions and guards (``retraction_signs``, ``min_pump_pressure``,
        ``pressure_margin``); the gains are not used here.
    controller_type : {'osffpi', 'cffpi'}
    amplitude : float
        Demand amplitude a [m] (0.02 in the thesis).
    frequency : float
        Demand frequency f [Hz].
    points : int
        Samples per cycle (>= 4).
    warmup_cycles : float
        CFF only: whole cycles run before the analysed one, so that its backward
        differences (3.5b,c) and Q_beta (3.2u) start periodic (rounded to whole cycles).
    dt : float, optional
        CFF only: the backward-difference step. Default: the largest T/(points n), n integer,
        not above 1 ms (the control period [A14]), so the samples fall on CFF ticks.

    Returns
    -------
    list of OperatingPoint
    """
    ct = _check_type(controller_type)
    points = int(points)
    if points < 4:
        raise ConfigError(f'points = {points!r} must be >= 4')
    demand = SinusoidDemand(amplitude, frequency)
    period = 1.0 / float(frequency)
    margin = float(settings.pressure_margin)
    p_floor = max(float(settings.min_pump_pressure), 4.0 * margin)
    pu = model.pump
    cyl = model.cylinder
    ac, ar = cyl.cap_area, cyl.rod_area
    out: list[OperatingPoint] = []
    if ct == 'osffpi':
        ff = OrderSeparatedFeedforward(model, settings)
        for i in range(points):
            t = i * period / points
            yd, yd1, yd2, yd3 = demand.sample(t)
            o = ff.step(yd, yd1, yd2, yd3)
            ext = yd1 >= 0.0
            q = ac * yd1 if ext else -ar * yd1                                       # (3.7e)
            guard = pump_pressure(q, pu.cutin_pressure, pu.nominal_flow, pu.characteristic_flow) < p_floor
            out.append(OperatingPoint(t, yd, yd1, yd2, yd3, q, o.p_pump, o.p_cap, o.p_rod,
                                      o.v_f0 + o.v_fl + o.v_fbeta, ext, guard))
        return out
    # CFF: stateful, run on its own tick grid
    if dt is None:
        n_sub = max(1, math.ceil(period / points / 1e-3 - 1e-9))
    else:
        if not (dt > 0.0 and math.isfinite(dt)):
            raise ConfigError(f'dt = {dt!r} s must be finite and > 0')
        n_sub = max(1, int(round(period / points / dt)))
    step = period / (points * n_sub)
    ff = ConventionalFeedforward(model, settings, step)
    warm = max(0, int(round(warmup_cycles)))
    n_total = (warm + 1) * points * n_sub
    start = warm * points * n_sub
    beta = model.bulk_modulus
    va = model.valve
    vmin_c = VOLUME_FLOOR_FRACTION * cyl.dead_volume_cap
    vmin_r = VOLUME_FLOOR_FRACTION * cyl.dead_volume_rod
    for j in range(n_total):
        t = j * step
        yd, yd1, yd2, yd3 = demand.sample(t)
        record = j >= start and (j - start) % n_sub == 0
        if record:
            # replicate the CFF's discharge estimate (3.2t,u,d) from its pre-step state
            pc0, pr0, dpc0, dpr0 = ff.state
            ext = yd1 >= 0.0
            vc = max(cyl.dead_volume_cap + ac * yd, vmin_c)
            vr = max(cyl.dead_volume_rod - ar * yd, vmin_r)
            q_am = ac * yd1 if ext else -ar * yd1
            q_beta = dpc0 * vc / beta if ext else dpr0 * vr / beta
            qla, qlb = bell_leakage(pc0, pr0, va.bell_leak_amplitude, va.bell_leak_floor, va.bell_leak_width)
            q = q_am + q_beta + qla + qlb
        o = ff.step(yd, yd1, yd2, yd3)
        if record:
            guard = pump_pressure(q, pu.cutin_pressure, pu.nominal_flow, pu.characteristic_flow) < p_floor
            out.append(OperatingPoint(t - start * step, yd, yd1, yd2, yd3, q, o.p_pump, o.p_cap, o.p_rod,
                                      o.v_f, ext, guard))
    return out


def partials(fns: ModelFunctions, op: OperatingPoint, method: str = 'analytic') -> Partials:
    """f_{i,x} at ``op`` by ``method`` 'analytic' or 'numeric' (central differences, :data:`NUMERIC_STEPS`)."""
    if method == 'analytic':
        return fns.partials_analytic(op)
    if method == 'numeric':
        return fns.partials_numeric(op)
    raise ConfigError(f"method = {method!r}; valid choices are ['analytic', 'numeric']")


# ----------------------------------------------------------------------------- coefficients and Routh

def coefficients(p: Partials, kp: float, ki: float) -> tuple[float, float, float, float]:
    """(a2 [1/s], a1 [1/s^2], a0 [1/s^3], a_1 [1/s^4]) of (3.14a) by the closed form of spec 4.2.

    Equivalent to Appendix (A1)-(A9): G carries the non-trivial factor of the Appendix
    denominator D (A9); K_P enters a0 and K_I enters a_1 through B (A3, A4).
    """
    g = p.f1_Q / (1.0 - p.f1_Q * (p.f2_Pp + p.f2_Pc * p.f3_Pp + p.f2_Pr * p.f4_Pp))
    h = p.f5_Pp + p.f5_Pc * p.f3_Pp + p.f5_Pr * p.f4_Pp
    kc = p.f5_Pc + h * g * p.f2_Pc
    kr = p.f5_Pr + h * g * p.f2_Pr
    b = p.f5_V + h * g * p.f2_V
    a2 = -(p.f5_a + kc * p.f3_a + kr * p.f4_a)
    a1 = -(p.f5_v + kc * p.f3_v + kr * p.f4_v)
    a0 = -(p.f5_y + kc * p.f3_y + kr * p.f4_y) + b * kp
    a_1 = b * ki
    return a2, a1, a0, a_1


def routh_column(a2, a1, a0, a_1):
    """Routh entries (r31, r41) of F(s) = s^4 + a2 s^3 + a1 s^2 + a0 s + a_1 (3.14j).

    r31 = a1 - a0/a2 and r41 = a0 - a2 a_1/r31; works elementwise on arrays. Division by
    zero gives inf/nan (counted as a violation by :func:`criterion`).
    """
    a2, a1, a0, a_1 = (np.asarray(x, dtype=float) for x in (a2, a1, a0, a_1))
    with np.errstate(divide='ignore', invalid='ignore'):
        r31 = a1 - a0 / a2
        r41 = a0 - a2 * a_1 / r31
    return r31, r41


def criterion(a2, a1, a0, a_1, r31, r41) -> dict[str, np.ndarray]:
    """Per-condition booleans of (3.15f): a2, a1, a0, a_1 > 0, 0 < r31 < a1, 0 < r41 < a0 (non-finite -> False)."""
    a2, a1, a0, a_1, r31, r41 = (np.asarray(x, dtype=float) for x in (a2, a1, a0, a_1, r31, r41))
    fin = np.isfinite(a2) & np.isfinite(a1) & np.isfinite(a0) & np.isfinite(a_1) & np.isfinite(r31) & np.isfinite(r41)
    with np.errstate(invalid='ignore'):
        c = {'a2 > 0': a2 > 0, 'a1 > 0': a1 > 0, 'a0 > 0': a0 > 0, 'a_1 > 0': a_1 > 0,
             'r31 > 0': r31 > 0, 'r31 < a1': r31 < a1, 'r41 > 0': r41 > 0, 'r41 < a0': r41 < a0}
    return {k: np.asarray(v & fin, dtype=bool) for k, v in c.items()}


# ----------------------------------------------------------------------------- results

class Failure(NamedTuple):
    """A condition of (3.15f) violated over part of the cycle.

    Attributes
    ----------
    condition : str
        The condition that fails, a key of :data:`CONDITIONS` (e.g. 'r31 > 0').
    intervals : list of (float, float)
        Phase intervals (start, end) as fractions 0..1 of the cycle, of the first and the
        last violating sample of each run; start > end means the run wraps through phase 0.
    """

    condition: str
    intervals: list

    @property
    def text(self) -> str:
        """e.g. 'r31 <= 0 over 0.23-0.41 of the cycle'."""
        neg = CONDITIONS.get(self.condition, f'not ({self.condition})')
        if self.intervals == [(0.0, 1.0)]:
            return f'{neg} over the whole cycle'
        parts = [f'{s:.3f}' if s == e else f'{s:.3f}-{e:.3f}' for s, e in self.intervals[:_MAX_TEXT_INTERVALS]]
        more = len(self.intervals) - _MAX_TEXT_INTERVALS
        tail = f' (+{more} more intervals)' if more > 0 else ''
        return f'{neg} over {", ".join(parts)}{tail} of the cycle'

    def __str__(self) -> str:
        return self.text


def _runs(bad: np.ndarray) -> list[tuple[float, float]]:
    """Cyclic runs of True in ``bad`` as phase intervals (i0/N, i1/N); the whole cycle is (0, 1)."""
    n = bad.size
    if not bad.any():
        return []
    if bad.all():
        return [(0.0, 1.0)]
    # rotate so the sequence starts on a good sample; runs then never wrap
    k0 = int(np.argmin(bad))
    idx = (np.arange(n) + k0) % n
    b = bad[idx]
    out = []
    i = 0
    while i < n:
        if b[i]:
            j = i
            while j + 1 < n and b[j + 1]:
                j += 1
            out.append((idx[i] / n, idx[j] / n))
            i = j + 1
        else:
            i += 1
    return sorted(out)


@dataclass
class StabilityResult:
    """Stability coefficients along one demand cycle and the verdict of (3.15f).

    Attributes
    ----------
    controller_type : str
        'osffpi' or 'cffpi'.
    kp, ki : float
        K_P [V/m], K_I [V/(m s)].
    amplitude, frequency : float
        Demand a [m] and f [Hz] (3.12a).
    method : str
        'analytic' or 'numeric' partials.
    t, phase : ndarray
        Sample times within the cycle [s] and t f (0..1).
    a2, a1, a0, a_1 : ndarray
        Coefficients of (3.14a) [1/s, 1/s^2, 1/s^3, 1/s^4].
    r31, r41 : ndarray
        Routh entries (3.14j) [1/s^2, 1/s^3].
    conditions : dict of str -> ndarray of bool
        Each condition of (3.15f) (keys of :data:`CONDITIONS`), True where it holds.
    stable : bool
        All conditions hold at every sample.
    failures : list of Failure
        The violated conditions with their phase intervals.
    op : dict of str -> ndarray
        Operating point along the cycle (fields of :class:`OperatingPoint`).
    partials : dict of str -> ndarray
        The partial derivatives along the cycle (fields of :class:`Partials`).
    friction_dynamics : str
        'full' or 'viscous' (see :func:`model_functions`).
    notes : list of str
        Diagnostics of the operating point: samples where the feedforward's pump-pressure
        guard is active, and tick-to-tick jumps of P_pf above 1 MPa (a non-smooth
        feedforward, e.g. the CFF's discrete Q_beta loop, makes the coefficients there
        describe the feedforward's artefact rather than the actuator).
    """

    controller_type: str
    kp: float
    ki: float
    amplitude: float
    frequency: float
    method: str
    t: np.ndarray
    phase: np.ndarray
    a2: np.ndarray
    a1: np.ndarray
    a0: np.ndarray
    a_1: np.ndarray
    r31: np.ndarray
    r41: np.ndarray
    conditions: dict
    stable: bool
    failures: list
    op: dict = field(default_factory=dict, repr=False)
    partials: dict = field(default_factory=dict, repr=False)
    friction_dynamics: str = 'full'
    notes: list = field(default_factory=list)

    @property
    def points(self) -> int:
        """Samples per cycle."""
        return int(self.t.size)

    def describe(self) -> list[str]:
        """One line per failure (empty when stable)."""
        return [f.text for f in self.failures]


def analyze_cycle(model, settings, controller_type: str, kp: float, ki: float, amplitude: float,
                  frequency: float, points: int = 400, *, method: str = 'analytic',
                  friction_dynamics: str = 'full', warmup_cycles: float = 1.0,
                  dt: float | None = None) -> StabilityResult:
    """Stability coefficients (3.14a), Routh entries (3.14j) and verdict (3.15f) along one demand cycle.

    Parameters
    ----------
    model : HydraulicModel
        The controller's identified set (``rig.controller_model(actuator, controller_type)``).
    settings : ControllerSettings
        Feedforward conventions and guards; ``settings.gains`` is ignored (use ``kp``, ``ki``).
    controller_type : {'osffpi', 'cffpi'}
    kp : float
        K_P [V/m] (180 in the thesis).
    ki : float
        K_I [V/(m s)] (100 in the thesis).
    amplitude : float
        Demand amplitude a [m] (0.02).
    frequency : float
        Demand frequency f [Hz].
    points : int
        Samples per cycle, at phases i/points (default 400).
    method : {'analytic', 'numeric'}
        How the partial derivatives are taken.
    friction_dynamics : {'full', 'viscous'}
        Friction rate in f5, see :func:`model_functions` (matters for CFFPI only).
    warmup_cycles, dt : see :func:`operating_points` (CFF only).

    Returns
    -------
    StabilityResult
    """
    for name, val in (('kp', kp), ('ki', ki), ('amplitude', amplitude)):
        if not (math.isfinite(val) and val >= 0.0):
            raise ConfigError(f'{name} = {val!r} must be finite and >= 0')
    if not (math.isfinite(frequency) and frequency > 0.0):
        raise ConfigError(f'frequency = {frequency!r} Hz must be finite and > 0')
    fns = model_functions(model, controller_type, friction_dynamics)
    ops = operating_points(model, settings, controller_type, amplitude, frequency, points,
                           warmup_cycles=warmup_cycles, dt=dt)
    parts = [partials(fns, op, method) for op in ops]
    coef = np.array([coefficients(p, kp, ki) for p in parts], dtype=float)
    a2, a1, a0, a_1 = coef.T
    r31, r41 = routh_column(a2, a1, a0, a_1)
    cond = criterion(a2, a1, a0, a_1, r31, r41)
    failures = [Failure(k, _runs(~ok)) for k, ok in cond.items() if not ok.all()]
    t = np.array([op.t for op in ops])
    opd = {f: np.array([getattr(op, f) for op in ops]) for f in OperatingPoint._fields}
    pd = {f: np.array([getattr(p, f) for p in parts]) for f in Partials._fields}
    notes = []
    guard = opd['pump_guard']
    if guard.any():
        notes.append(f'feedforward pump-pressure guard active at {int(guard.sum())} of {guard.size} samples')
    jumps = np.abs(np.diff(opd['p_pump'], append=opd['p_pump'][:1]))
    if (jumps > 1e6).any():
        notes.append(f'feedforward P_pf jumps by up to {jumps.max() / 1e6:.3g} MPa between consecutive samples '
                     f'at {int((jumps > 1e6).sum())} of {jumps.size} samples (non-smooth operating point)')
    return StabilityResult(controller_type=controller_type, kp=float(kp), ki=float(ki),
                           amplitude=float(amplitude), frequency=float(frequency), method=method,
                           t=t, phase=t * frequency, a2=a2, a1=a1, a0=a0, a_1=a_1, r31=r31, r41=r41,
                           conditions=cond, stable=not failures, failures=failures, op=opd, partials=pd,
                           friction_dynamics=friction_dynamics, notes=notes)


def sweep(model, settings, controller_type: str, kp: float, ki: float, amplitude: float,
          freqs: Sequence[float], points: int = 400, **kwargs) -> list[StabilityResult]:
    """:func:`analyze_cycle` at each frequency of ``freqs`` [Hz] (thesis: 0.1-3 Hz); ``kwargs`` are passed on."""
    return [analyze_cycle(model, settings, controller_type, kp, ki, amplitude, f, points, **kwargs)
            for f in freqs]


def _num(x: float) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def to_json(result: StabilityResult) -> dict[str, Any]:
    """JSON-ready summary: setup, "stable", "failures" and the min/max of each coefficient (non-finite -> null)."""
    summary = {}
    for name in ('a2', 'a1', 'a0', 'a_1', 'r31', 'r41'):
        arr = getattr(result, name)
        fin = arr[np.isfinite(arr)]
        summary[name] = {'min': _num(fin.min()) if fin.size else None,
                         'max': _num(fin.max()) if fin.size else None,
                         'non_finite': int(arr.size - fin.size)}
    return {
        'controller': result.controller_type, 'kp': result.kp, 'ki': result.ki,
        'amplitude': result.amplitude, 'frequency': result.frequency, 'points': result.points,
        'method': result.method, 'friction_dynamics': result.friction_dynamics, 'stable': bool(result.stable),
        'failures': [{'condition': f.condition, 'intervals': [[float(s), float(e)] for s, e in f.intervals],
                      'text': f.text} for f in result.failures],
        'summary': summary,
        'notes': list(result.notes),
    }


# ----------------------------------------------------------------------------- plots

_LABELS = {'a2': 'a$_2$ [1/s]', 'a1': 'a$_1$ [1/s$^2$]', 'a0': 'a$_0$ [1/s$^3$]', 'a_1': 'a$_{-1}$ [1/s$^4$]',
           'r31': 'r$_{31}$ [1/s$^2$]', 'r41': 'r$_{41}$ [1/s$^3$]'}


def _groups(results: Sequence[StabilityResult]) -> list[tuple[tuple, list[StabilityResult]]]:
    groups: dict[tuple, list[StabilityResult]] = {}
    for r in results:
        groups.setdefault((r.controller_type, r.kp, r.ki), []).append(r)
    return list(groups.items())


def _title(key: tuple) -> str:
    ct, kp, ki = key
    return f'{ct.upper()}  K$_P$={kp:g} V/m, K$_I$={ki:g} V/(m s)'


def _figure(nrows: int, ncols: int):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    fig = Figure(figsize=(4.2 * ncols, 3.0 * nrows), layout='constrained')
    FigureCanvasAgg(fig)
    axes = fig.subplots(nrows, ncols, squeeze=False)
    return fig, axes


def _panel(ax, group: list[StabilityResult], name: str, title: str) -> None:
    for r in sorted(group, key=lambda r: r.frequency):
        ax.plot(r.phase, getattr(r, name), lw=1.0, label=f'{r.frequency:g} Hz')
    ax.axhline(0.0, color='k', lw=0.5)
    ax.set_xlim(0.0, 1.0)
    ax.set_xlabel('phase of cycle t/T')
    ax.set_ylabel(_LABELS[name])
    ax.set_title(title, fontsize=8)
    ax.grid(True, lw=0.3)


def plot_coefficients(results: Sequence[StabilityResult], path) -> str:
    """Coefficients a2, a1, a0, a_1 vs phase of cycle, one line per frequency (cf. thesis Fig. 3.7).

    One row per (controller, K_P, K_I) found in ``results``, one column per coefficient.
    Written with the Agg canvas (no display); returns the path.
    """
    if not results:
        raise ConfigError('plot_coefficients: results is empty')
    groups = _groups(results)
    names = ('a2', 'a1', 'a0', 'a_1')
    fig, axes = _figure(len(groups), len(names))
    for i, (key, grp) in enumerate(groups):
        for j, name in enumerate(names):
            _panel(axes[i][j], grp, name, _title(key))
        axes[i][0].legend(fontsize=7)
    fig.savefig(str(path), dpi=110)
    return str(path)


def plot_routh(results: Sequence[StabilityResult], path) -> str:
    """Routh entries r31 (top row) and r41 (bottom row) vs phase of cycle (cf. thesis Figs. 3.8, 3.9).

    One column per (controller, K_P, K_I) found in ``results`` (e.g. K_P 180 and 5000),
    one line per frequency. Returns the path.
    """
    if not results:
        raise ConfigError('plot_routh: results is empty')
    groups = _groups(results)
    fig, axes = _figure(2, len(groups))
    for j, (key, grp) in enumerate(groups):
        _panel(axes[0][j], grp, 'r31', _title(key))
        _panel(axes[1][j], grp, 'r41', _title(key))
        axes[0][j].legend(fontsize=7)
    fig.savefig(str(path), dpi=110)
    return str(path)
