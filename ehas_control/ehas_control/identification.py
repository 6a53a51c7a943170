"""Offline parameter identification of the feedforward models (thesis sec. 3.5, spec section 3).

The thesis identifies the unknown parameters of each feedforward model by a
real-coded genetic algorithm (RCGA) that fits an open-loop simulation of the
plant model to a recorded PI-only run:

* experiment: PI control only (K_P = 180 V/m, K_I = 100 V/(m s)), demand (3.12a)
  with a = 20 mm, f = 1.5 Hz; logged: the measured piston position y(t) and the
  valve voltage V(t) actually applied;
* simulation: the ch. 2 plant model with a candidate parameter vector p, driven
  open-loop by the recorded V(t);
* cost (3.12d): ``Is = integral_0^{nT} |y_p(t) - y(t)| dt`` over n = 3 cycles [m s];
* decision vectors (3.12b,c): CFF ``(F_s, F_c, v_s, sigma_v, V_0c, V_0r, Q_l0, Q_l1,
  a_l, P_ci, Q_c)``, OSFF ``(F_c, sigma_v, V_0c, V_0r, Q_c, P_ci)``, bounds of
  Tables 3.2/3.3 (:data:`CFF_PARAMETERS`, :data:`OSFF_PARAMETERS`, SI units);
* 50 independent RCGA runs; per-parameter mean and SD% (3.12e-g).

Identification model (what :class:`IdentificationProblem` simulates)
---------------------------------------------------------------------
States ``y, v, P_c, P_r``; input the recorded voltage, clamped to +-V_max and held
over each tick. Everything else as the emulated rig (``ehas_plant.cylinder_plant``)
minus the rig effects the thesis model does not have:

* piston   m v' = P_c A_c - P_r A_r - (k y + F_s0) - F_f                         (2.1b)
* friction OSFF: F_c sgn(v) + sigma_v v (2.2b); CFF: Stribeck (2.2a). Stick [A]: a
  step that reverses v while |net force| <= breakaway (F_c, resp. F_s) ends at
  v = 0, and at v = 0 friction balances the net force up to breakaway (the
  fixed-step form of the rig's Karnopp stick)
* valve    no spool lag, no overlap: opening = V (2.4c-f); leakage OSFF orifice
  (2.3c,d), CFF bell (2.3a,b); physical leakage topology of spec 1.5; the orifice
  root is ``ehas_plant.hydraulics.orifice`` (turbulent, laminar core below
  ``transition_pressure`` [A], a numerical regularisation of sqrt at zero drop)
* chambers (2.4a,b), pressures floored at 0, volumes at 2 % of V_0 (guard); the piston
  (cross-port) leak q_lc = c_lc (P_c - P_r), laminar, out of the cap chamber's rate (2.4a)
  and into the rod chamber's (2.4b) as in the plant (4.7j,k; spec manipulators 3.2). The
  catalogue's c_lc is 0 (Ch. 2/3 neglect it): the term then adds exactly 0.0 and the
  kernel's results are bit-identical to those without it (checked on 36 cost and
  trajectory arrays of both rigs, OSFF and CFF, RK4 and Euler)
* pump     algebraic VD pump (2.5a) coupled with the valve draw (2.5b,c): solved at
  every evaluation (Newton in the flow, warm-started; spec 1.7 option A)
* end stops at 0 and the stroke: inelastic (position clamped, velocity into the
  stop zeroed) [A] -- the rig's stiff spring-damper stop in the rigid limit
* start from rest at y = 0 with force-balanced chambers at the zero-flow pump
  pressure P_p0 of the candidate (spec 1.10, A23)

Integration (a choice, documented): classical RK4 with ``substeps`` steps per
tick (default 1, h = tick = 1 ms); ``method='euler'`` with ``substeps=100`` is the
thesis' ODE1 at 1e-5 s. Measured on the 1.5 Hz identification recordings of the
``single_cylinder_model`` and ``single_cylinder`` rigs, 40 random candidates in
the Table 3.2/3.3 bounds each: RK4 at 1 ms gives the Is of Euler at 1e-5 s to
< 0.3 % (test ``test_integrator_matches_thesis_euler`` asserts < 1 %). At the true
parameters of the model rig, where Is sits at the quantisation floor, it is 4 %
(1.9e-7 m s, a mean 0.1 um) above Euler's, because the stick at a velocity
reversal starts on the 1 ms grid (<= 9 um for a few ms); ``substeps=2`` gives
1.4 %. The local optimum of Is from the truth moves by < 1.2 % in every parameter
between h = 1 ms and h = 0.1 ms. RK4 is stable at 1 ms because the hydraulic mode
(~2200 rad/s) gives |h lambda| ~ 2.2 < 2.8, its imaginary-axis limit. Cost:
~0.5-1 ms of one core per candidate and recording (2000 ticks).

Time alignment: ``voltage[k]`` is held over [t_k, t_k+1) and ``y[k]`` is measured at
t_k before it is applied (the order of the simulator's tick and of the graph), so
``Is = dt * sum_k |y_model(t_k) - y[k]|`` (rectangle rule over n T / dt ticks).
A candidate whose simulation goes non-finite, or that holds a non-finite or
non-physical value (non-positive volume, pump parameter, mass...), costs ``inf``.

RCGA (``GASettings``; thesis sec. 3.5, spec RCGA table; [A] where not stated)
------------------------------------------------------------------------------
* population 10, generation 1 drawn uniformly in [p_l, p_u];
* roulette-wheel selection with replacement; the fitness rises as Is falls. Default
  map [A]: linear rank, N for the lowest Is down to 1 for the highest (0 for inf).
  The alternative ``fitness='inverse'`` uses 1/Is (scaled by the population
  minimum; ``fitness_exponent`` k gives Is^-k). 1/Is is scale-dependent: late in a
  run, and on real data whose Is floor is high (Fig. 3.5: 0.010-0.014 m s), the
  costs of a population differ by < 2x and 1/Is selects almost uniformly; on the
  model rig 50 runs with 1/Is ended with a median Is 1.6x that of the rank map;
* the 10 selected are shuffled into 5 pairs; a pair is crossed when a uniform
  random number exceeds 0.6 (probability 0.4) by BLX-alpha, alpha = 0.5: each
  parameter's interval [min, max] of the parents is widened on both sides by
  alpha (max - min), clipped to the bounds, and each of the two offspring draws
  every parameter uniformly in it; uncrossed pairs pass as copies;
* non-uniform (Michalewicz) mutation of every gene with probability
  p_m(g) = p_m0 (1 - g/G) + p_m1 g/G [A: p_m0 = 0.5, p_m1 = 0.1]; the mutated gene
  moves towards an (equally likely) bound by Delta(g, d) = d (1 - r^((1 - g/G)^b)),
  d the distance to that bound, r ~ U(0,1), b = 4 [A]: probability and step both
  decay over the generations g = 1..G (G = max_generations);
* elitism [A]: if no offspring beats the best candidate so far, it replaces the
  worst offspring (so the minimum Is per generation never rises);
* stop when the minimum Is improved by at most ``tolerance + rel_tolerance * Is``
  over the last ``window`` generations [A: 1e-9 m s absolute + 1e-3 relative, 20
  generations; spec's 1e-6 m s absolute stops runs at Is ~ 1e-5 m s far too early
  on a clean recording], or after ``max_generations`` [A: 100, Fig. 3.5's axis];
* copies (uncrossed, unmutated offspring and the elite) keep their known cost and
  are not simulated again (deterministic model: same vector, same Is).

:func:`identify` runs the independent GAs in lockstep and simulates the
populations of all active runs in ONE batched, numba-parallel call per generation
(50 runs x 10 candidates); each run has its own random stream
(``SeedSequence(seed).spawn(runs)``) and its result is identical to
``run_ga(problem, seed=that_child)`` alone. Statistics (3.12f,g): mean
``p_e = sum p_ei / R`` and ``SD% = 100 sqrt(sum (p_ei - p_e)^2 / R) / p_e``
(population SD, divisor R, as printed).

Held-out prediction and bias (issue 4; docs/identification.md)
---------------------------------------------------------------
:func:`predict` replays a recording's voltage open loop into a model (the
identification kernel above, from rest) and scores the predicted y against the
recorded y by Is (3.12d) and by the IAE (3.17a) of the prediction error,
``int |y_model - y| dt / (a n T)``, a the recording's demand amplitude (the
normalisation of ``ehas_bringup.indices``). :func:`reference_models` gives what the
identified model is compared with: the catalogue model (the rig file's Table 3.2/3.3
means), the identification model with the rig's true values, and the rig's own
plant model (its friction/leakage laws, without the rig effects the kernel lacks).
:func:`bias_report` gives per parameter the bias of the mean (3.12f) from the rig's
true value, in SDs (3.12g) and the bound the mean sits at (:func:`bound_hits`: within
1 % of the bound range).

Re-identification for condition monitoring (thesis sec. 4.6 step 2; docs/identification.md)
------------------------------------------------------------------------------------------
:func:`condition_parameters` is the condition decision set c_vA (c_vB tied 2:1), c_lA (c_lB
tied 2:1), c_lc, F_c, sigma_v over :class:`ConditionBounds` [A]; every other value stays at a
base model (a baseline identification or the catalogue). :func:`identify` (RCGA) or
:func:`identify_de_runs` (DE) on a baseline and on a later recording with the same seeds and
settings; :func:`condition_changes` gives the change of every mean, whether it exceeds the
runs' spread and the minimum change (:class:`ConditionThresholds` [A]), and the thesis'
reading (:data:`CONDITION_READINGS`); friction is read through F_m = F_c + sigma_v v_m
(:func:`friction_speed`). :func:`aged_decision_values` gives a rig's true values under its
ageing profile.

No rclpy. SI units throughout; Tables 3.2/3.3 print V_0 in 1e-4 m^3, Q_c in
1e-4 m^3/s, Q_l in 1e-6 m^3/s, v_s in mm/s and P_ci in MPa (``table_scale``).
"""
from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from numba import njit, prange

from ehas_plant.hydraulics import bell_leakage, orifice, orifice_and_slope, stribeck_friction
from ehas_plant.params import HydraulicModel

