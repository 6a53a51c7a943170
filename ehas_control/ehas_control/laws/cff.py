"""Conventional feedforward (CFF) of the CFFPI controller (thesis sec. 3.3, spec 2.2).

The CFF inverts the third-order actuator model (2.5l,m) under the restrictive
matching assumption c_vB/c_vA = c_lB/c_lA = lambda (2.4j), which forces equal
pressure drops at the metered ports, P_pf - P_cf = P_rf (3.3e). Per tick, driven
by the demand (y_d, y_d', y_d'', y_d''') only (no measured state)::

    0. initialisation ("no load", 3.5a), at construction and on reset():
         P_pf0 = f1(Q_l0)        pump curve (2.5a) at the at-rest leakage flow [A]
         P_cf  = P_pf0 A_r/(A_c + A_r),   P_rf = P_pf0 A_c/(A_c + A_r),   dP_cf/dt = dP_rf/dt = 0
    1. discharges: Q_Am (3.2t), Q_beta (3.2u) with the previous tick's pressure
       derivatives, bell total Q_l (2.3a / 3.2d) with the previous tick's pressures
    2. pump pressure P_pf = P_ci [2 + coth((Q_Am + Q_beta + Q_l - Q_p0)/Q_c)]   (3.2r)
    3. chamber pressures (3.4b,c) from the demanded load force (Stribeck friction 2.2a)
    4. backward-difference derivatives (3.5b,c)
    5. bell-leak split Q_lA, Q_lB (3.2e / 2.3b) with this tick's pressures
    6. voltage V_f = N / D_v (3.4a)

Retraction leakage sign s_l (Ambiguity A1), selected by
``ControllerSettings.retraction_signs``:

* ``'thesis'``: s_l = +1 in both branches, as printed in (3.4a) (the bell
  leakage subtracted from the metered flows in both directions);
* ``'physical'``: s_l = +1 for y_d' >= 0 and -1 for y_d' < 0. In retraction
  the pump-side land leaks P->A into the cap chamber and the rod chamber leaks
  B->T (spec 1.5), so the leakage flows change sign relative to the metered flows.

Guards [A] (spec 2.1 "Guard"): P_pf >= max(min_pump_pressure, 4 pressure_margin);
P_cf, P_rf clipped to [pressure_margin, P_pf - pressure_margin] (which keeps both
radicands of (3.4a) >= pressure_margin and preserves P_cf + P_rf = P_pf); the
chamber volumes V0c + A_c y_d and V0r - A_r y_d floored at 1 % of the dead
volumes (only reached by demands outside the stroke).

All SI: m, s, Pa, m^3/s, N, V.
"""
from __future__ import annotations

import math
from typing import NamedTuple

from ehas_plant.physics.jit import scalar_law

from ehas_plant.errors import ConfigError
from ehas_plant.physics.hydraulics import bell_leakage, pump_pressure, stribeck_friction

from .feedback import validate_period

__all__ = ['CffOutput', 'ConventionalFeedforward', 'cff_kernel', 'retraction_sign', 'clamp_chamber_pressures']


#: Fraction of the dead volume below which the chamber-volume denominators are floored [A].
VOLUME_FLOOR_FRACTION = 0.01


class CffOutput(NamedTuple):
    """One CFF tick: voltage V_f [V] (3.4a) and the estimates P_pf, P_cf, P_rf [Pa] (3.2r, 3.4b,c)."""

    v_f: float
    p_pump: float
    p_cap: float
    p_rod: float


def retraction_sign(convention: str, thesis: float, physical: float) -> float:
    """Pick a retraction-branch sign by ``ControllerSettings.retraction_signs``."""
    if convention == 'thesis':
        return thesis
    if convention == 'physical':
        return physical
    raise ConfigError(f"controller.retraction_signs = {convention!r}; valid choices are ['physical', 'thesis']")


@scalar_law
def clamp_chamber_pressures(pc: float, pr: float, pp: float, margin: float) -> tuple[float, float]:
    """Guard [A] (spec 2.1): feedforward chamber pressures kept in [margin, P_pf - margin]."""
    hi = pp - margin
    pc = margin if pc < margin else (hi if pc > hi else pc)
    pr = margin if pr < margin else (hi if pr > hi else pr)
    return pc, pr


