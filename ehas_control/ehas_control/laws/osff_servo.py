"""OSFF of the zero-lap servo valve (leg and quadruped; thesis 4.4, 4.7a-o, 5.7a-c, manipulators spec 3.4).

Written in the opening u = -V of spec 0.2 (extension-positive); the controller maps
it to the valve voltage with ``ControllerSettings.valve_polarity``. Per tick, from
y_d' only (P_p = the relief setting, no pressure sensors, no iteration)::

    u_ff = sgn(y_d') (|V_f0| + v_l* + v_f*)        (4.4; V_ff = -u_ff on the leg wiring)

    Sigma = A_c^3/c_vA^2 + A_r^3/c_vB^2                                   (4.7a, cubed areas: spec 7 V5)
    |V_f0| = |y_d'| sqrt(Sigma / (P_p A_c - F_eff))   y_d' >= 0 (extension, also at y_d' = 0)
           = |y_d'| sqrt(Sigma / (P_p A_r + F_eff))   y_d' <  0 (retraction)
    P_cf, P_rf: feedforward chamber pressures (spec 3.4, constant on each branch)
    v_l*  leak_ff_mode 'thesis':     (5.7b) / (5.7c) with c_lA = c_l,ff, c_lB = c_l,ff c_vB/c_vA (4.6c)
          leak_ff_mode 'consistent': sgn(y_d') (u_exact(y_d') - u_0(y_d')), u_exact from the steady law
                                     of spec 3.2 (model c_lA, c_lB, c_lc, rod force F_eff),
                                     u_0 = sgn(y_d') |V_f0|  (:mod:`ehas_control.laws.servo_steady`)
          leak_ff_mode 'off':        0
    v_f*  = |V_f0| (F_c + alpha_v |y_d'|) / (2 (P_p A_x -+ F_eff))  if friction_ff   (4.7l-o, first order)

The 3.4 pressures for a load F_eff (derived from the same force balance; F_eff = 0 gives
the spec's forms) with X_e = (P_p A_c - F_eff)/Sigma, X_r = (P_p A_r + F_eff)/Sigma::

    extension:  P_cf = P_p - A_c^2 X_e / c_vA^2     P_rf = A_r^2 X_e / c_vB^2
    retraction: P_cf = A_c^2 X_r / c_vA^2           P_rf = P_p - A_r^2 X_r / c_vB^2

The model comes from a rig's :class:`~ehas_plant.rig.params.HydraulicModel` through
:meth:`ServoValveModel.from_hydraulic_model` (bore/rod, c_vA, c_vB, c_lA, c_lB, c_lc,
F_c, viscous coefficient, relief pressure). SI units: m, s, Pa, N, V.
"""
from __future__ import annotations

import math
from typing import NamedTuple

from ehas_plant.physics.jit import compiled_law, scalar_law

from ehas_plant.errors import ConfigError

from .servo_steady import steady_opening

__all__ = ['ServoValveModel', 'ServoFeedforwardOutput', 'ServoFeedforward', 'LEAK_FF_MODES',
           'motive_sum', 'motive_gains', 'feedforward_pressures', 'thesis_leakage_voltages',
           'piston_leakage_byproduct', 'servo_osff_kernel']


#: values of ``ControllerSettings.leak_ff_mode`` (spec 3.4(b))
LEAK_FF_MODES = ('thesis', 'consistent', 'off')


class ServoValveModel(NamedTuple):
    """The servo feedforward's model of one valve-cylinder pair (spec 3.2, 3.3), SI units."""

    cap_area: float               #: A_c [m^2]
    rod_area: float               #: A_r [m^2]
    valve_coefficient_a: float    #: c_vA [m^3/(s V Pa^0.5)]
    valve_coefficient_b: float    #: c_vB [m^3/(s V Pa^0.5)]
    leakage_coefficient_a: float  #: c_lA [m^3/(s Pa^0.5)]
    leakage_coefficient_b: float  #: c_lB [m^3/(s Pa^0.5)]
    piston_leakage: float         #: c_lc [m^3/(s Pa)]
    coulomb: float                #: F_c [N]
    viscous: float                #: alpha_v [N s/m]
    supply_pressure: float        #: P_p = relief setting [Pa] (spec 3.1 item 2)

    @classmethod
    def from_hydraulic_model(cls, model) -> ServoValveModel:
        """Adapter from :class:`~ehas_plant.rig.params.HydraulicModel` (its existing fields only)."""
        cyl, va = model.cylinder, model.valve
        return cls(cyl.cap_area, cyl.rod_area, va.valve_coefficient_a, va.valve_coefficient_b,
                   va.leakage_coefficient_a, va.leakage_coefficient_b, cyl.piston_leakage_coefficient,
                   model.friction.coulomb, model.friction.viscous, model.pump.relief_pressure)