__all__ = ['DecisionParameter', 'OSFF_PARAMETERS', 'CFF_PARAMETERS', 'DECISION_VECTORS', 'IdentificationProblem',
           'make_problem', 'problem_from_run', 'GASettings', 'GAResult', 'IdentificationResult', 'DEResult',
           'run_ga', 'identify', 'identify_de', 'identify_de_runs', 'plot_convergence', 'roulette_select',
           'blx_interval', 'blx_alpha', 'mutation_probability', 'nonuniform_mutation', 'fitness_from_cost',
           'decision_values', 'bound_hits', 'bias_report', 'format_bias_table', 'Prediction', 'predict',
           'prediction_labels', 'reference_models', 'validate', 'format_predictions', 'plot_prediction',
           'ConditionBounds', 'CONDITION_BOUNDS', 'CONDITION_READINGS', 'condition_parameters', 'condition_problem',
           'aged_model', 'aged_decision_values', 'ConditionThresholds', 'CONDITION_THRESHOLDS', 'friction_speed',
           'condition_changes', 'condition_findings', 'format_condition_table']


# ----------------------------------------------------------------------------- decision vectors

@dataclass(frozen=True)
class DecisionParameter:
    """One unknown parameter of a decision vector (3.12b,c) with its Table 3.2/3.3 row (SI units).

    ``path`` is the dotted field of :class:`~ehas_plant.params.HydraulicModel`
    (``'friction.coulomb'``). ``table_scale`` converts to the table's printed unit:
    printed = SI / table_scale. ``tied``: further fields that follow this one in the
    base model's ratio (e.g. c_lB = c_lA c_lB0 / c_lA0, keeping the catalogue's 2:1 (A6)):
    one decision variable moves them together. The condition set (:func:`condition_parameters`)
    has no thesis values: its ``thesis_*`` fields are NaN.
    """

    name: str
    path: str
    lower: float
    upper: float
    unit: str
    table_unit: str
    table_scale: float
    thesis_mean: float
    thesis_sd: float
    thesis_sd_percent: float
    tied: tuple[str, ...] = ()


def _dp(name, path, lo, hi, unit, tunit, scale, mean, sd, sdp) -> DecisionParameter:
    return DecisionParameter(name, path, lo * scale, hi * scale, unit, tunit, scale, mean * scale, sd * scale, sdp)


#: OSFF decision vector (3.12c) with the bounds, converged means and SDs of Table 3.3.
OSFF_PARAMETERS: tuple[DecisionParameter, ...] = (
    _dp('Fc', 'friction.coulomb', 45.0, 60.0, 'N', 'N', 1.0, 53.1, 2.75, 5.14),
    _dp('sigma_v', 'friction.viscous', 400.0, 550.0, 'N s/m', 'N s/m', 1.0, 461.6, 14.77, 3.2),
    _dp('V0c', 'cylinder.dead_volume_cap', 3.0, 3.5, 'm^3', '1e-4 m^3', 1e-4, 3.30, 0.115, 3.68),
    _dp('V0r', 'cylinder.dead_volume_rod', 2.8, 3.2, 'm^3', '1e-4 m^3', 1e-4, 3.05, 0.163, 5.25),
    _dp('Qc', 'pump.characteristic_flow', 1.25, 3.45, 'm^3/s', '1e-4 m^3/s', 1e-4, 1.7, 0.172, 8.6),
    _dp('Pci', 'pump.cutin_pressure', 12.0, 13.0, 'Pa', 'MPa', 1e6, 12.8, 0.132, 1.03),
)

#: CFF decision vector (3.12b) with the bounds, converged means and SDs of Table 3.2.
CFF_PARAMETERS: tuple[DecisionParameter, ...] = (
    _dp('Fs', 'friction.static', 70.0, 90.0, 'N', 'N', 1.0, 85.0, 2.85, 3.35),
    _dp('Fc', 'friction.coulomb', 45.0, 60.0, 'N', 'N', 1.0, 55.0, 2.92, 4.69),
    _dp('vs', 'friction.stribeck_velocity', 1.0, 7.0, 'm/s', 'mm/s', 1e-3, 5.17, 0.453, 8.31),
    _dp('sigma_v', 'friction.viscous', 400.0, 550.0, 'N s/m', 'N s/m', 1.0, 482.0, 13.17, 2.73),
    _dp('V0c', 'cylinder.dead_volume_cap', 3.0, 3.5, 'm^3', '1e-4 m^3', 1e-4, 3.40, 0.2437, 7.17),
    _dp('V0r', 'cylinder.dead_volume_rod', 2.8, 3.2, 'm^3', '1e-4 m^3', 1e-4, 3.10, 0.1382, 4.45),
    _dp('Ql0', 'valve.bell_leak_amplitude', 2.5, 4.17, 'm^3/s', '1e-6 m^3/s', 1e-6, 3.72, 0.16, 4.30),
    _dp('Ql1', 'valve.bell_leak_floor', 0.415, 1.25, 'm^3/s', '1e-6 m^3/s', 1e-6, 1.15, 0.00296, 0.257),
    _dp('a_l', 'valve.bell_leak_width', 0.0008, 0.0020, '1', '1', 1.0, 0.0015, 0.00023, 15.33),
    _dp('Pci', 'pump.cutin_pressure', 12.0, 13.0, 'Pa', 'MPa', 1e6, 12.77, 0.153, 1.19),
    _dp('Qc', 'pump.characteristic_flow', 1.25, 3.45, 'm^3/s', '1e-4 m^3/s', 1e-4, 2.50, 0.167, 6.68),
)

DECISION_VECTORS: dict[str, tuple[DecisionParameter, ...]] = {'osff': OSFF_PARAMETERS, 'cff': CFF_PARAMETERS}


# ----------------------------------------------------------------------------- model kernel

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

_JIT = {'cache': True, 'nogil': True, 'error_model': 'numpy'}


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


@njit(**_JIT)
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


@njit(**_JIT)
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


@njit(**_JIT)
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


@njit(**_JIT)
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


@njit(cache=True, parallel=True, error_model='numpy')
def _batch_cost(P: np.ndarray, volts: np.ndarray, ymeas: np.ndarray, dt: float, nsub: int,
                euler: bool) -> np.ndarray:
    """Is of every row of ``P`` (numba-parallel over the candidates)."""
    m = P.shape[0]
    out = np.empty(m)
    for j in prange(m):
        out[j] = _simulate(P[j], volts, ymeas, dt, nsub, euler, np.empty((0, 6)))
    return out


# ----------------------------------------------------------------------------- problem