@scalar_law
def cff_kernel(yd, yd1, yd2, yd3, pc_prev, pr_prev, dpc_prev, dpr_prev,
               dt, ac, ar, v0c, v0r, vmin_c, vmin_r, mass, k, preload, fc, fs, vs, sigma, beta, cva,
               ql0, ql1, al, pci, qp0, qc, s_l_ret, p_floor, margin):
    """One CFF tick, steps 1-6 of the module docstring (3.2r-u, 3.4a-c, 3.5b,c, 3.2e).

    Returns
    -------
    tuple of float
        (V_f [V], P_pf, P_cf, P_rf [Pa], dP_cf/dt, dP_rf/dt [Pa/s]); the last
        four are the state for the next tick.
    """
    lam = ar / ac
    ext = yd1 >= 0.0
    vc = v0c + ac * yd                          # cap-side oil volume
    if vc < vmin_c:
        vc = vmin_c
    vr = v0r - ar * yd                          # rod-side oil volume
    if vr < vmin_r:
        vr = vmin_r
    # 1. discharges
    if ext:
        q_am = ac * yd1                         # (3.2t)
        q_beta = dpc_prev * vc / beta           # (3.2u), cap chamber fed
    else:
        q_am = -ar * yd1
        q_beta = dpr_prev * vr / beta           # (3.2u), rod chamber fed
    qla_prev, qlb_prev = bell_leakage(pc_prev, pr_prev, ql0, ql1, al)
    ql = qla_prev + qlb_prev                    # (2.3a / 3.2d) total leakage
    # 2. pump pressure (3.2r) with guard
    pp = pump_pressure(q_am + q_beta + ql, pci, qp0, qc)
    if pp < p_floor:
        pp = p_floor
    # 3. chamber pressures (3.4b,c) with the Stribeck load (2.2a)
    fd = mass * yd2 + k * yd + preload + stribeck_friction(yd1, fc, fs, vs, sigma)
    pc = (fd + pp * ar) / (ac + ar)             # (3.4b)
    pr = (pp * ac - fd) / (ac + ar)             # (3.4c)
    pc, pr = clamp_chamber_pressures(pc, pr, pp, margin)
    # 4. backward differences (3.5b,c)
    dpc = (pc - pc_prev) / dt
    dpr = (pr - pr_prev) / dt
    # 5. leakage split (3.2e / 2.3b)
    sc = math.sqrt(pc)
    sr = math.sqrt(pr)
    qla = sc * ql / (sc + sr)
    qlb = sr * ql / (sc + sr)
    # 6. voltage (3.4a)
    sgn = 1.0 if yd1 > 0.0 else (-1.0 if yd1 < 0.0 else 0.0)
    r = yd1 / vs
    dff = -2.0 * yd1 * yd2 * (fs - fc) / (vs * vs) * math.exp(-r * r) * sgn + sigma * yd2   # d(2.2a)/dt
    s_l = 1.0 if ext else s_l_ret
    num = (mass * yd3 + dff + k * yd1 + beta * yd1 * (ac * ac / vc + ar * ar / vr)
           + s_l * beta * (ac * qla / vc + ar * qlb / vr))
    rad = pp - pc if ext else pc                # A4: sqrt(P_cf) in retraction
    den = beta * ac * cva * (1.0 / vc + lam * lam / vr) * math.sqrt(rad)
    return num / den, pp, pc, pr, dpc, dpr


