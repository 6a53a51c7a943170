"""Valve-cylinder actuator kernels (the per-actuator part of a plant).

Two valve kinds share the cylinder (chambers, friction, piston leakage, end stops):

* ``proportional`` (the single-cylinder bench, thesis Ch. 2/3): the overlapped
  proportional valve with its spool lag, fused with its spring-mass load and its
  VD/FD pump in today's kernel :mod:`ehas_plant.physics.cylinder_plant` (re-exported here
  unchanged, so the bench's numbers are bit for bit those of before).
* ``zero_lap_servo`` (the serial leg and the quadruped, spec manipulators 1.3, 3.2):
  the EATON SM4 servo-proportional valve, zero (critical) lap, leakage on all four
  metering edges kept when an edge opens, spool dynamics neglected (spec 3.1 item 7:
  the opening follows the coil voltage within the tick). The functions below are
  this valve's laws and the cylinder's; the coupled stepper (:mod:`.stepper`) calls
  them for every actuator of a plant inside one compiled loop.

Servo actuator parameter row (``pack_servo_actuator``, indices ``A_*``), SI units.

Equations (spec manipulators 3.2, 4.5d; the compressible variant of 3.2):

* opening   u = s_w V, |u| <= V_max; s_w the valve's wiring sign (spec 0.2: -1 on the leg,
            negative coil voltage extends)
* edges     g_PA = c_vA max(u,0) + c_lA,  g_AT = c_vA max(-u,0) + c_lA,
            g_PB = c_vB max(-u,0) + c_lB, g_BT = c_vB max(u,0) + c_lB                  (spec 3.2)
* ports     q_A = g_PA r(P_p - P_c) - g_AT r(P_c),  q_B = g_BT r(P_r) - g_PB r(P_p - P_r)  (spec 3.2; 2.7a-d, 4.6a,b)
            r() the orifice root with a laminar core below dp_t [A] (:func:`ehas_plant.physics.hydraulics.orifice`)
* draw      q_P = g_PA r(P_p - P_c) + g_PB r(P_p - P_r)  (what the valve takes from the supply line)
* chambers  P_c' = beta (q_A - A_c v - q_lc)/(V_0c + A_c y),  P_r' = beta (A_r v - q_B + q_lc)/(V_0r - A_r y),
            q_lc = c_lc (P_c - P_r)                                    (spec 3.2 continuity, compressible variant)
* friction  F_f = F_c tanh(v / v_f) + alpha_v v                         (4.5d; tanh regularisation of spec 3.2)
* end stops push-only spring-damper at y = 0 and y = stroke [A]
* force     F = P_c A_c - P_r A_r - F_f + F_stop, along the stroke (extension positive), on the mechanism
"""
from __future__ import annotations

import math

import numpy as np
from .jit import compiled, inlined

from . import cylinder_plant as proportional  
from .hydraulics import orifice, orifice_and_slope

__all__ = ['SERVO_PARAM_NAMES', 'N_AP', 'pack_servo_actuator', 'servo_opening', 'servo_port_flows',
           'servo_draw_and_slope', 'cylinder_force', 'chamber_rates', 'proportional']

SERVO_PARAM_NAMES = (
    'cap_area', 'rod_area', 'stroke', 'dead_volume_cap', 'dead_volume_rod', 'bulk_modulus', 'coulomb', 'viscous',
    'friction_velocity', 'cv_a', 'cv_b', 'cl_a', 'cl_b', 'piston_leakage', 'max_voltage', 'wiring_sign',
    'transition', 'stop_stiffness', 'stop_damping', 'min_pressure',
)
(A_AC, A_AR, A_STROKE, A_V0C, A_V0R, A_BETA, A_FC, A_VISC, A_VF, A_CVA, A_CVB, A_CLA, A_CLB, A_CLC, A_VMAX,
 A_SIGN, A_DPT, A_KSTOP, A_CSTOP, A_PMIN) = range(20)
N_AP = len(SERVO_PARAM_NAMES)


def pack_servo_actuator(model, effects) -> np.ndarray:
    """One actuator's row of the coupled stepper: the true model (HydraulicModel) and its ServoEffects."""
    c, f, v = model.cylinder, model.friction, model.valve
    values = dict(
        cap_area=c.cap_area, rod_area=c.rod_area, stroke=c.stroke, dead_volume_cap=c.dead_volume_cap,
        dead_volume_rod=c.dead_volume_rod, bulk_modulus=model.bulk_modulus, coulomb=f.coulomb, viscous=f.viscous,
        friction_velocity=effects.friction_velocity, cv_a=v.valve_coefficient_a, cv_b=v.valve_coefficient_b,
        cl_a=v.leakage_coefficient_a, cl_b=v.leakage_coefficient_b, piston_leakage=c.piston_leakage_coefficient,
        max_voltage=v.max_voltage, wiring_sign=float(v.wiring_sign), transition=effects.orifice_transition_pressure,
        stop_stiffness=effects.end_stop_stiffness, stop_damping=effects.end_stop_damping,
        min_pressure=effects.min_pressure,
    )
    return np.array([values[n] for n in SERVO_PARAM_NAMES], dtype=np.float64)