@dataclass(frozen=True, eq=False)
class IdentificationProblem:
    """The identification problem: a recording, a model structure and a decision vector.

    Build with :func:`problem_from_run` (from a simulator RunData) or
    :func:`make_problem` (from plain arrays, e.g. an MCAP recording).

    Attributes
    ----------
    kind : 'osff' | 'cff' (or a custom label)
    base_model : HydraulicModel giving the known values (Table 3.1) and the model
        structure (friction_model, leakage_model); decision values are overwritten.
    parameters : the decision vector (DecisionParameter rows, with bounds).
    voltage, y_measured : per-tick applied voltage [V] and measured position [m].
    dt : tick [s]. substeps : integration steps per tick. method : 'rk4' (default) or 'euler'
        (explicit Euler, the thesis' ODE1; use substeps=100 for its 1e-5 s step).
    transition_pressure : laminar core of the orifice root [Pa].
    """

    kind: str
    base_model: HydraulicModel
    parameters: tuple[DecisionParameter, ...]
    voltage: np.ndarray
    y_measured: np.ndarray
    dt: float
    substeps: int = 1
    transition_pressure: float = 1.0e5
    method: str = 'rk4'
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        v = np.ascontiguousarray(self.voltage, dtype=np.float64)
        y = np.ascontiguousarray(self.y_measured, dtype=np.float64)
        if v.ndim != 1 or v.shape != y.shape or v.size < 2:
            raise ValueError(f'voltage and y_measured must be 1-D of the same length >= 2, got {v.shape}, {y.shape}')
        if not (np.all(np.isfinite(v)) and np.all(np.isfinite(y))):
            raise ValueError('the recording (voltage, y_measured) holds non-finite samples')
        if not (self.dt > 0.0 and math.isfinite(self.dt)):
            raise ValueError(f'dt = {self.dt!r} s must be positive')
        if int(self.substeps) < 1:
            raise ValueError(f'substeps = {self.substeps!r} must be >= 1')
        if not self.transition_pressure > 0.0:
            raise ValueError('transition_pressure must be positive')
        if self.method not in ('rk4', 'euler'):
            raise ValueError(f'method {self.method!r}: valid are rk4, euler')
        if not self.parameters:
            raise ValueError('empty decision vector')
        for prm in self.parameters:
            if prm.path not in _PATH_COLUMN:
                raise ValueError(f'decision parameter {prm.name!r}: {prm.path!r} is not an identifiable field; '
                                 f'valid are {sorted(_PATH_COLUMN)}')
            if not prm.lower < prm.upper:
                raise ValueError(f'decision parameter {prm.name!r}: lower {prm.lower} must be below upper {prm.upper}')
            for tp in prm.tied:
                if tp not in _PATH_COLUMN:
                    raise ValueError(f'decision parameter {prm.name!r}: tied field {tp!r} is not an identifiable '
                                     f'field; valid are {sorted(_PATH_COLUMN)}')
        paths = [prm.path for prm in self.parameters] + [tp for prm in self.parameters for tp in prm.tied]
        if len(set(paths)) != len(paths):
            raise ValueError(f'a field is set twice by the decision vector (paths and tied fields): {paths}')
        v.setflags(write=False)
        y.setflags(write=False)
        object.__setattr__(self, 'voltage', v)
        object.__setattr__(self, 'y_measured', y)
        object.__setattr__(self, 'substeps', int(self.substeps))
        object.__setattr__(self, '_base', _pack_model(self.base_model, self.transition_pressure))
        object.__setattr__(self, '_cols', np.array([_PATH_COLUMN[prm.path] for prm in self.parameters]))
        base = self._base                                                        # type: ignore[attr-defined]
        ties = []
        for i, prm in enumerate(self.parameters):
            for tp in prm.tied:
                ref = base[_PATH_COLUMN[prm.path]]
                if not ref > 0.0:
                    raise ValueError(f'decision parameter {prm.name!r}: its base value {ref!r} must be positive '
                                     f'to tie {tp!r} to it by ratio')
                ties.append((i, _PATH_COLUMN[tp], base[_PATH_COLUMN[tp]] / ref))
        object.__setattr__(self, '_ties', tuple(ties))

    # -- shape
    @property
    def names(self) -> tuple[str, ...]:
        return tuple(prm.name for prm in self.parameters)

    @property
    def lower(self) -> np.ndarray:
        return np.array([prm.lower for prm in self.parameters])

    @property
    def upper(self) -> np.ndarray:
        return np.array([prm.upper for prm in self.parameters])

    @property
    def dimension(self) -> int:
        return len(self.parameters)

    @property
    def duration(self) -> float:
        """Scored duration n T [s]."""
        return self.dt * len(self.voltage)

    @property
    def quantisation_floor(self) -> float:
        """Is of a perfect model when y is the LVDT reading after a 16-bit +-10 V A/D [m s] (estimate):
        dt * n * LSB/4 with LSB = 20 V / 2^16 over 47.5 V/m (the mean |error| of uniform rounding)."""
        lsb = (20.0 / 65536.0) * 0.200 / 9.5
        return self.duration * lsb / 4.0

    # -- candidates
    def packed(self, X: np.ndarray) -> np.ndarray:
        """Packed model vectors (one row per candidate row of X)."""
        X = np.atleast_2d(np.asarray(X, dtype=np.float64))
        if X.shape[1] != self.dimension:
            raise ValueError(f'candidates must have {self.dimension} columns ({self.names}), got {X.shape}')
        P = np.repeat(self._base[None, :], X.shape[0], axis=0)   # type: ignore[attr-defined]
        P[:, self._cols] = X                                      # type: ignore[attr-defined]
        for i, col, ratio in self._ties:                          # type: ignore[attr-defined]
            P[:, col] = X[:, i] * ratio
        return _finish(P)

    def model_for(self, x: Sequence[float]) -> HydraulicModel:
        """The candidate as a HydraulicModel (dataclasses.replace of the base model)."""
        x = np.asarray(x, dtype=np.float64).ravel()
        if x.size != self.dimension:
            raise ValueError(f'expected {self.dimension} values ({self.names}), got {x.size}')
        groups: dict[str, dict[str, float]] = {}
        top: dict[str, float] = {}
        cols = {c: path for path, c in _PATH_COLUMN.items()}
        settings = [(prm.path, float(val)) for prm, val in zip(self.parameters, x)]
        settings += [(cols[col], float(x[i] * ratio)) for i, col, ratio in self._ties]   # type: ignore[attr-defined]
        for path, val in settings:
            if '.' in path:
                g, f = path.split('.')
                groups.setdefault(g, {})[f] = val
            else:
                top[path] = val
        m = self.base_model
        kw: dict[str, Any] = {g: replace(getattr(m, g), **fs) for g, fs in groups.items()}
        kw.update(top)
        return replace(m, **kw)

    def _valid_rows(self, P: np.ndarray) -> np.ndarray:
        with np.errstate(invalid='ignore'):
            ok = np.all(np.isfinite(P), axis=1)
            ok &= np.all(P[:, _POSITIVE] > 0.0, axis=1)
            ok &= np.all(P[:, _NONNEGATIVE] >= 0.0, axis=1)
            ok &= P[:, _QMAX] > 0.0
            ok &= P[:, _PP0] > 0.0
        return ok

    def cost(self, X: np.ndarray) -> np.ndarray:
        """Is (3.12d) [m s] of every candidate row of X (n_candidates, dimension); inf, never NaN, for a
        non-finite/non-physical candidate or a simulation that went non-finite."""
        P = self.packed(X)
        out = np.full(P.shape[0], np.inf)
        ok = self._valid_rows(P)
        if np.any(ok):
            c = _batch_cost(np.ascontiguousarray(P[ok]), self.voltage, self.y_measured, self.dt, self.substeps,
                            self.method == 'euler')
            c[~np.isfinite(c)] = np.inf
            out[ok] = c
        return out

    def cost_of_model(self, model: HydraulicModel) -> float:
        """Is of a whole HydraulicModel (e.g. the rig's true plant) on this recording."""
        P = _finish(_pack_model(model, self.transition_pressure)[None, :])
        if not self._valid_rows(P)[0]:
            return math.inf
        c = float(_batch_cost(P, self.voltage, self.y_measured, self.dt, self.substeps,
                            self.method == 'euler')[0])
        return c if math.isfinite(c) else math.inf

    def simulate(self, x: Sequence[float] | HydraulicModel) -> dict[str, np.ndarray]:
        """Open-loop response of one candidate (or model) per tick: t, y, v, p_cap, p_rod, p_pump, q_pump, Is."""
        if isinstance(x, HydraulicModel):
            P = _finish(_pack_model(x, self.transition_pressure)[None, :])
        else:
            P = self.packed(np.asarray(x, dtype=np.float64)[None, :])
        traj = np.full((len(self.voltage), 6), np.nan)
        c = _simulate(P[0], self.voltage, self.y_measured, self.dt, self.substeps, self.method == 'euler', traj)
        cols = ('y', 'v', 'p_cap', 'p_rod', 'p_pump', 'q_pump')
        out = {'t': np.arange(len(self.voltage)) * self.dt}
        out.update({k: traj[:, i].copy() for i, k in enumerate(cols)})
        out['Is'] = np.array(c if math.isfinite(c) else math.inf)
        return out


def make_problem(base_model: HydraulicModel, t: np.ndarray, voltage: np.ndarray, y: np.ndarray, *,
                 kind: str = 'osff', parameters: Sequence[DecisionParameter] | None = None,
                 duration: float | None = None, substeps: int = 1, transition_pressure: float = 1.0e5,
                 method: str = 'rk4', meta: dict[str, Any] | None = None) -> IdentificationProblem:
    """Identification problem from plain per-tick arrays (e.g. read from an MCAP recording).

    ``t`` uniform tick times starting at the run's start from rest at y = 0;
    ``voltage[k]`` the coil voltage applied over [t_k, t_k+1) and ``y[k]`` the position
    measured at t_k. ``duration`` (s) keeps the first round(duration/dt) ticks
    (default: all). ``parameters`` defaults to the decision vector of ``kind``.
    """
    t = np.asarray(t, dtype=np.float64)
    if t.ndim != 1 or t.size < 2:
        raise ValueError('t must be 1-D with at least 2 samples')
    steps = np.diff(t)
    dt = float(np.median(steps))
    if not dt > 0.0 or np.max(np.abs(steps - dt)) > 1e-6 * dt + 1e-12:
        raise ValueError('t must be uniformly spaced (one sample per tick)')
    n = t.size
    if duration is not None:
        n = int(round(duration / dt))
        if n > t.size or n < 2:
            raise ValueError(f'the recording has {t.size} ticks ({t.size * dt:g} s); {duration:g} s requested')
    if parameters is None:
        if kind not in DECISION_VECTORS:
            raise ValueError(f'kind {kind!r}: valid are {sorted(DECISION_VECTORS)} (or pass parameters=)')
        parameters = DECISION_VECTORS[kind]
    return IdentificationProblem(kind=kind, base_model=base_model, parameters=tuple(parameters),
                                 voltage=np.asarray(voltage, dtype=np.float64)[:n],
                                 y_measured=np.asarray(y, dtype=np.float64)[:n], dt=dt, substeps=substeps,
                                 transition_pressure=transition_pressure, method=method, meta=dict(meta or {}))


def problem_from_run(rig, run, model: str = 'osff', cycles: float = 3, *, actuator: int = 0,
                     substeps: int = 1, transition_pressure: float = 1.0e5, method: str = 'rk4',
                     parameters: Sequence[DecisionParameter] | None = None) -> IdentificationProblem:
    """Identification problem from a simulator :class:`~ehas_bringup.simulator.RunData` (columns t, coil, y).

    ``model`` selects the identified set of the rig (``actuator.models[model]``) that
    gives the known parameters and the structure, and the decision vector
    (3.12b,c); ``cycles`` of the rig's demand frequency are scored (n = 3).
    """
    if model not in DECISION_VECTORS and parameters is None:
        raise ValueError(f'model {model!r}: valid are {sorted(DECISION_VECTORS)}')
    if rig.pump_mode != 'vd':
        raise ValueError(f'rig {rig.name!r} runs its pump in {rig.pump_mode!r} mode; the identification model '
                         f'is the VD pump (2.5a) (P_ci and Q_c are identified)')
    act = rig.actuators[actuator]
    if model not in act.models:
        raise ValueError(f'rig {rig.name!r} has no identified set {model!r} (has {sorted(act.models)})')
    duration = cycles / rig.demand.frequency
    meta = {'rig': rig.name, 'frequency_hz': rig.demand.frequency, 'cycles': cycles,
            'controller': rig.controller.type}
    return make_problem(act.models[model], run['t'], run['coil'], run['y'], kind=model, parameters=parameters,
                        duration=duration, substeps=substeps, transition_pressure=transition_pressure,
                        method=method, meta=meta)


# ----------------------------------------------------------------------------- GA operators

def fitness_from_cost(cost: np.ndarray, kind: str = 'inverse', exponent: float = 1.0) -> np.ndarray:
    """Roulette fitness, rising as Is falls: ``'inverse'`` (Is_min/Is)^exponent (1/Is up to a factor
    for exponent 1; inf -> 0), or ``'rank'`` (N..1 by Is, inf -> 0)."""
    cost = np.asarray(cost, dtype=np.float64)
    if kind == 'inverse':
        fin = np.isfinite(cost)
        if not np.any(fin):
            return np.zeros(cost.size)
        ref = max(float(np.min(cost[fin])), 1e-300)
        with np.errstate(divide='ignore', over='ignore'):
            f = np.where(fin, (ref / np.maximum(cost, 1e-300)) ** exponent, 0.0)
        return f
    if kind == 'rank':
        order = np.argsort(np.where(np.isfinite(cost), cost, np.inf), kind='stable')
        f = np.empty(cost.size)
        f[order] = np.arange(cost.size, 0, -1, dtype=np.float64)
        f[~np.isfinite(cost)] = 0.0
        return f
    raise ValueError(f'fitness {kind!r}: valid are inverse, rank')