class ConventionalFeedforward:
    """Stateful CFF voltage estimator (3.2r-u, 3.4a-c, 3.5a-c), one :meth:`step` per tick.

    Parameters
    ----------
    model : HydraulicModel
        The identified CFF set (``rig.controller_model(actuator, 'cffpi')``):
        bell leakage (2.3a,b), Stribeck friction (2.2a); a 'coulomb' friction
        model is used as (2.2b) by setting F_s = F_c. Only c_vA is used (the
        matching assumption sets c_vB = lambda c_vA).
    settings : ControllerSettings
        ``retraction_signs`` (s_l, see module docstring), ``min_pump_pressure``
        and ``pressure_margin`` (guards).
    dt : float
        Tick period [s], also the backward-difference step of (3.5b,c) [A14].

    Raises
    ------
    ConfigError
        If the model's leakage law is not 'bell', ``dt`` is not positive, or
        ``retraction_signs`` is unknown.
    """

    __slots__ = ('_params', '_p0', '_state', '_convention')

    def __init__(self, model, settings, dt: float) -> None:
        if model.leakage_model != 'bell':
            raise ConfigError(f'the CFF needs the bell leakage model (2.3a,b); the model has '
                              f'leakage_model = {model.leakage_model!r} (use the identified set \'cff\')')
        dt = validate_period(dt)
        cyl, fr, va, pu = model.cylinder, model.friction, model.valve, model.pump
        ac, ar = cyl.cap_area, cyl.rod_area
        fs = fr.static if model.friction_model == 'stribeck' else fr.coulomb
        margin = float(settings.pressure_margin)
        p_floor = max(float(settings.min_pump_pressure), 4.0 * margin)
        self._convention = settings.retraction_signs
        s_l_ret = retraction_sign(self._convention, 1.0, -1.0)
        self._params = (dt, ac, ar, cyl.dead_volume_cap, cyl.dead_volume_rod,
                        VOLUME_FLOOR_FRACTION * cyl.dead_volume_cap, VOLUME_FLOOR_FRACTION * cyl.dead_volume_rod,
                        cyl.mass, cyl.spring_rate, cyl.spring_preload,
                        fr.coulomb, fs, fr.stribeck_velocity, fr.viscous, model.bulk_modulus,
                        va.valve_coefficient_a, va.bell_leak_amplitude, va.bell_leak_floor, va.bell_leak_width,
                        pu.cutin_pressure, pu.nominal_flow, pu.characteristic_flow, s_l_ret, p_floor, margin)
        # (3.5a) "no load": P_cf0/P_rf0 = A_r/A_c = lambda, so the at-rest leakage is known before P_pf0 [A]
        lam = ar / ac
        # (bell_leakage floors pressures at 1 Pa, so pass the ratio scaled to MPa)
        qla, qlb = bell_leakage(lam * 1e6, 1e6, va.bell_leak_amplitude, va.bell_leak_floor, va.bell_leak_width)
        pp0 = max(pump_pressure(qla + qlb, pu.cutin_pressure, pu.nominal_flow, pu.characteristic_flow), p_floor)
        self._p0 = (pp0 * ar / (ac + ar), pp0 * ac / (ac + ar), 0.0, 0.0)
        self._state = self._p0

    @property
    def retraction_signs(self) -> str:
        """The sign convention in use ('physical' or 'thesis')."""
        return self._convention

    @property
    def initial_pump_pressure(self) -> float:
        """P_pf0 of (3.5a) [Pa]."""
        return self._p0[0] + self._p0[1]

    @property
    def state(self) -> tuple[float, float, float, float]:
        """(P_cf, P_rf [Pa], dP_cf/dt, dP_rf/dt [Pa/s]) carried to the next tick."""
        return self._state

    def reset(self) -> None:
        """Return to the "no load" initial condition (3.5a)."""
        self._state = self._p0

    def step_raw(self, yd: float, yd1: float, yd2: float, yd3: float) -> tuple[float, float, float, float]:
        """As :meth:`step` but returns a plain tuple (V_f, P_pf, P_cf, P_rf) (fast path)."""
        vf, pp, pc, pr, dpc, dpr = cff_kernel(yd, yd1, yd2, yd3, *self._state, *self._params)
        self._state = (pc, pr, dpc, dpr)
        return vf, pp, pc, pr

    def step(self, yd: float, yd1: float, yd2: float, yd3: float) -> CffOutput:
        """Advance one tick with the demand (y_d [m], y_d' [m/s], y_d'' [m/s^2], y_d''' [m/s^3]).

        Returns
        -------
        CffOutput
            V_f (3.4a) and the pressure estimates P_pf (3.2r), P_cf (3.4b), P_rf (3.4c).
        """
        return CffOutput(*self.step_raw(yd, yd1, yd2, yd3))
