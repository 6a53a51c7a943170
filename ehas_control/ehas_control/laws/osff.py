"""Order-separated feedforward (OSFF) of the OSFFPI controller (thesis sec. 3.4, spec 2.3).

The feedforward voltage is split by order of magnitude (3.6a)::

    V_f = V_f0 (motive) + v_fl (leakage) + v_fbeta (compressibility)

and each part is computed in sequence, without iteration, from the demand
(y_d, y_d', y_d'', y_d''') only. No port-ratio constraint: c_vA, c_vB are
independent (mismatch factor Omega = c_vB/(lambda c_vA), 2.4o). Per tick:

1. pump flow and pressure (3.7e,f): Q_pf = A_c y_d' (y_d' >= 0) or A_r |y_d'|,
   P_pf = P_ci [2 + coth((Q_pf - Q_p0)/Q_c)];
2. load force with the simple friction (2.2b): F_d = m y_d'' + k y_d + F_s0 + F_c sgn(y_d') + sigma_v y_d';
3. motive voltage (3.9a,b) V_f0 = y_d' sqrt(K/D_m), K = A_c^3 (1/c_vA^2 + lambda^3/c_vB^2),
   D_m = A_c P_pf - F_d (y_d' >= 0) or lambda A_c P_pf + F_d (y_d' < 0) (A3);
4. chamber pressures (3.9c-f) in the division-free form, D3 = A_c (1 + lambda/Omega^2);
5. leakage voltage (3.10a,b), with sign s_r in retraction;
6. compressibility voltage (3.11a,b), with sign s_b in retraction.

Retraction signs (Ambiguities A1, A2), by ``ControllerSettings.retraction_signs``:

* ``'thesis'``: s_r = +1, s_b = -1, as printed in (3.10b) and (3.11b);
* ``'physical'``: s_r = -1 (the P->A leak into the cap chamber needs extra
  A->T outflow, i.e. a more negative V), s_b = +1 (derived with signed V).

The branch is chosen on sgn(y_d') with y_d' = 0 in the extension branch (A11).

Guards [A] (spec 2.1): P_pf >= max(min_pump_pressure, 4 pressure_margin);
D_m >= 1 N; P_cf, P_rf clipped to [pressure_margin, P_pf - pressure_margin];
chamber volumes floored at 1 % of the dead volumes. All SI units.
"""
from __future__ import annotations

import math
from typing import NamedTuple

from ehas_plant.physics.jit import scalar_law

from ehas_plant.physics.hydraulics import coulomb_friction, pump_pressure

from .cff import VOLUME_FLOOR_FRACTION, clamp_chamber_pressures, retraction_sign

__all__ = ['OsffOutput', 'OrderSeparatedFeedforward', 'motive_gain', 'osff_kernel', 'MIN_MOTIVE_FORCE']


#: Floor of the motive-voltage denominator D_m [N] (spec 2.1 guard, "1 N") [A].
MIN_MOTIVE_FORCE = 1.0


class OsffOutput(NamedTuple):
    """One OSFF tick: V_f0, v_fl, v_fbeta [V] (3.9a,b, 3.10a,b, 3.11a,b) and P_pf, P_cf, P_rf [Pa] (3.7f, 3.9c-f)."""

    v_f0: float
    v_fl: float
    v_fbeta: float
    p_pump: float
    p_cap: float
    p_rod: float


def motive_gain(model) -> float:
    """K = A_c^3 (1/c_vA^2 + lambda^3/c_vB^2) [N s^2 V^2 / m^2] of the motive voltage (3.9a,b)."""
    ac = model.cylinder.cap_area
    lam = model.cylinder.area_ratio
    cva = model.valve.valve_coefficient_a
    cvb = model.valve.valve_coefficient_b
    return ac ** 3 * (1.0 / cva ** 2 + lam ** 3 / cvb ** 2)


