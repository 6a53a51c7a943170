"""Ageing and fault injection of the emulated rig (issue 4, condition monitoring; thesis §4.6).

The rig's true parameters drift while the controllers keep their catalogue /
identified values, so the feedback has to absorb the difference. An
:class:`AgeingProfile` (rig YAML section ``rig.ageing``, per actuator
overridable; every default means *no ageing*) scales, as a function of the run
time t [s]:

* leakage coefficients c_lA, c_lB (valve wear, or an opened clearance),
* Coulomb and static friction F_c, F_s (seal degradation, clogged clearance),
* valve coefficients c_vA, c_vB (valve wear / lost metering gain),

each by ``max(0, 1 + rate t) * (fault_factor if t >= fault_time else 1)``: a
linear relative drift per second of run and/or a step fault at ``fault_time``.

The piston (cross-port) leakage coefficient c_lc (4.7j,k; the plant's
``cylinder.piston_leakage_coefficient``, laminar cap -> rod flow c_lc (P_c - P_r))
is healthy at 0 on the single-cylinder rig (Ch. 2/3 neglect it), so a relative
factor could never change it: it ages by *absolute* terms instead (a worn
piston-bore clearance),

    c_lc(t) = max(0, c_lc0 + piston_leakage_rate t + (fault_piston_leakage if t >= fault_time else 0)),

c_lc0 the rig's own value (:func:`aged_piston_leakage`).

:func:`apply_ageing` writes the aged values into a :class:`CylinderPlant`'s
parameter vector from a copy of the healthy baseline; ``CylinderPlant`` calls it
at the start of every ``advance`` with the tick time, so the offline simulator
and the plant node age identically (held over the tick). No rclpy.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..rig.schema import param

__all__ = ['AgeingProfile', 'ageing_factors', 'aged_piston_leakage', 'apply_ageing', 'apply_ageing_servo', 'HEALTHY']


@dataclass(frozen=True, kw_only=True)
class AgeingProfile:
    """Drift and step fault of the rig's valve and piston leakage, friction and valve coefficients (defaults: healthy)."""

    leakage_rate: float = param(0.0, unit='1/s', doc='relative change of c_lA, c_lB per second of run',
                                ref='thesis 4.6 (valve wear)', minimum=-1.0)
    friction_rate: float = param(0.0, unit='1/s', doc='relative change of F_c, F_s per second of run',
                                 ref='thesis 4.6 (seal degradation)', minimum=-1.0)
    valve_rate: float = param(0.0, unit='1/s', doc='relative change of c_vA, c_vB per second of run '
                              '(negative: wear reduces the metering gain)', ref='[A]', minimum=-1.0)
    fault_time: float = param(0.0, unit='s', doc='time of the step fault (the factors below apply from then on)',
                              minimum=0.0)
    fault_leakage_factor: float = param(1.0, unit='1', doc='step factor on c_lA, c_lB at fault_time',
                                        minimum=0.0, exclusive_minimum=True)
    fault_friction_factor: float = param(1.0, unit='1', doc='step factor on F_c, F_s at fault_time',
                                         minimum=0.0, exclusive_minimum=True)
    fault_valve_factor: float = param(1.0, unit='1', doc='step factor on c_vA, c_vB at fault_time',
                                      minimum=0.0, exclusive_minimum=True)
    piston_leakage_rate: float = param(0.0, unit='m^3/(s Pa) per s',
                                       doc='absolute change of the piston leakage c_lc per second of run '
                                       '(c_lc kept >= 0)', ref='thesis 4.6 (piston clearance), (4.7j,k)')
    fault_piston_leakage: float = param(0.0, unit='m^3/(s Pa)',
                                        doc='piston leakage c_lc added at fault_time (a step of the clearance)',
                                        ref='thesis 4.6 (piston clearance), (4.7j,k)', minimum=0.0)

    @property
    def healthy(self) -> bool:
        """True when the profile changes nothing at any time."""
        return (self.leakage_rate == 0.0 and self.friction_rate == 0.0 and self.valve_rate == 0.0
                and self.fault_leakage_factor == 1.0 and self.fault_friction_factor == 1.0
                and self.fault_valve_factor == 1.0 and self.piston_leakage_rate == 0.0
                and self.fault_piston_leakage == 0.0)


HEALTHY = AgeingProfile()


def ageing_factors(profile: AgeingProfile, t: float) -> tuple[float, float, float]:
    """(leakage, friction, valve) multipliers at run time ``t`` [s]."""
    fault = t >= profile.fault_time
    lk = max(0.0, 1.0 + profile.leakage_rate * t) * (profile.fault_leakage_factor if fault else 1.0)
    fr = max(0.0, 1.0 + profile.friction_rate * t) * (profile.fault_friction_factor if fault else 1.0)
    cv = max(0.0, 1.0 + profile.valve_rate * t) * (profile.fault_valve_factor if fault else 1.0)
    return lk, fr, cv


def aged_piston_leakage(profile: AgeingProfile, baseline: float, t: float) -> float:
    """Piston leakage c_lc [m^3/(s Pa)] at run time ``t`` [s] from the rig's own value ``baseline`` (absolute terms)."""
    c = baseline + profile.piston_leakage_rate * t
    if t >= profile.fault_time:
        c += profile.fault_piston_leakage
    return max(0.0, c)


def apply_ageing(params: np.ndarray, baseline: np.ndarray, profile: AgeingProfile, t: float) -> None:
    """Write the aged c_lA, c_lB, F_c, F_s, c_vA, c_vB, c_lc at time ``t`` into ``params`` (from ``baseline``).

    Deterministic: the same (baseline, profile, t) always gives the same vector.
    A valve factor of 0 is kept at 1e-12 of the baseline (the kernel divides by nothing,
    but a zero gain would make the pump solver's bracket degenerate).
    """
    from .cylinder_plant import _CLA, _CLB, _CLC, _CVA, _CVB, _FC, _FS
    lk, fr, cv = ageing_factors(profile, t)
    cv = max(cv, 1e-12)
    params[_CLA] = baseline[_CLA] * lk
    params[_CLB] = baseline[_CLB] * lk
    params[_FC] = baseline[_FC] * fr
    params[_FS] = baseline[_FS] * fr
    params[_CVA] = baseline[_CVA] * cv
    params[_CVB] = baseline[_CVB] * cv
    params[_CLC] = aged_piston_leakage(profile, baseline[_CLC], t)


def apply_ageing_servo(row: np.ndarray, baseline: np.ndarray, profile: AgeingProfile, t: float) -> None:
    """As :func:`apply_ageing` for one zero-lap servo actuator's row of the coupled stepper
    (:mod:`ehas_plant.physics.actuator`): c_lA, c_lB, F_c (this valve-cylinder pair has no
    separate breakaway F_s), c_vA, c_vB and the absolute piston-leakage terms of c_lc."""
    from .actuator import A_CLA, A_CLB, A_CLC, A_CVA, A_CVB, A_FC
    lk, fr, cv = ageing_factors(profile, t)
    cv = max(cv, 1e-12)
    row[A_CLA] = baseline[A_CLA] * lk
    row[A_CLB] = baseline[A_CLB] * lk
    row[A_FC] = baseline[A_FC] * fr
    row[A_CVA] = baseline[A_CVA] * cv
    row[A_CVB] = baseline[A_CVB] * cv
    row[A_CLC] = aged_piston_leakage(profile, baseline[A_CLC], t)