class ServoFeedforwardOutput(NamedTuple):
    """One tick, opening sense (u = -V on the leg): u_f0, u_l, u_f [V]; P_p, P_cf, P_rf [Pa]."""

    u_f0: float
    u_l: float
    u_f: float
    p_pump: float
    p_cap: float
    p_rod: float


def motive_sum(m: ServoValveModel) -> float:
    """Sigma = A_c^3/c_vA^2 + A_r^3/c_vB^2 [Pa s^2 V^2] of (4.7a) (spec 3.4(a), 7 V5)."""
    return m.cap_area ** 3 / m.valve_coefficient_a ** 2 + m.rod_area ** 3 / m.valve_coefficient_b ** 2


def _drive_forces(m: ServoValveModel, load_force: float) -> tuple[float, float]:
    fe = m.supply_pressure * m.cap_area - load_force
    fr = m.supply_pressure * m.rod_area + load_force
    if not (fe > 0.0 and fr > 0.0):
        raise ConfigError(f'servo_load_force = {load_force!r} N leaves no motive force: P_p A_c - F_eff = {fe:.4g} N, '
                          f'P_p A_r + F_eff = {fr:.4g} N must both be > 0')
    return fe, fr


def motive_gains(m: ServoValveModel, load_force: float = 0.0) -> tuple[float, float]:
    """|V_f0 / y_d'| [V s/m] for extension and retraction (4.7a, spec 3.4(a))."""
    fe, fr = _drive_forces(m, load_force)
    s = motive_sum(m)
    return math.sqrt(s / fe), math.sqrt(s / fr)


def feedforward_pressures(m: ServoValveModel, load_force: float = 0.0) -> tuple[tuple[float, float],
                                                                                  tuple[float, float]]:
    """((P_cf, P_rf) extension, (P_cf, P_rf) retraction) [Pa] of spec 3.4, for a load F_eff."""
    fe, fr = _drive_forces(m, load_force)
    s = motive_sum(m)
    pp, ac2, ar2 = m.supply_pressure, m.cap_area ** 2, m.rod_area ** 2
    cva2, cvb2 = m.valve_coefficient_a ** 2, m.valve_coefficient_b ** 2
    xe, xr = fe / s, fr / s
    return (pp - ac2 * xe / cva2, ar2 * xe / cvb2), (ac2 * xr / cva2, pp - ar2 * xr / cvb2)


def thesis_leakage_voltages(m: ServoValveModel, cla: float, clb: float,
                            load_force: float = 0.0) -> tuple[float, float]:
    """(v_l* extension, v_l* retraction) [V], opening-magnitude sense, of (5.7b) and (5.7c).

    Parameters
    ----------
    cla, clb : float
        The leakage coefficients the formula uses [m^3/(s Pa^0.5)] (c_l,ff in the controller).
    """
    (pce, pre), (pcr, prr) = feedforward_pressures(m, load_force)
    pp, cva, cvb = m.supply_pressure, m.valve_coefficient_a, m.valve_coefficient_b
    ext = ((clb * (math.sqrt(pre) - math.sqrt(pp - pre)) - cla * (math.sqrt(pp - pce) - math.sqrt(pce)))
           / (cva * math.sqrt(pp - pce) - cvb * math.sqrt(pre)))                                      # (5.7b)
    ret = ((cla * (math.sqrt(pcr) - math.sqrt(pp - pcr)) - clb * (math.sqrt(pp - prr) - math.sqrt(prr)))
           / (cvb * math.sqrt(pp - prr) - cva * math.sqrt(pcr)))                                      # (5.7c)
    return ext, ret


def piston_leakage_byproduct(m: ServoValveModel, cla: float, clb: float,
                             load_force: float = 0.0) -> tuple[float, float]:
    """(c_lc extension, c_lc retraction) [m^3/(s Pa)] of (4.7j) and (4.7k), the by-product of (5.7b,c).

    Spec 3.4(b): the two change sign between half cycles (non-physical); reported, not used.
    """
    (pce, pre), (pcr, prr) = feedforward_pressures(m, load_force)
    vle, vlr = thesis_leakage_voltages(m, cla, clb, load_force)
    pp, cva = m.supply_pressure, m.valve_coefficient_a
    ext = ((cva * vle + cla) * math.sqrt(pp - pce) - cla * math.sqrt(pce)) / (pce - pre)             # (4.7j)
    ret = ((cva * vlr + cla) * math.sqrt(pcr) - cla * math.sqrt(pp - pcr)) / (prr - pcr)             # (4.7k)
    return ext, ret