@scalar_law
def osff_kernel(yd, yd1, yd2, yd3,
                ac, ar, v0c, v0r, vmin_c, vmin_r, mass, k, preload, fc, sigma, beta,
                cva, cvb, cla, clb, pci, qp0, qc, kmot, d3, omega2, s_r, s_b, p_floor, margin, dm_floor):
    """One OSFF tick, steps 1-6 of the module docstring (3.7e,f, 3.9a-f, 3.10a,b, 3.11a,b).

    Returns
    -------
    tuple of float
        (V_f0, v_fl, v_fbeta [V], P_pf, P_cf, P_rf [Pa]).
    """
    lam = ar / ac
    ext = yd1 >= 0.0
    # 1. pump flow and pressure (3.7e,f) with guard
    qp = ac * yd1 if ext else -ar * yd1
    pp = pump_pressure(qp, pci, qp0, qc)
    if pp < p_floor:
        pp = p_floor
    # 2. load force (2.2b)
    fd = mass * yd2 + k * yd + preload + coulomb_friction(yd1, fc, sigma)
    # 3. motive voltage (3.9a,b)
    dm = ac * pp - fd if ext else lam * ac * pp + fd
    if dm < dm_floor:
        dm = dm_floor
    vf0 = yd1 * math.sqrt(kmot / dm)
    # 4. chamber pressures (3.9c-f) = (2.5d-g)
    if ext:
        pc = pp - dm / d3
        pr = dm / (omega2 * d3)
    else:
        pc = dm / d3
        pr = pp - dm / (omega2 * d3)
    pc, pr = clamp_chamber_pressures(pc, pr, pp, margin)
    vc = v0c + ac * yd
    if vc < vmin_c:
        vc = vmin_c
    vr = v0r - ar * yd
    if vr < vmin_r:
        vr = vmin_r
    # 6. numerator of (3.11a,b): d/dt of the load force (simple friction)
    num = mass * yd3 + k * yd1 + sigma * yd2
    if ext:
        vfl = 0.5 * ((cla / cva) * math.sqrt(pc / (pp - pc)) + (clb / cvb) * math.sqrt((pp - pr) / pr))      # (3.10a)
        vfb = num / (beta * (cva * ac * math.sqrt(pp - pc) / vc + cvb * ar * math.sqrt(pr) / vr))           # (3.11a)
    else:
        vfl = s_r * 0.5 * ((cla / cva) * math.sqrt((pp - pc) / pc) + (clb / cvb) * math.sqrt(pr / (pp - pr)))  # (3.10b)
        vfb = s_b * num / (beta * (cva * ac * math.sqrt(pc) / vc + cvb * ar * math.sqrt(pp - pr) / vr))       # (3.11b)
    return vf0, vfl, vfb, pp, pc, pr


class OrderSeparatedFeedforward:
    """OSFF voltage estimator (3.6a-3.11b); stateless, one :meth:`step` per tick.

    Parameters
    ----------
    model : HydraulicModel
        The identified OSFF set (``rig.controller_model(actuator, 'osffpi')``).
        The OSFF uses the simple friction (2.2b) and the orifice leakage
        coefficients c_lA, c_lB (2.3c,d) by construction, whatever
        ``model.friction_model``/``leakage_model`` say (F_s, v_s and the bell
        parameters are not used).
    settings : ControllerSettings
        ``retraction_signs`` (s_r, s_b, see module docstring), ``min_pump_pressure``
        and ``pressure_margin`` (guards).
    """

    __slots__ = ('_params', '_convention', '_gain')

    def __init__(self, model, settings) -> None:
        cyl, fr, va, pu = model.cylinder, model.friction, model.valve, model.pump
        ac, ar, lam = cyl.cap_area, cyl.rod_area, cyl.area_ratio
        omega = model.mismatch_factor
        margin = float(settings.pressure_margin)
        p_floor = max(float(settings.min_pump_pressure), 4.0 * margin)
        self._convention = settings.retraction_signs
        s_r = retraction_sign(self._convention, 1.0, -1.0)
        s_b = retraction_sign(self._convention, -1.0, 1.0)
        self._gain = motive_gain(model)
        d3 = ac * (1.0 + lam / omega ** 2)
        self._params = (ac, ar, cyl.dead_volume_cap, cyl.dead_volume_rod,
                        VOLUME_FLOOR_FRACTION * cyl.dead_volume_cap, VOLUME_FLOOR_FRACTION * cyl.dead_volume_rod,
                        cyl.mass, cyl.spring_rate, cyl.spring_preload, fr.coulomb, fr.viscous, model.bulk_modulus,
                        va.valve_coefficient_a, va.valve_coefficient_b, va.leakage_coefficient_a,
                        va.leakage_coefficient_b, pu.cutin_pressure, pu.nominal_flow, pu.characteristic_flow,
                        self._gain, d3, omega ** 2, s_r, s_b, p_floor, margin, MIN_MOTIVE_FORCE)

    @property
    def retraction_signs(self) -> str:
        """The sign convention in use ('physical' or 'thesis')."""
        return self._convention

    @property
    def motive_gain(self) -> float:
        """K of (3.9a,b)."""
        return self._gain

    def reset(self) -> None:
        """No state; present for symmetry with :class:`ConventionalFeedforward`."""

    def step_raw(self, yd: float, yd1: float, yd2: float,
                 yd3: float) -> tuple[float, float, float, float, float, float]:
        """As :meth:`step` but returns a plain tuple (fast path)."""
        return osff_kernel(yd, yd1, yd2, yd3, *self._params)

    def step(self, yd: float, yd1: float, yd2: float, yd3: float) -> OsffOutput:
        """Feedforward for the demand (y_d [m], y_d' [m/s], y_d'' [m/s^2], y_d''' [m/s^3]).

        Returns
        -------
        OsffOutput
            V_f0 (3.9a,b), v_fl (3.10a,b), v_fbeta (3.11a,b), P_pf (3.7f), P_cf, P_rf (3.9c-f).
        """
        return OsffOutput(*osff_kernel(yd, yd1, yd2, yd3, *self._params))