def roulette_select(fitness: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` indices drawn with replacement with probability proportional to ``fitness`` (all zero: uniform)."""
    f = np.asarray(fitness, dtype=np.float64)
    total = f.sum()
    if not (total > 0.0 and math.isfinite(total)):
        return rng.integers(0, f.size, size=n)
    cum = np.cumsum(f / total)
    cum[-1] = 1.0
    return np.minimum(np.searchsorted(cum, rng.random(n), side='right'), f.size - 1)


def blx_interval(a: np.ndarray, b: np.ndarray, lower: np.ndarray, upper: np.ndarray,
                 alpha: float = 0.5) -> tuple[np.ndarray, np.ndarray]:
    """BLX-alpha sampling interval: [min - alpha I, max + alpha I], I = |a - b|, clipped to the bounds."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    lo = np.minimum(a, b)
    hi = np.maximum(a, b)
    span = hi - lo
    return np.maximum(lo - alpha * span, lower), np.minimum(hi + alpha * span, upper)


def blx_alpha(a: np.ndarray, b: np.ndarray, lower: np.ndarray, upper: np.ndarray, alpha: float,
              rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Two BLX-alpha offspring of parents a, b: every parameter drawn uniformly in :func:`blx_interval`."""
    lo, hi = blx_interval(a, b, lower, upper, alpha)
    u = rng.random((2, lo.size))
    c = lo + u * (hi - lo)
    return c[0], c[1]


def mutation_probability(generation: int, max_generations: int, initial: float = 0.2,
                         final: float = 0.02) -> float:
    """Per-gene mutation probability, linear from ``initial`` (g = 0) to ``final`` (g = G) [A]."""
    frac = min(max(generation / max_generations, 0.0), 1.0)
    return initial * (1.0 - frac) + final * frac


def nonuniform_mutation(x: np.ndarray, lower: np.ndarray, upper: np.ndarray, generation: int,
                        max_generations: int, probability: float, shape: float,
                        rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Michalewicz non-uniform mutation of the rows of ``x``; returns (mutated copy, mask of mutated genes).

    A gene mutates with ``probability``; it moves towards the upper or the lower
    bound (equally likely) by Delta = d (1 - r^((1 - g/G)^b)), d the distance to that
    bound, r ~ U(0, 1): large steps early, steps shrinking to 0 as g -> G.
    """
    x = np.array(x, dtype=np.float64, copy=True)
    mask = rng.random(x.shape) < probability
    up = rng.random(x.shape) < 0.5
    r = rng.random(x.shape)
    frac = min(max(generation / max_generations, 0.0), 1.0)
    factor = 1.0 - r ** ((1.0 - frac) ** shape)
    lower = np.broadcast_to(lower, x.shape)
    upper = np.broadcast_to(upper, x.shape)
    moved = np.where(up, x + (upper - x) * factor, x - (x - lower) * factor)
    x = np.where(mask, np.clip(moved, lower, upper), x)
    return x, mask


# ----------------------------------------------------------------------------- GA

@dataclass(frozen=True)
class GASettings:
    """RCGA settings (thesis sec. 3.5; [A] marks values the thesis does not give)."""

    population: int = 10                 # [T]
    alpha: float = 0.5                   # BLX-alpha [T]
    crossover_threshold: float = 0.6     # pair crossed if U(0,1) > 0.6 [T-R]
    mutation_initial: float = 0.5        # per-gene mutation probability at g = 0 [A]
    mutation_final: float = 0.1          # ... at g = max_generations [A]
    mutation_shape: float = 4.0          # Michalewicz b [A]
    max_generations: int = 100           # [A] (Fig. 3.5 axis ~100)
    window: int = 20                     # termination window, generations [A]
    tolerance: float = 1e-9              # eps, absolute [m s] [A]
    rel_tolerance: float = 1e-3          # eps, relative to the current minimum Is [A]
    elitism: bool = True                 # [A]
    fitness: str = 'rank'                # roulette fitness map: 'rank' (N..1) or 'inverse' (Is^-k) [A]
    fitness_exponent: float = 1.0        # 'inverse': fitness = Is^-exponent [A]

    def __post_init__(self) -> None:
        if self.population < 2 or self.population % 2:
            raise ValueError('population must be an even number >= 2 (pairs)')
        if self.max_generations < 1 or self.window < 1:
            raise ValueError('max_generations and window must be >= 1')
        if self.fitness not in ('inverse', 'rank'):
            raise ValueError(f'fitness {self.fitness!r}: valid are inverse, rank')


@dataclass(frozen=True)
class GAResult:
    """One RCGA run: best vector (SI), its Is [m s], and the minimum Is of every generation (0..g)."""

    best: np.ndarray
    best_cost: float
    history: np.ndarray
    generations: int
    evaluations: int
    converged: bool


class _Run:
    """State of one RCGA run (its own random stream)."""

    def __init__(self, problem: IdentificationProblem, settings: GASettings, seed: Any) -> None:
        self.s = settings
        self.lo = problem.lower
        self.hi = problem.upper
        self.rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
        n, d = settings.population, problem.dimension
        self.pop = self.lo + self.rng.random((n, d)) * (self.hi - self.lo)
        self.cost = np.full(n, np.nan)
        self.pending = np.ones(n, dtype=bool)
        self.generation = 0
        self.history: list[float] = []
        self.best = self.pop[0].copy()
        self.best_cost = math.inf
        self.evaluations = 0
        self.done = False
        self.converged = False

    def breed(self) -> None:
        s, rng = self.s, self.rng
        self.generation += 1
        n = s.population
        fit = fitness_from_cost(self.cost, s.fitness, s.fitness_exponent)
        idx = roulette_select(fit, n, rng)
        idx = idx[rng.permutation(n)]                   # 5 random pairs of the selected
        kids = self.pop[idx].copy()
        kid_cost = self.cost[idx].copy()
        for k in range(0, n, 2):
            if rng.random() > s.crossover_threshold:
                kids[k], kids[k + 1] = blx_alpha(kids[k], kids[k + 1], self.lo, self.hi, s.alpha, rng)
                kid_cost[k] = kid_cost[k + 1] = np.nan
        pm = mutation_probability(self.generation, s.max_generations, s.mutation_initial, s.mutation_final)
        kids, mask = nonuniform_mutation(kids, self.lo, self.hi, self.generation, s.max_generations, pm,
                                         s.mutation_shape, rng)
        kid_cost[np.any(mask, axis=1)] = np.nan
        self.pop = kids
        self.cost = kid_cost
        self.pending = np.isnan(kid_cost)

    def accept(self) -> None:
        """After evaluation: elitism, history, termination."""
        s = self.s
        i = int(np.argmin(self.cost))
        if self.cost[i] < self.best_cost:
            self.best_cost = float(self.cost[i])
            self.best = self.pop[i].copy()
        elif s.elitism and self.cost[i] > self.best_cost:
            worst = int(np.argmax(np.where(np.isfinite(self.cost), self.cost, np.inf)))
            self.pop[worst] = self.best
            self.cost[worst] = self.best_cost
        self.history.append(float(np.min(self.cost)))
        g = self.generation
        if g >= s.window:
            old = self.history[g - s.window]
            now = self.history[g]
            if math.isfinite(now) and old - now <= s.tolerance + s.rel_tolerance * now:
                self.done = self.converged = True
        if g >= s.max_generations:
            self.done = True

    def result(self) -> GAResult:
        return GAResult(best=self.best.copy(), best_cost=self.best_cost, history=np.array(self.history),
                        generations=self.generation, evaluations=self.evaluations, converged=self.converged)


def _evaluate(problem: IdentificationProblem, runs: Sequence[_Run]) -> int:
    """Simulate the pending candidates of all ``runs`` in one batched call; return their number."""
    blocks = [r.pop[r.pending] for r in runs]
    sizes = [b.shape[0] for b in blocks]
    total = sum(sizes)
    if total:
        costs = problem.cost(np.concatenate(blocks, axis=0))
        start = 0
        for r, m in zip(runs, sizes):
            r.cost[r.pending] = costs[start:start + m]
            r.evaluations += m
            start += m
    for r in runs:
        r.pending[:] = False
    return total


def _run_lockstep(problem: IdentificationProblem, runs: list[_Run],
                  progress: Callable[[int, int, np.ndarray], Any] | None) -> int:
    evaluations = _evaluate(problem, runs)
    for r in runs:
        r.accept()
    gen = 0
    while True:
        active = [r for r in runs if not r.done]
        if progress is not None:
            progress(gen, len(active), np.array([r.best_cost for r in runs]))
        if not active:
            return evaluations
        for r in active:
            r.breed()
        evaluations += _evaluate(problem, active)
        for r in active:
            r.accept()
        gen += 1


def run_ga(problem: IdentificationProblem, seed: Any = 0, settings: GASettings | None = None) -> GAResult:
    """One RCGA run. ``seed``: int, SeedSequence or Generator (its stream is the run's only randomness)."""
    run = _Run(problem, settings or GASettings(), seed)
    _run_lockstep(problem, [run], None)
    return run.result()


@dataclass(frozen=True)
class IdentificationResult:
    """R independent RCGA runs and their statistics (3.12e-g), SI units.

    ``history[i, g]``: minimum Is of run i at generation g (a run that stopped
    early is padded with its final value); ``convergence``: the minimum over the
    runs per generation. ``sd`` is the population SD (divisor R) and
    ``sd_percent = 100 sd / |mean|`` as printed in Tables 3.2/3.3.
    """

    kind: str
    parameters: tuple[DecisionParameter, ...]
    estimates: np.ndarray
    costs: np.ndarray
    history: np.ndarray
    generations: np.ndarray
    evaluations: int
    wall_time: float
    runs: tuple[GAResult, ...]
    seed: Any

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(p.name for p in self.parameters)

    @property
    def lower(self) -> np.ndarray:
        return np.array([p.lower for p in self.parameters])

    @property
    def upper(self) -> np.ndarray:
        return np.array([p.upper for p in self.parameters])

    @property
    def mean(self) -> np.ndarray:
        return self.estimates.mean(axis=0)

    @property
    def sd(self) -> np.ndarray:
        return self.estimates.std(axis=0, ddof=0)

    @property
    def sd_percent(self) -> np.ndarray:
        return 100.0 * self.sd / np.abs(self.mean)

    @property
    def convergence(self) -> np.ndarray:
        return self.history.min(axis=0)

    @property
    def candidates_per_second(self) -> float:
        return self.evaluations / self.wall_time if self.wall_time > 0 else math.inf

    def summary(self) -> dict[str, dict[str, float]]:
        """Per parameter: mean, sd, sd_percent, lower, upper (SI) and the thesis mean/sd."""
        return {p.name: {'mean': float(m), 'sd': float(s), 'sd_percent': float(sp), 'lower': p.lower,
                         'upper': p.upper, 'thesis_mean': p.thesis_mean, 'thesis_sd': p.thesis_sd}
                for p, m, s, sp in zip(self.parameters, self.mean, self.sd, self.sd_percent)}

    def table(self) -> str:
        """The result as Table 3.2/3.3 (rows lower, upper, mean, SD, SD%) in the thesis' printed units."""
        heads = [f'{p.name} [{p.table_unit}]' for p in self.parameters]
        sc = np.array([p.table_scale for p in self.parameters])
        rows = [('lower bound', self.lower / sc), ('upper bound', self.upper / sc), ('mean', self.mean / sc),
                ('SD', self.sd / sc), ('SD % of mean', self.sd_percent)]
        w = max(12, *(len(h) + 1 for h in heads))
        lines = [' ' * 14 + ''.join(h.rjust(w) for h in heads)]
        for label, vals in rows:
            lines.append(label.ljust(14) + ''.join(f'{v:.4g}'.rjust(w) for v in vals))
        lines.append(f'{len(self.runs)} runs, {self.evaluations} simulations in {self.wall_time:.1f} s '
                     f'({self.candidates_per_second:.0f} candidates/s); best Is {np.min(self.costs):.4g} m s')
        return '\n'.join(lines)


def identify(problem: IdentificationProblem, runs: int = 50, seed: Any = 0, settings: GASettings | None = None,
             progress: Callable[[int, int, np.ndarray], Any] | None = None) -> IdentificationResult:
    """``runs`` independent RCGA runs, evaluated together (one batched simulation call per generation).

    Run i uses the stream ``SeedSequence(seed).spawn(runs)[i]`` and gives the same
    result as ``run_ga(problem, that_child, settings)``. ``progress(generation,
    active_runs, best_cost_per_run)`` is called once per generation.
    """
    if runs < 1:
        raise ValueError('runs must be >= 1')
    settings = settings or GASettings()
    ss = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(seed)
    children = ss.spawn(runs)
    started = time.perf_counter()
    states = [_Run(problem, settings, np.random.default_rng(c)) for c in children]
    evaluations = _run_lockstep(problem, states, progress)
    wall = time.perf_counter() - started
    results = tuple(s.result() for s in states)
    glen = max(len(r.history) for r in results)
    hist = np.array([np.concatenate([r.history, np.full(glen - len(r.history), r.history[-1])]) for r in results])
    return IdentificationResult(kind=problem.kind, parameters=problem.parameters,
                                estimates=np.array([r.best for r in results]),
                                costs=np.array([r.best_cost for r in results]), history=hist,
                                generations=np.array([r.generations for r in results]), evaluations=evaluations,
                                wall_time=wall, runs=results, seed=seed)


# ----------------------------------------------------------------------------- comparison: differential evolution

@dataclass(frozen=True)
class DEResult:
    """scipy differential evolution on the same Is: best vector (SI), Is, best Is per generation."""

    best: np.ndarray
    best_cost: float
    history: np.ndarray
    evaluations: int
    iterations: int
    message: str
    wall_time: float


def identify_de(problem: IdentificationProblem, seed: Any = 0, *, maxiter: int = 100, popsize: int = 15,
                tol: float = 1e-3, **kwargs: Any) -> DEResult:
    """Minimise Is with ``scipy.optimize.differential_evolution`` (vectorised: one batched call per generation).

    Non-finite costs are replaced by a large finite penalty (DE's statistics need
    finite energies). No polishing (Is is not smooth). Extra keyword arguments go
    to ``differential_evolution``.
    """
    from scipy.optimize import differential_evolution

    penalty = 10.0 * problem.duration * float(problem.base_model.cylinder.stroke)
    count = [0]

    def func(xt: np.ndarray) -> np.ndarray:
        X = np.atleast_2d(xt.T) if xt.ndim == 2 else xt[None, :]
        count[0] += X.shape[0]
        c = problem.cost(X)
        return np.where(np.isfinite(c), c, penalty)

    hist: list[float] = []

    def callback(intermediate_result) -> None:
        hist.append(float(intermediate_result.fun))

    started = time.perf_counter()
    res = differential_evolution(func, list(zip(problem.lower, problem.upper)), maxiter=maxiter, popsize=popsize,
                                 tol=tol, rng=np.random.default_rng(seed), polish=False, vectorized=True,
                                 updating='deferred', callback=callback, **kwargs)
    wall = time.perf_counter() - started
    return DEResult(best=np.asarray(res.x, dtype=np.float64), best_cost=float(res.fun), history=np.array(hist),
                    evaluations=count[0], iterations=int(res.nit), message=str(res.message), wall_time=wall)


def identify_de_runs(problem: IdentificationProblem, runs: int = 5, seed: Any = 0, *, maxiter: int = 100,
                     popsize: int = 15, tol: float = 1e-3,
                     progress: Callable[[int, int, np.ndarray], Any] | None = None) -> IdentificationResult:
    """``runs`` independent :func:`identify_de` runs (run i on the stream ``SeedSequence(seed).spawn(runs)[i]``)
    as an :class:`IdentificationResult`: the same statistics over the runs (3.12f,g) as the RCGA's.
    ``generations`` are DE iterations; a run counts as converged when it stopped before ``maxiter``.
    ``progress(run_index, runs_left, best_cost_per_finished_run)`` is called after every run."""
    if runs < 1:
        raise ValueError('runs must be >= 1')
    ss = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(seed)
    started = time.perf_counter()
    results: list[GAResult] = []
    for i, child in enumerate(ss.spawn(runs)):
        de = identify_de(problem, seed=child, maxiter=maxiter, popsize=popsize, tol=tol)
        hist = de.history if de.history.size else np.array([de.best_cost])
        results.append(GAResult(best=de.best, best_cost=de.best_cost, history=hist, generations=de.iterations,
                                evaluations=de.evaluations, converged=de.iterations < maxiter))
        if progress is not None:
            progress(i, runs - i - 1, np.array([r.best_cost for r in results]))
    wall = time.perf_counter() - started
    glen = max(len(r.history) for r in results)
    hist = np.array([np.concatenate([r.history, np.full(glen - len(r.history), r.history[-1])]) for r in results])
    return IdentificationResult(kind=problem.kind, parameters=problem.parameters,
                                estimates=np.array([r.best for r in results]),
                                costs=np.array([r.best_cost for r in results]), history=hist,
                                generations=np.array([r.generations for r in results]),
                                evaluations=sum(r.evaluations for r in results), wall_time=wall,
                                runs=tuple(results), seed=seed)


# ----------------------------------------------------------------------------- prediction, bias

def decision_values(parameters: Sequence[DecisionParameter], model: HydraulicModel) -> np.ndarray:
    """The values of ``parameters`` in ``model`` (SI); NaN where the model's structure lacks the parameter.

    A Stribeck field (F_s, v_s) is undefined in a Coulomb model (2.2b), a bell-leakage
    field (Q_l0, Q_l1, a_l) in an orifice-leakage model (2.3c,d): e.g. the CFF bell
    parameters have no true value on a rig whose leakage is an orifice.
    """
    out = np.empty(len(parameters))
    for i, prm in enumerate(parameters):
        obj: Any = model
        for part in prm.path.split('.'):
            obj = getattr(obj, part)
        out[i] = float(obj)
        if prm.path in ('friction.static', 'friction.stribeck_velocity') and model.friction_model != 'stribeck':
            out[i] = math.nan
        if prm.path.startswith('valve.bell_leak_') and model.leakage_model != 'bell':
            out[i] = math.nan
    return out


def bound_hits(x: np.ndarray, lower: np.ndarray, upper: np.ndarray, fraction: float = 0.01) -> list[str | None]:
    """Per parameter 'lower' / 'upper' if ``x`` lies within ``fraction`` of the bound range (p_u - p_l) of
    that bound, else None. Applied to the mean over runs: a mean at a bound says every run ran into it,
    i.e. the bound, not the recording, set the estimate."""
    x = np.asarray(x, dtype=np.float64)
    lower = np.asarray(lower, dtype=np.float64)
    upper = np.asarray(upper, dtype=np.float64)
    margin = fraction * (upper - lower)
    return ['lower' if xi <= lo + m else 'upper' if xi >= hi - m else None
            for xi, lo, hi, m in zip(x, lower, upper, margin)]


def bias_report(result: IdentificationResult, true: np.ndarray, fraction: float = 0.01) -> dict[str, dict[str, Any]]:
    """Per parameter: bias of the mean over the runs (3.12f) from the rig's true value (SI and relative),
    the bias in SDs of the runs (3.12g, population SD), the bound the mean sits at (:func:`bound_hits`),
    and the share of runs whose best vector sits at a bound. ``true`` NaN (parameter not in the rig's
    structure, :func:`decision_values`): bias None."""
    true = np.asarray(true, dtype=np.float64)
    mean, sd = result.mean, result.sd
    at = bound_hits(mean, result.lower, result.upper, fraction)
    per_run = np.array([bound_hits(e, result.lower, result.upper, fraction) for e in result.estimates],
                       dtype=object)
    out: dict[str, dict[str, Any]] = {}
    for i, prm in enumerate(result.parameters):
        t = float(true[i])
        has = math.isfinite(t)
        bias = float(mean[i] - t) if has else None
        out[prm.name] = {
            'true': t if has else None,
            'bias': bias,
            'rel_bias': float(mean[i] / t - 1.0) if has and t != 0.0 else None,
            'bias_in_sd': float(bias / sd[i]) if bias is not None and sd[i] > 0.0 else None,
            'bias_in_range': float(bias / (prm.upper - prm.lower)) if bias is not None else None,
            'at_bound': at[i],
            'runs_at_bound': float(np.mean([h is not None for h in per_run[:, i]])),
        }
    return out


def format_bias_table(result: IdentificationResult, report: Mapping[str, Mapping[str, Any]]) -> str:
    """Text table of :func:`bias_report` in the thesis' printed units (Tables 3.2/3.3)."""
    lines = ['bias vs rig true value (mean over the runs - true; at bound: mean within 1 % of the bound range)',
             f"  {'parameter':18s}{'mean':>10s}{'true':>10s}{'bias':>10s}{'bias %':>9s}{'bias/SD':>9s}  "
             f"{'at bound':10s}runs at a bound"]
    for prm, m in zip(result.parameters, result.mean):
        r = report[prm.name]
        sc = prm.table_scale
        head = f'  {prm.name + " [" + prm.table_unit + "]":18s}{m / sc:10.4g}'
        if r['true'] is None:
            lines.append(head + f"{'n/a':>10s}{'':>10s}{'':>9s}{'':>9s}  {r['at_bound'] or '-':10s}"
                         f"{100 * r['runs_at_bound']:.0f} %   (not in the rig's structure)")
            continue
        rel = '' if r['rel_bias'] is None else f"{100 * r['rel_bias']:+.1f}"
        bsd = '' if r['bias_in_sd'] is None else f"{r['bias_in_sd']:+.1f}"
        lines.append(head + f"{r['true'] / sc:10.4g}{r['bias'] / sc:+10.3g}{rel:>9s}{bsd:>9s}  "
                            f"{r['at_bound'] or '-':10s}{100 * r['runs_at_bound']:.0f} %")
    hit = [p.name for p in result.parameters if report[p.name]['at_bound']]
    if hit:
        lines.append('  at their bounds: ' + ', '.join(f"{n} ({report[n]['at_bound']})" for n in hit)
                     + ' -- the bound, not the recording, fixes these; they absorb what the model lacks')
    return '\n'.join(lines)


@dataclass(frozen=True)
class Prediction:
    """Open-loop prediction of a recording by one model (prediction vs recorded y).

    Is (3.12d) [m s]; IAE (3.17a) of the prediction error, ``int |y_model - y| dt / (a n T)``
    with the recording's demand amplitude a (the normalisation of ``ehas_bringup.indices``);
    max and RMS error [m]; ``y`` the predicted position per tick [m].
    """

    Is: float
    IAE: float
    max_abs_error: float
    rms_error: float
    y: np.ndarray

    def as_dict(self) -> dict[str, float]:
        return {'Is_m_s': self.Is, 'IAE': self.IAE, 'max_abs_error_m': self.max_abs_error,
                'rms_error_m': self.rms_error}


def predict(problem: IdentificationProblem, model: HydraulicModel | Sequence[float], amplitude: float) -> Prediction:
    """Replay the recording's voltage open loop into ``model`` (a HydraulicModel, or a decision vector of
    ``problem``) from rest, and score the predicted y against the recorded y: Is (3.12d), IAE (3.17a).
    A prediction that goes non-finite scores inf."""
    if not amplitude > 0.0:
        raise ValueError(f'amplitude = {amplitude!r} m must be positive (IAE (3.17a) divides by it)')
    sim = problem.simulate(model)
    Is = float(sim['Is'])
    if not math.isfinite(Is):
        return Prediction(math.inf, math.inf, math.inf, math.inf, sim['y'])
    e = sim['y'] - problem.y_measured
    iae = problem.dt * float(np.sum(np.abs(e))) / (amplitude * problem.duration)          # (3.17a)
    return Prediction(Is, iae, float(np.max(np.abs(e))), float(np.sqrt(np.mean(e * e))), sim['y'])


def prediction_labels(kind: str) -> dict[str, str]:
    """Printed names of the models a prediction compares (keys of :func:`reference_models` and the
    identified ``identified_mean`` / ``identified_best``)."""
    table = {'osff': 'Table 3.3', 'cff': 'Table 3.2'}.get(kind, 'rig file')
    return {'identified_mean': 'identified (mean of runs)', 'identified_best': 'identified (best run)',
            'catalogue': f'catalogue ({table} means)', 'true_in_model': 'rig true values, model structure',
            'rig_plant': 'rig plant, own laws, no spool/overlap'}


def reference_models(problem: IdentificationProblem, catalogue: HydraulicModel,
                     plant: HydraulicModel) -> tuple[dict[str, HydraulicModel], dict[str, str]]:
    """The reference models a prediction is compared with, and why one is missing.

    * ``catalogue``: the controllers' model of this kind (the rig file's Table 3.2/3.3 means);
    * ``true_in_model``: the identification model (``problem.base_model``'s structure and
      known values) with the rig's true decision values -- missing when the rig's structure
      lacks a decision parameter (:func:`decision_values`), e.g. CFF bell leakage on an
      orifice-leakage rig;
    * ``rig_plant``: the rig's true HydraulicModel in its own structure (e.g. Stribeck
      friction) -- what remains of its prediction error is the rig effects the kernel does
      not simulate (spool lag, overlap, sensor noise, stiff end stops, relief valve).
    """
    models = {'catalogue': catalogue, 'rig_plant': plant}
    missing: dict[str, str] = {}
    true = decision_values(problem.parameters, plant)
    if np.all(np.isfinite(true)):
        models['true_in_model'] = problem.model_for(true)
    else:
        missing['true_in_model'] = 'the rig has no ' + ', '.join(
            n for n, t in zip(problem.names, true) if not math.isfinite(t))
    order = ('catalogue', 'true_in_model', 'rig_plant')
    return {k: models[k] for k in order if k in models}, missing


def validate(models: Mapping[str, HydraulicModel | Sequence[float]], problem: IdentificationProblem,
             amplitude: float) -> dict[str, Prediction]:
    """:func:`predict` of every model (label -> HydraulicModel or decision vector) on one recording."""
    return {label: predict(problem, m, amplitude) for label, m in models.items()}


def format_predictions(recordings: Sequence[tuple[str, IdentificationProblem, Mapping[str, Prediction]]],
                       labels: Mapping[str, str] | None = None) -> str:
    """Text table: per recording (title, problem, label -> Prediction) Is, IAE, max |e|, the floor."""
    labels = dict(labels or {})
    lines = []
    for title, prob, preds in recordings:
        lines.append(f'{title}: {len(prob.voltage)} ticks ({prob.duration:g} s), quantisation floor of Is '
                     f'{prob.quantisation_floor:.3g} m s')
        w = max(len(labels.get(k, k)) for k in preds) + 2
        lines.append(f"    {'model':{w}s}{'Is [m s]':>11s}{'IAE':>10s}{'max |e| [mm]':>14s}{'rms [mm]':>10s}")
        for k, p in preds.items():
            lines.append(f'    {labels.get(k, k):{w}s}{p.Is:11.4g}{p.IAE:10.4g}{1e3 * p.max_abs_error:14.4g}'
                         f'{1e3 * p.rms_error:10.4g}')
    return '\n'.join(lines)


def plot_prediction(problem: IdentificationProblem, predictions: Mapping[str, Prediction], path: str, *,
                    labels: Mapping[str, str] | None = None, title: str | None = None) -> str:
    """Predicted vs recorded piston position (top) and the prediction errors (bottom), in mm.
    Saved with the Agg backend; returns ``path``."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    labels = dict(labels or {})
    t = np.arange(len(problem.y_measured)) * problem.dt
    fig, (ax, ae) = plt.subplots(2, 1, figsize=(8, 6), sharex=True, gridspec_kw={'height_ratios': [2, 1]})
    ax.plot(t, 1e3 * problem.y_measured, color='k', lw=1.6, label='recorded y')
    for k, (label, p) in enumerate(predictions.items()):
        name = labels.get(label, label)
        ls = ('-', '--', '-.', ':')[k % 4]
        ax.plot(t, 1e3 * p.y, color=f'C{k}', ls=ls, lw=1.1, label=f'{name} (Is {p.Is:.3g} m s, IAE {p.IAE:.3g})')
        ae.plot(t, 1e3 * (p.y - problem.y_measured), color=f'C{k}', ls=ls, lw=1.0)
    ax.set_ylabel('y [mm]')
    ax.legend(fontsize=7, loc='upper right')
    ax.grid(True, alpha=0.3)
    ae.set_ylabel('prediction - recorded [mm]')
    ae.set_xlabel('t [s]')
    ae.grid(True, alpha=0.3)
    ax.set_title(title or 'open-loop prediction of the recorded run', fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


# ----------------------------------------------------------------------------- condition set (thesis sec. 4.6)

@dataclass(frozen=True)
class ConditionBounds:
    """Search ranges of the condition decision set (:func:`condition_parameters`), all [A].

    The thesis (sec. 4.3/4.6; spec manipulators 3.7 step 2) proposes re-running the
    identification to re-estimate c_v, c_lA/c_lB, c_lc, F_c and alpha_v, but gives no bounds.
    The ranges must hold the healthy value *and* the faults to be read (a fault outside
    them would be reported at the bound, not estimated). Why each range
    (docs/identification.md, "Re-identification for condition monitoring"):

    * ``valve_factor`` x the base model's c_vA (c_vB tied, 2:1, A6): the catalogue value
      (Table 3.1) can be wrong either way, wear only lowers the metering gain; 0.3 holds
      the 0.7 fault with room for the full rig's overlap, which the model can only absorb
      as a lower gain, 1.5 a catalogue that understates the valve;
    * ``leakage_factor`` x the base model's c_lA (c_lB tied, 2:1, A6): 0.2 for a new valve
      tighter than its catalogue; 30 = three times the x10 wear the condition monitor is
      calibrated on (docs/assumptions.md), so that fault lies inside the range;
    * ``piston_leakage`` c_lc [m^3/(s Pa)]: 0 (Ch. 2/3's healthy piston, and a laminar
      leak cannot be negative) to 2e-10, twice the largest piston-clearance fault the
      monitor was measured on (1e-10; 3e-11 is the demo rig's);
    * ``coulomb`` F_c [N]: Table 3.3's [45, 60] is the healthy bench's range; 20-400 N
      spans 0.4x-7.5x its mean 53.1 N, holding a x5 friction fault (5 x 56 = 280 N);
    * ``viscous`` sigma_v (alpha_v) [N s/m]: Table 3.3's [400, 550] widened to
      200-2000 (0.43x-4.3x its mean 461.6): a clogged clearance raises the viscous term
      as the seals raise F_c.
    """

    valve_factor: tuple[float, float] = (0.3, 1.5)
    leakage_factor: tuple[float, float] = (0.2, 30.0)
    piston_leakage: tuple[float, float] = (0.0, 2.0e-10)
    coulomb: tuple[float, float] = (20.0, 400.0)
    viscous: tuple[float, float] = (200.0, 2000.0)

    def __post_init__(self) -> None:
        for name in ('valve_factor', 'leakage_factor', 'piston_leakage', 'coulomb', 'viscous'):
            lo, hi = getattr(self, name)
            if not (math.isfinite(lo) and math.isfinite(hi) and 0.0 <= lo < hi):
                raise ValueError(f'condition bound {name} = ({lo!r}, {hi!r}) must satisfy 0 <= lower < upper')
        if self.valve_factor[0] <= 0.0:
            raise ValueError('condition bound valve_factor: the lower bound must be positive (c_v > 0)')


#: the documented condition bounds [A] (see :class:`ConditionBounds`).
CONDITION_BOUNDS = ConditionBounds()

#: per condition parameter: the direction a wear change takes (+1 rises, -1 falls) and the thesis' reading
#: of such a change (sec. 4.3/4.6; spec manipulators 3.7 step 3). c_v is re-estimated by the thesis but
#: given no reading; "valve gain loss" is the ageing model's [A] (ehas_plant.ageing: worn metering).
CONDITION_READINGS: dict[str, tuple[int, str]] = {
    'c_vA': (-1, 'valve gain loss: worn metering edges (c_vA, c_vB down) [A]'),
    'c_lA': (+1, 'valve wear: leakage across the metering lands (c_lA, c_lB up)'),
    'c_lc': (+1, 'piston clearance: cross-port flow past the piston (c_lc up)'),
    'Fc': (+1, 'seal degradation or clogged clearance (F_c up)'),
    'sigma_v': (+1, 'seal degradation or clogged clearance (alpha_v up)'),
    'F_m': (+1, 'seal degradation or clogged clearance (friction F_c + alpha_v v_m up)'),
}


def condition_parameters(base_model: HydraulicModel, bounds: ConditionBounds = CONDITION_BOUNDS
                         ) -> tuple[DecisionParameter, ...]:
    """The condition decision set of the OSFF identification model (thesis sec. 4.6 step 2), in the thesis'
    order c_v, c_l, c_lc, F_c, alpha_v:

    * ``c_vA`` valve coefficient of port A (2.4c-f), c_vB tied at the base model's ratio;
    * ``c_lA`` orifice leakage coefficient of port A (2.3c,d), c_lB tied at the base model's ratio;
    * ``c_lc`` laminar piston leakage q_lc = c_lc (P_c - P_r) (4.7j,k; kernel (2.4a,b));
    * ``Fc`` Coulomb friction and ``sigma_v`` viscous friction (2.2b).

    Bounds: :class:`ConditionBounds` (c_vA, c_lA relative to ``base_model``'s values, the rest absolute).
    Every other parameter keeps ``base_model``'s value (a baseline identification or the catalogue).
    No thesis values: ``thesis_mean`` etc. are NaN.
    """
    if base_model.leakage_model != 'orifice':
        raise ValueError(f'the condition set identifies the orifice leakage c_lA (2.3c,d) of the OSFF model; '
                         f'the base model has {base_model.leakage_model!r} leakage')
    v = base_model.valve
    if not (v.valve_coefficient_a > 0.0 and v.leakage_coefficient_a > 0.0):
        raise ValueError('the base model needs positive c_vA and c_lA (the condition bounds are relative to them)')
    nan = math.nan
    b = bounds
    cva, cla = v.valve_coefficient_a, v.leakage_coefficient_a
    return (
        DecisionParameter('c_vA', 'valve.valve_coefficient_a', b.valve_factor[0] * cva, b.valve_factor[1] * cva,
                          'm^3/(s V Pa^0.5)', '1e-8 m^3/(s V Pa^0.5)', 1e-8, nan, nan, nan,
                          tied=('valve.valve_coefficient_b',)),
        DecisionParameter('c_lA', 'valve.leakage_coefficient_a', b.leakage_factor[0] * cla,
                          b.leakage_factor[1] * cla, 'm^3/(s Pa^0.5)', '1e-9 m^3/(s Pa^0.5)', 1e-9, nan, nan, nan,
                          tied=('valve.leakage_coefficient_b',)),
        DecisionParameter('c_lc', 'cylinder.piston_leakage_coefficient', b.piston_leakage[0], b.piston_leakage[1],
                          'm^3/(s Pa)', '1e-12 m^3/(s Pa)', 1e-12, nan, nan, nan),
        DecisionParameter('Fc', 'friction.coulomb', b.coulomb[0], b.coulomb[1], 'N', 'N', 1.0, nan, nan, nan),
        DecisionParameter('sigma_v', 'friction.viscous', b.viscous[0], b.viscous[1], 'N s/m', 'N s/m', 1.0,
                          nan, nan, nan),
    )


def condition_problem(problem: IdentificationProblem, base_model: HydraulicModel,
                      bounds: ConditionBounds = CONDITION_BOUNDS) -> IdentificationProblem:
    """The recording of ``problem`` with the condition decision set (:func:`condition_parameters`) on
    ``base_model`` (its other values fixed): kind ``'condition'``."""
    return replace(problem, kind='condition', base_model=base_model,
                   parameters=condition_parameters(base_model, bounds))


def aged_model(model: HydraulicModel, profile, t: float) -> HydraulicModel:
    """``model`` aged by an :class:`~ehas_plant.ageing.AgeingProfile` at run time ``t`` [s]: the values
    ``ehas_plant.ageing.apply_ageing`` writes into the plant (c_lA, c_lB, F_c, F_s, c_vA, c_vB by the
    factors, c_lc by absolute terms)."""
    from ehas_plant.ageing import aged_piston_leakage, ageing_factors
    lk, fr, cv = ageing_factors(profile, t)
    cv = max(cv, 1e-12)
    v, f, c = model.valve, model.friction, model.cylinder
    return replace(model,
                   valve=replace(v, leakage_coefficient_a=v.leakage_coefficient_a * lk,
                                 leakage_coefficient_b=v.leakage_coefficient_b * lk,
                                 valve_coefficient_a=v.valve_coefficient_a * cv,
                                 valve_coefficient_b=v.valve_coefficient_b * cv),
                   friction=replace(f, coulomb=f.coulomb * fr, static=f.static * fr),
                   cylinder=replace(c, piston_leakage_coefficient=aged_piston_leakage(
                       profile, c.piston_leakage_coefficient, t)))


def aged_decision_values(parameters: Sequence[DecisionParameter], model: HydraulicModel, profile,
                         duration: float) -> np.ndarray:
    """The rig's true values of ``parameters`` under its ageing ``profile`` over a recording of ``duration`` [s]
    (:func:`decision_values` of :func:`aged_model`); NaN where the value changes within the recording (a
    drift, or a step inside it) or the structure lacks the parameter."""
    times = [0.0, float(duration)]
    if 0.0 < profile.fault_time < duration:
        times.append(float(profile.fault_time))
    vals = np.array([decision_values(parameters, aged_model(model, profile, t)) for t in times])
    out = vals[0].copy()
    out[~np.all(vals == vals[0], axis=0)] = math.nan
    return out


@dataclass(frozen=True)
class ConditionThresholds:
    """When a re-identified change is read (:func:`condition_changes`), all [A]:

    * ``significance`` = 2: the change of the mean must exceed this many SDs of the runs of *either*
      identification (population SD, 3.12g). The runs' SD measures how well the optimiser pins the value on
      one recording (DE runs on the model rig agree to < 0.1 %), not how much it moves between recordings, so it is
      necessary but not sufficient;
    * ``min_relative`` = 0.10: and |aged / baseline - 1| >= 10 %, the order of the thesis' own spread of
      identified values (Tables 3.2/3.3: SD 0.3-15 % of the means, most 3-8 %);
    * ``min_piston_leakage`` = 3e-12 m^3/(s Pa): for c_lc, whose healthy value is 0 (a relative change says
      nothing), an absolute change of at least the step the condition monitor does not flag (c_lc +3e-12:
      score 0.04 < 0.05, docs/assumptions.md).
    """

    significance: float = 2.0
    min_relative: float = 0.10
    min_piston_leakage: float = 3.0e-12

    def __post_init__(self) -> None:
        if not (self.significance > 0.0 and self.min_relative >= 0.0 and self.min_piston_leakage >= 0.0):
            raise ValueError('condition thresholds: significance > 0, min_relative >= 0, min_piston_leakage >= 0')


#: the documented thresholds [A] (see :class:`ConditionThresholds`).
CONDITION_THRESHOLDS = ConditionThresholds()


def friction_speed(problem: IdentificationProblem) -> float:
    """v_m = mean(v^2) / mean(|v|) of the recorded motion [m/s] (v = dy/dt by differences of the recorded y).

    The friction (2.2b) dissipates F_c mean|v| + sigma_v mean(v^2) = F_m mean|v| over the recording, so
    F_m = F_c + sigma_v v_m is the mean friction force the recording weighs: one PI run fixes F_m well,
    but not its split into F_c and sigma_v (a flat valley of Is, docs/identification.md).
    """
    v = np.diff(problem.y_measured) / problem.dt
    speed = float(np.mean(np.abs(v)))
    if not speed > 0.0:
        raise ValueError('the recording does not move: no friction speed')
    return float(np.mean(v * v)) / speed


def condition_changes(baseline: IdentificationResult, aged: IdentificationResult, *,
                      thresholds: ConditionThresholds = CONDITION_THRESHOLDS, v_m: float | None = None,
                      true_baseline: Sequence[float] | None = None,
                      true_aged: Sequence[float] | None = None) -> dict[str, dict[str, Any]]:
    """Per parameter the change of the mean (3.12f) from a baseline to a later identification of the same
    decision set, whether it exceeds the runs' spread, and the thesis' reading (:data:`CONDITION_READINGS`).

    * ``change`` = aged mean - baseline mean (SI); ``rel_change`` = aged / baseline - 1, None when zero is
      inside the bounds and the baseline mean lies within 1 % of the bound range of it (c_lc of a healthy
      piston; a mean at a positive lower bound keeps its relative change);
    * ``change_in_sd`` = |change| / max(SD_baseline, SD_aged) (population SDs over the runs, 3.12g);
      ``exceeds_spread``: > ``thresholds.significance``; ``significant``: that, and the change is at least
      ``min_relative`` (from a ~0 baseline: ``min_piston_leakage`` for c_lc, ``min_relative`` of the bound
      range for any other parameter) (:class:`ConditionThresholds`);
    * ``reading``: for a significant change in the parameter's wear direction the thesis' reading;
      against it 'opposite to wear (no thesis reading)'; else None;
    * ``baseline_at_bound`` / ``aged_at_bound``: the bound (:func:`bound_hits`) a mean sits at (the bound,
      not the recording, set it: a change to or from a bound is a lower limit of the change);
    * ``v_m`` given (:func:`friction_speed` [m/s]): a derived row ``F_m`` = F_c + sigma_v v_m
      per run, which carries the friction reading (F_c or alpha_v up); F_c and sigma_v are then listed
      but not read on their own (their split is not identified by one run);
    * ``true_*``: the rig's values and their change when given (NaN entries: None).
    """
    if baseline.names != aged.names or not (np.array_equal(baseline.lower, aged.lower)
                                            and np.array_equal(baseline.upper, aged.upper)):
        raise ValueError('baseline and aged identifications must use the same decision set and bounds')
    th = thresholds
    tb = None if true_baseline is None else np.asarray(true_baseline, dtype=np.float64)
    ta = None if true_aged is None else np.asarray(true_aged, dtype=np.float64)
    names = list(baseline.names)
    rows = [(prm.name, prm.lower, prm.upper, baseline.estimates[:, i], aged.estimates[:, i],
             None if tb is None else tb[i], None if ta is None else ta[i])
            for i, prm in enumerate(baseline.parameters)]
    derived = v_m is not None and 'Fc' in names and 'sigma_v' in names
    if derived:
        vm = float(v_m)
        ic, iv = names.index('Fc'), names.index('sigma_v')

        def fm(x: Any) -> Any:
            return x[..., ic] + vm * x[..., iv]
        lo, hi = baseline.lower, baseline.upper
        rows.append(('F_m', float(fm(lo)), float(fm(hi)), fm(baseline.estimates), fm(aged.estimates),
                     None if tb is None else float(fm(tb)), None if ta is None else float(fm(ta))))

    def opt(x: Any) -> float | None:
        return float(x) if x is not None and math.isfinite(float(x)) else None

    out: dict[str, dict[str, Any]] = {}
    for name, lower, upper, eb, ea, t0, t1 in rows:
        span = upper - lower
        mb, ma = float(np.mean(eb)), float(np.mean(ea))
        sb, sa = float(np.std(eb)), float(np.std(ea))
        d = ma - mb
        near_zero = lower <= 0.0 <= upper and abs(mb) <= 0.01 * span
        rel = None if near_zero else ma / mb - 1.0
        floor = th.min_piston_leakage if name == 'c_lc' else th.min_relative * span
        spread = max(sb, sa)
        in_sd = abs(d) / spread if spread > 0.0 else (math.inf if d != 0.0 else 0.0)
        exceeds = bool(in_sd > th.significance)
        large = (abs(d) >= floor) if near_zero else (abs(rel) >= th.min_relative)
        sig = exceeds and bool(large)
        sign, text = CONDITION_READINGS.get(name, (0, ''))
        read_alone = not (derived and name in ('Fc', 'sigma_v'))
        reading = None
        if sig and sign and read_alone:
            reading = text if d * sign > 0.0 else 'opposite to wear (no thesis reading)'
        at = (None, None) if name == 'F_m' else (bound_hits([mb], [lower], [upper])[0],
                                                 bound_hits([ma], [lower], [upper])[0])
        entry: dict[str, Any] = {
            'baseline_mean': mb, 'baseline_sd': sb, 'aged_mean': ma, 'aged_sd': sa, 'change': d,
            'rel_change': rel, 'change_in_range': d / span, 'change_in_sd': opt(in_sd),
            'exceeds_spread': exceeds, 'significant': sig,
            'direction': 'up' if d > 0 else 'down' if d < 0 else '', 'reading': reading,
            'read': read_alone, 'baseline_at_bound': at[0], 'aged_at_bound': at[1], 'lower': lower, 'upper': upper}
        if name == 'F_m':
            entry['friction_speed'] = vm
        if tb is not None and ta is not None:
            u0, u1 = opt(t0), opt(t1)
            entry.update(true_baseline=u0, true_aged=u1, true_change=None if u0 is None or u1 is None else u1 - u0,
                         true_rel_change=None if u0 is None or u1 is None or u0 == 0.0 else u1 / u0 - 1.0)
        out[name] = entry
    return out


def condition_findings(changes: Mapping[str, Mapping[str, Any]]) -> list[str]:
    """The thesis' readings of the significant wear-direction changes, one line per parameter."""
    return [f"{name}: {c['reading']}" for name, c in changes.items()
            if c['reading'] and not c['reading'].startswith('opposite')]


def format_condition_table(result: IdentificationResult, changes: Mapping[str, Mapping[str, Any]],
                           thresholds: ConditionThresholds = CONDITION_THRESHOLDS) -> str:
    """Text table of :func:`condition_changes` in printed units (``table_scale``), with the readings."""
    has_true = any('true_aged' in c for c in changes.values())
    units = {p.name: (p.table_unit, p.table_scale) for p in result.parameters}
    units['F_m'] = ('N', 1.0)
    head = (f"  {'parameter':30s}{'baseline':>10s}{'SD':>9s}{'aged':>10s}{'SD':>9s}{'change %':>10s}"
            f"{'|chg|/SD':>10s}  {'signif.':8s}")
    if has_true:
        head += f"{'true base':>10s}{'true aged':>10s}{'true chg %':>11s}"
    lines = [f're-identification, condition set (mean over the runs; significant: |change| > '
             f'{thresholds.significance:g} SD of either and >= {100 * thresholds.min_relative:g} % '
             f'(c_lc: >= {thresholds.min_piston_leakage:.3g} m^3/(s Pa)))', head]

    def pct(x: float | None) -> str:
        return 'n/a' if x is None else f'{100 * x:+.1f}'

    def val(x: float | None, sc: float) -> str:
        return 'n/a' if x is None else f'{x / sc:.4g}'

    for name, c in changes.items():
        tu, sc = units[name]
        sd = c['change_in_sd']
        flag = 'yes' if c['significant'] else ('spread' if c['exceeds_spread'] else 'no')
        flags = ''.join(f" ({w} at {b})" for w, b in (('baseline', c['baseline_at_bound']),
                                                      ('aged', c['aged_at_bound'])) if b)
        label = name + ' [' + tu + ']'
        line = (f"  {label:30s}{c['baseline_mean'] / sc:10.4g}{c['baseline_sd'] / sc:9.3g}"
                f"{c['aged_mean'] / sc:10.4g}{c['aged_sd'] / sc:9.3g}{pct(c['rel_change']):>10s}"
                f"{'inf' if sd is None else f'{sd:.1f}':>10s}  {flag:8s}")
        if has_true:
            line += (f"{val(c.get('true_baseline'), sc):>10s}{val(c.get('true_aged'), sc):>10s}"
                     f"{pct(c.get('true_rel_change')):>11s}")
        if not c['read']:
            flags += ' (read via F_m)'
        lines.append(line + flags)
        if c['rel_change'] is None:
            lines.append(f"  {'':30s}change {c['change'] / sc:+.4g} {tu} "
                         f"({100 * c['change_in_range']:+.1f} % of the bound range; baseline ~0)")
        if name == 'F_m':
            lines.append(f"  {'':30s}F_m = Fc + sigma_v v_m, v_m = {c['friction_speed']:.4g} m/s "
                         f"(mean(v^2)/mean|v| of the baseline recording)")
    found = condition_findings(changes)
    lines.append('reading (thesis sec. 4.6): ' + ('; '.join(found) if found else
                                                  'no significant change in a wear direction'))
    against = [n for n, c in changes.items() if c['reading'] and c['reading'].startswith('opposite')]
    if against:
        lines.append('  significant against the wear direction: ' + ', '.join(against))
    return '\n'.join(lines)


# ----------------------------------------------------------------------------- plot

def plot_convergence(result: IdentificationResult | Mapping[str, IdentificationResult], path: str, *,
                     title: str | None = None, log: bool = True) -> str:
    """Fig. 3.5-like plot: minimum Is per generation (every run faint, the median and the best over runs bold).

    ``result`` may be a mapping label -> result to overlay several models (e.g. CFF and OSFF).
    Saved with the Agg backend; returns ``path``.
    """
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    items = result.items() if isinstance(result, Mapping) else [(result.kind.upper(), result)]
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for k, (label, res) in enumerate(items):
        color = f'C{k}'
        g = np.arange(res.history.shape[1])
        for h in res.history:
            ax.plot(g, h, color=color, alpha=0.12, lw=0.7)
        ax.plot(g, np.median(res.history, axis=0), color=color, lw=2.0,
                label=f'{label}: median of {len(res.runs)} runs')
        ax.plot(g, res.convergence, color=color, lw=1.2, ls='--', label=f'{label}: minimum over runs')
    ax.set_xlabel('Generation')
    ax.set_ylabel('minimum $I_s$ in the generation [m s]')
    if log:
        ax.set_yscale('log')
    ax.grid(True, which='both', alpha=0.3)
    ax.legend()
    ax.set_title(title or 'RCGA parameter estimation (cf. thesis Fig. 3.5)')
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
