"""What the feedback must supply on the serial leg: measured feedback-voltage variation and its steady causes
(issue 8; spec manipulators 3.2-3.5, 5.3, 5.4; docs/serial_leg.md "Why OSFFPID loses below 0.5 Hz").

Two parts, no ROS:

* :func:`voltage_variation`, from a run's recorded columns over its scored cycles, per actuator: the
  feedback voltage v_b (the OSFFPID's ``v_b``; the PID's whole voltage is its feedback), the feedforward
  v_f0 + v_fl + v_fbeta and the total coil voltage, each as mean, standard deviation and the peak-to-peak of
  its ``smoothing_window`` moving average ([A] 50 ms: strips the LVDT noise through K_P, K_D, not the plan's
  content at <= 1 Hz). Table 4.1 gives the thesis' total voltage only through CE and TV, so
  :func:`voltage_std_from_indices` turns CE and TV of either table into the total voltage's standard deviation
  sqrt(4 CE - (TV / nT)^2) (V_max = 2 V, spec 5.3's reading); the thesis' feedback is not in its table.
* :func:`holding_split`, from the plant's steady law (:func:`ehas_control.laws.servo_steady.steady_opening`, spec 3.2
  inverted: incompressible, quasi-static, pure orifice roots) along the plan's own inverse kinematics: the coil
  voltage V_need(t) that holds the demanded stroke velocity y_d'(t) against the rod force
  F(t) = F_links(y_d, y_d', y_d'') + F_c tanh(y_d'/v_f) + alpha_v y_d' (the links' inverse dynamics through the
  plant's own mechanism, :func:`ehas_control.identification.leg_problem.leg_loads`; the plant's friction), with
  the rig's true valve, leakage and areas; V_ff(t) the OSFF of the controller's model
  (:class:`ehas_control.laws.osff_servo.ServoFeedforward`, 4.4, 4.7a-o); the feedback the OSFFPID must supply is
  V_need - V_ff, the PID's V_need. Its variation along the plan (peak-to-peak, standard deviation) is split
  by removing one cause at a time (:data:`SPLIT_VARIANTS`): the posture dependence of the gravity load (F held
  at its rest-pose value), the link inertia, the piston leakage c_lc, the valves' port (null) leakage
  c_lA, c_lB, friction, and the motion's own pressure dependence (V_need(y_d', F) - V_need(0, F) - V_ff:
  what the chamber pressures' jump between the half cycles and the leakage at the moving pressures add to
  the motive voltage that the OSFF leaves out). ``holding`` is V_need(0, F(t)), the voltage that holds each
  posture of the plan (the links' forces as in the account, friction and y_d' = 0).

The split is a steady-state account, not a simulation: it is what the integral must track if the loop had
no error; the measured runs carry the loop's own lag. SI units throughout (V, N, m, s).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ['SMOOTHING_WINDOW', 'SPLIT_VARIANTS', 'voltage_variation', 'voltage_std_from_indices', 'holding_split',
           'HoldingProfile', 'holding_profile', 'leg_rest_forces']

#: moving-average window [s] before the peak-to-peak of a recorded voltage [A] (the plan's content is <= 1 Hz,
#: the LVDT noise through K_P and K_D is white at the 1 kHz tick)
SMOOTHING_WINDOW = 0.05

#: one cause removed at a time (name -> what is changed in the steady account; 'rig' is the account as is)
SPLIT_VARIANTS = {
    'rig': 'the rig as it is (valve set, c_lc, port leakage, friction, weights, inertia)',
    'gravity_fixed': 'rod forces held at their rest-pose values (no posture dependence of the suspended weights)',
    'no_inertia': 'link inertia left out (static loads: weights only)',
    'no_piston_leak': 'piston leakage c_lc = 0',
    'no_port_leak': 'valve port (null) leakage c_lA = c_lB = 0',
    'no_friction': 'friction F_c = alpha_v = 0',
    'holding': 'y_d\' = 0 in the valve law and in the friction, the links\' forces as in rig: the voltage that '
               'holds each posture of the plan (V_ff = 0)',
}


def _smooth(x: np.ndarray, n: int) -> np.ndarray:
    if n <= 1 or x.size < n:
        return x
    k = np.ones(n) / n
    return np.convolve(x, k, mode='valid')


def _stats(x: np.ndarray, n_smooth: int) -> dict[str, float]:
    s = _smooth(x, n_smooth)
    return {'mean_v': float(np.mean(x)), 'std_v': float(np.std(x)), 'ptp_smoothed_v': float(np.ptp(s))}


def voltage_variation(run, smoothing_window: float = SMOOTHING_WINDOW) -> dict[str, Any]:
    """Per actuator over the scored cycles of a leg ``run`` (:class:`ehas_bringup.analysis.run_data.RunData`): the
    feedback v_b, the feedforward v_f0 + v_fl + v_fbeta and the total (``coil``) voltage, each as
    ``mean_v``, ``std_v`` and ``ptp_smoothed_v`` (module docstring); the thesis sign (positive retracts)."""
    from ..analysis.run_data import scored
    m = scored(run)
    n = max(1, int(round(smoothing_window / run.rig.timing.tick)))
    out: dict[str, Any] = {'smoothing_window_s': smoothing_window}
    for a in run.rig.actuators:
        c = a.name
        ff = run[f'{c}/v_f0'][m] + run[f'{c}/v_fl'][m] + run[f'{c}/v_fbeta'][m]
        out[c] = {'feedback': _stats(run[f'{c}/v_b'][m], n), 'feedforward': _stats(ff, n),
                  'total': _stats(run[f'{c}/coil'][m], n)}
    return out


def voltage_std_from_indices(ce: float, tv: float, duration: float, v_max: float = 2.0) -> float:
    """Standard deviation [V] of a voltage whose Table 4.1 indices are CE (4.12f, V_max) and TV (4.12g) over
    ``duration`` = n T: sqrt(rms^2 - mean|V|^2) with rms^2 = CE V_max^2 and mean|V| = TV / nT (equal to the mean
    of V for a voltage that keeps one sign, spec 5.3); nan where the rounded indices give rms < mean|V|."""
    ms = ce * v_max ** 2
    mean = tv / duration
    d = ms - mean ** 2
    if d < 0.0:
        return 0.0 if -d <= 1e-9 * ms else math.nan       # rounding of exact indices, or of the printed ones
    return math.sqrt(d)


@dataclass(frozen=True)
class HoldingProfile:
    """The steady account along a plan (module docstring), per actuator (rows lower, upper)."""

    t: np.ndarray          #: plan time [s], from the plan's start
    force: np.ndarray      #: rod force F [N] (compressive positive) the valve must hold
    v_need: np.ndarray     #: coil voltage of the steady law [V] (thesis sign)
    v_ff: np.ndarray       #: the OSFF's voltage [V] (thesis sign)
    converged: bool        #: every steady solve found its root inside the guarded pressures


def holding_profile(rig, *, variant: str = 'rig', points_per_cycle: int = 400) -> HoldingProfile:
    """:class:`HoldingProfile` of ``rig``'s plan under one :data:`SPLIT_VARIANTS` entry."""
    from ehas_control.identification.leg_problem import leg_loads
    from ehas_control.laws.osff_servo import ServoFeedforward
    from ehas_control.laws.servo_steady import steady_opening as law
    from ehas_kinematics.plans.foot import foot_plan
    from ehas_plant.physics.jit import compiled_law
    steady_opening = compiled_law(law)           # a bisection per point: compiled
    if variant not in SPLIT_VARIANTS:
        raise ValueError(f'variant {variant!r}; valid are {list(SPLIT_VARIANTS)}')
    plan = rig.plan
    fp = foot_plan(plan, rig.mechanism.geometry)
    n = max(8, int(round(points_per_cycle * plan.cycles)))
    t = np.arange(n) * (plan.cycles / plan.frequency) / n
    d = fp.stroke_demand_array(t)                         # (n, 2, 4): y, y', y'', y'''
    y, v, acc = (np.ascontiguousarray(d[:, :, k].T) for k in range(3))
    if variant == 'gravity_fixed':
        y0 = np.array(rig.mechanism.geometry.rest_strokes())[:, None] * np.ones((1, n))
        links = leg_loads(rig, y0, np.zeros_like(v), np.zeros_like(acc))
    elif variant == 'no_inertia':
        links = leg_loads(rig, y, np.zeros_like(v), np.zeros_like(acc))
    else:
        links = leg_loads(rig, y, v, acc)
    na = len(rig.actuators)
    force = np.empty((na, n))
    v_need = np.empty((na, n))
    v_ff = np.empty((na, n))
    ok = True
    s_v = {'positive_extends': 1.0, 'negative_extends': -1.0}[rig.controller.valve_polarity]
    for i, a in enumerate(rig.actuators):
        p = a.plant
        cyl, va = p.cylinder, p.valve
        cla, clb, clc = va.leakage_coefficient_a, va.leakage_coefficient_b, cyl.piston_leakage_coefficient
        fc, av = p.friction.coulomb, p.friction.viscous
        if variant == 'no_piston_leak':
            clc = 0.0
        if variant == 'no_port_leak':
            cla = clb = 0.0
        if variant == 'no_friction':
            fc = av = 0.0
        vf = a.effects.friction_velocity
        vel = np.zeros(n) if variant == 'holding' else v[i]
        force[i] = links[i] + fc * np.tanh(vel / vf) + av * vel
        pp = rig.supply.relief_pressure
        ff = ServoFeedforward(rig.controller_model(a, 'osffpid'), rig.controller_for(a))
        s_w = float(va.wiring_sign)
        for k in range(n):
            u, _, _, conv = steady_opening(vel[k], force[i, k], pp, cyl.cap_area, cyl.rod_area,
                                           va.valve_coefficient_a, va.valve_coefficient_b, cla, clb, clc,
                                           rig.controller.pressure_margin)
            ok = ok and bool(conv)
            v_need[i, k] = s_w * u                           # V = u / s_w (spec 0.2), s_w = +-1
            if variant == 'holding':
                v_ff[i, k] = 0.0
            else:
                o = ff.step(vel[k])
                v_ff[i, k] = s_v * (o.u_f0 + o.u_l + (o.u_f if rig.controller.friction_ff else 0.0))
    return HoldingProfile(t=t, force=force, v_need=v_need, v_ff=v_ff, converged=ok)