@scalar_law
def servo_osff_kernel(yd1, pp, k_ext, k_ret, vl_ext, vl_ret, pc_ext, pr_ext, pc_ret, pr_ret,
                      friction, fc, av, fden_ext, fden_ret,
                      consistent, load, ac, ar, cva, cvb, cla, clb, clc, margin):
    """One tick of the servo OSFF (module docstring; 4.4, 4.7a, 4.7l-o, 5.7b,c), opening sense.

    Returns
    -------
    tuple of float
        (u_f0, u_l, u_f [V], P_p, P_cf, P_rf [Pa]).
    """
    if yd1 >= 0.0:                       # extension branch, y_d' = 0 included (spec 3.4)
        s, k, vl, pc, pr, fden = 1.0, k_ext, vl_ext, pc_ext, pr_ext, fden_ext
    else:
        s, k, vl, pc, pr, fden = -1.0, k_ret, vl_ret, pc_ret, pr_ret, fden_ret
    u0 = k * yd1                         # = sgn(y_d') |V_f0|  (4.7a)
    mag0 = s * u0
    if consistent:
        u_exact = steady_opening(yd1, load, pp, ac, ar, cva, cvb, cla, clb, clc, margin)[0]
        ul = u_exact - u0
    else:
        ul = s * vl                      # (5.7b,c); vl = 0 when off
    uf = s * mag0 * (fc + av * abs(yd1)) / fden if friction else 0.0   # (4.7l-o)
    return u0, ul, uf, pp, pc, pr


class ServoFeedforward:
    """Servo-valve OSFF (module docstring); stateless, one :meth:`step_raw` per tick.

    Parameters
    ----------
    model : HydraulicModel or ServoValveModel
        The controller's model; a HydraulicModel goes through
        :meth:`ServoValveModel.from_hydraulic_model`.
    settings : ControllerSettings
        ``leak_ff_mode``, ``leak_ff_coefficient`` (c_l,ff), ``friction_ff``,
        ``servo_load_force`` (F_eff) and ``pressure_margin`` (guard of the consistent solve).
    """

    __slots__ = ('model', 'leak_mode', 'gains', 'pressures', 'leak_voltages', '_params', '_kernel')

    def __init__(self, model, settings) -> None:
        m = model if isinstance(model, ServoValveModel) else ServoValveModel.from_hydraulic_model(model)
        mode = settings.leak_ff_mode
        if mode not in LEAK_FF_MODES:
            raise ConfigError(f'controller.leak_ff_mode = {mode!r}; valid choices are {list(LEAK_FF_MODES)}')
        load = float(settings.servo_load_force)
        fe, fr = _drive_forces(m, load)
        self.model, self.leak_mode = m, mode
        self.gains = motive_gains(m, load)
        self.pressures = feedforward_pressures(m, load)
        if mode == 'thesis':              # c_lA = c_l,ff, c_lB = c_l,ff c_vB/c_vA (4.6c)
            cla = float(settings.leak_ff_coefficient)
            try:
                self.leak_voltages = thesis_leakage_voltages(
                    m, cla, cla * m.valve_coefficient_b / m.valve_coefficient_a, load)
            except ZeroDivisionError:
                raise ConfigError('leak_ff_mode thesis: (5.7b,c) is singular for this valve (c_vA sqrt(P_p - P_cf) '
                                  '= c_vB sqrt(P_rf)); use leak_ff_mode consistent or off') from None
        else:
            self.leak_voltages = (0.0, 0.0)
        (pce, pre), (pcr, prr) = self.pressures
        self._params = (m.supply_pressure, self.gains[0], self.gains[1], self.leak_voltages[0],
                        self.leak_voltages[1], pce, pre, pcr, prr,
                        bool(settings.friction_ff), m.coulomb, m.viscous, 2.0 * fe, 2.0 * fr,
                        mode == 'consistent', load, m.cap_area, m.rod_area, m.valve_coefficient_a,
                        m.valve_coefficient_b, m.leakage_coefficient_a, m.leakage_coefficient_b,
                        m.piston_leakage, float(settings.pressure_margin))
        # interpreted, as cheap as a numba dispatch; compiled where the consistent mode solves the steady law
        # per tick (a bisection of ~60 steps: ~0.2 ms a tick interpreted)
        self._kernel = compiled_law(servo_osff_kernel) if mode == 'consistent' else servo_osff_kernel

    def reset(self) -> None:
        """No state; present for symmetry with the other feedforwards."""

    def step_raw(self, yd1: float) -> tuple[float, float, float, float, float, float]:
        """As :meth:`step`, a plain tuple (fast path)."""
        return self._kernel(yd1, *self._params)

    def step(self, yd1: float) -> ServoFeedforwardOutput:
        """Feedforward for the demanded velocity y_d' [m/s] (opening sense, module docstring)."""
        return ServoFeedforwardOutput(*self._kernel(yd1, *self._params))