@inlined
def servo_opening(coil: float, a: np.ndarray) -> float:
    """Opening u = s_w V in the extension-positive sense (spec 0.2), limited to +-V_max (spool travel)."""
    u = a[A_SIGN] * coil
    vmax = a[A_VMAX]
    if u > vmax:
        return vmax
    if u < -vmax:
        return -vmax
    return u


@inlined
def servo_port_flows(u: float, pp: float, pc: float, pr: float, a: np.ndarray) -> tuple[float, float, float]:
    """(q_A into the cap, q_B out of the rod chamber, q_P drawn from the supply) of the zero-lap valve (spec 3.2).

    Every edge keeps its leakage c_l when it opens ("leakage maintained along with the motive flow").
    """
    dpt = a[A_DPT]
    up = u if u > 0.0 else 0.0
    un = -u if u < 0.0 else 0.0
    g_pa = a[A_CVA] * up + a[A_CLA]
    g_at = a[A_CVA] * un + a[A_CLA]
    g_pb = a[A_CVB] * un + a[A_CLB]
    g_bt = a[A_CVB] * up + a[A_CLB]
    q_pa = g_pa * orifice(pp - pc, dpt)
    q_pb = g_pb * orifice(pp - pr, dpt)
    qa = q_pa - g_at * orifice(pc, dpt)
    qb = g_bt * orifice(pr, dpt) - q_pb
    return qa, qb, q_pa + q_pb


@inlined
def servo_draw_and_slope(u: float, pp: float, pc: float, pr: float, a: np.ndarray) -> tuple[float, float]:
    """The valve's draw q_P(P_p) = g_PA r(P_p - P_c) + g_PB r(P_p - P_r) and dq_P/dP_p (for the supply's Newton)."""
    dpt = a[A_DPT]
    up = u if u > 0.0 else 0.0
    un = -u if u < 0.0 else 0.0
    g_pa = a[A_CVA] * up + a[A_CLA]
    g_pb = a[A_CVB] * un + a[A_CLB]
    ra, dra = orifice_and_slope(pp - pc, dpt)
    rb, drb = orifice_and_slope(pp - pr, dpt)
    return g_pa * ra + g_pb * rb, g_pa * dra + g_pb * drb


@inlined
def end_stop_force(y: float, v: float, a: np.ndarray) -> float:
    """Push-only contact force of the end stops at y = 0 and y = stroke [A]."""
    if y < 0.0:
        f = -a[A_KSTOP] * y - a[A_CSTOP] * v
        return f if f > 0.0 else 0.0
    over = y - a[A_STROKE]
    if over > 0.0:
        f = -a[A_KSTOP] * over - a[A_CSTOP] * v
        return f if f < 0.0 else 0.0
    return 0.0


@inlined
def cylinder_force(y: float, v: float, pc: float, pr: float, a: np.ndarray) -> float:
    """Net force along the stroke on the mechanism: P_c A_c - P_r A_r - F_f(v) + F_stop (4.5d, spec 3.2)."""
    ff = a[A_FC] * math.tanh(v / a[A_VF]) + a[A_VISC] * v
    return pc * a[A_AC] - pr * a[A_AR] - ff + end_stop_force(y, v, a)


@inlined
def chamber_rates(y: float, v: float, pc: float, pr: float, qa: float, qb: float,
                  a: np.ndarray) -> tuple[float, float]:
    """(P_c', P_r'): compressible chambers with the piston leakage (spec 3.2 compressible variant, 4.7j,k)."""
    ac, ar = a[A_AC], a[A_AR]
    vol_c = a[A_V0C] + ac * y
    vol_r = a[A_V0R] - ar * y
    # numerical guard only (the end stops keep y within the stroke): chamber volumes stay positive
    floor_c = 0.02 * a[A_V0C]
    floor_r = 0.02 * a[A_V0R]
    if vol_c < floor_c:
        vol_c = floor_c
    if vol_r < floor_r:
        vol_r = floor_r
    qlc = a[A_CLC] * (pc - pr)
    dpc = a[A_BETA] * (qa - ac * v - qlc) / vol_c
    dpr = a[A_BETA] * (ar * v - qb + qlc) / vol_r
    pmin = a[A_PMIN]
    if pc <= pmin and dpc < 0.0:
        dpc = 0.0
    if pr <= pmin and dpr < 0.0:
        dpr = 0.0
    return dpc, dpr