def _summary(x: np.ndarray) -> dict[str, float]:
    return {'mean_v': float(np.mean(x)), 'std_v': float(np.std(x)), 'ptp_v': float(np.ptp(x))}


def holding_split(rig, *, points_per_cycle: int = 400) -> dict[str, Any]:
    """The steady account of ``rig``'s plan under every :data:`SPLIT_VARIANTS` entry, per actuator: the
    rod force's range, V_need (the PID's feedback) and V_need - V_ff (the OSFFPID's feedback) as mean,
    standard deviation and peak-to-peak; ``motion_part`` the rig's V_need(y_d', F) - V_need(0, F) - V_ff (the
    motion's own pressure dependence the OSFF leaves out) and ``posture_part`` V_need(0, F(t)) - its rest value;
    ``dv_hold_df`` the holding voltage's slope in the rod force at the rest pose [V/N] (central difference of
    the steady law, +-5 N), also with c_lc = 0."""
    from ehas_control.laws.servo_steady import steady_opening
    prof = {k: holding_profile(rig, variant=k, points_per_cycle=points_per_cycle) for k in SPLIT_VARIANTS}
    out: dict[str, Any] = {'plan': rig.plan.type, 'frequency_hz': rig.plan.frequency, 'cycles': rig.plan.cycles,
                           'variants': dict(SPLIT_VARIANTS),
                           'converged': {k: p.converged for k, p in prof.items()},
                           'actuators': {}}
    base, hold = prof['rig'], prof['holding']
    rest = leg_rest_forces(rig)
    for i, a in enumerate(rig.actuators):
        entry: dict[str, Any] = {}
        for k, p in prof.items():
            entry[k] = {'force_min_n': float(p.force[i].min()), 'force_max_n': float(p.force[i].max()),
                        'pid_feedback': _summary(p.v_need[i]), 'osffpid_feedback': _summary(p.v_need[i] - p.v_ff[i])}
        entry['motion_part'] = _summary(base.v_need[i] - hold.v_need[i] - base.v_ff[i])
        entry['posture_part'] = _summary(hold.v_need[i] - hold.v_need[i][0])
        cyl, va = a.plant.cylinder, a.plant.valve
        args = (rig.supply.relief_pressure, cyl.cap_area, cyl.rod_area, va.valve_coefficient_a,
                va.valve_coefficient_b, va.leakage_coefficient_a, va.leakage_coefficient_b,
                cyl.piston_leakage_coefficient, rig.controller.pressure_margin)
        up = steady_opening(0.0, rest[i] + 5.0, *args)[0]
        dn = steady_opening(0.0, rest[i] - 5.0, *args)[0]
        entry['rest_force_n'] = float(rest[i])
        entry['v_hold_rest_v'] = float(va.wiring_sign * steady_opening(0.0, rest[i], *args)[0])
        entry['dv_hold_df_v_per_n'] = float(va.wiring_sign * (up - dn) / 10.0)
        args0 = args[:7] + (0.0, args[8])
        entry['dv_hold_df_no_piston_leak_v_per_n'] = float(
            va.wiring_sign * (steady_opening(0.0, rest[i] + 5.0, *args0)[0]
                              - steady_opening(0.0, rest[i] - 5.0, *args0)[0]) / 10.0)
        out['actuators'][a.name] = entry
    return out


def leg_rest_forces(rig) -> np.ndarray:
    """The rod forces [N] (compressive positive) that hold the leg at rest at its rest strokes."""
    from ehas_control.identification.leg_problem import leg_loads
    y0 = np.array(rig.mechanism.geometry.rest_strokes())[:, None]
    return leg_loads(rig, y0, np.zeros_like(y0), np.zeros_like(y0))[:, 0]
