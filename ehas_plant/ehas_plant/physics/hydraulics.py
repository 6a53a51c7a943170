"""Hydraulic component laws shared by the plant and the controllers' models.

Scalar laws (:func:`ehas_plant.physics.jit.scalar_law`): plain Python where Python calls them (the
controllers' nodes), inlined where compiled code calls them (the plant's kernels, the compiled offline loop),
with the same floats either way.
"""
from __future__ import annotations

import math

from .jit import scalar_law

__all__ = ['pump_pressure', 'pump_cutoff_pressure', 'stribeck_friction', 'coulomb_friction',
           'bell_leakage', 'sqrt_pos', 'signed_sqrt', 'orifice', 'orifice_and_slope']


@scalar_law
def pump_pressure(flow: float, cutin_pressure: float, nominal_flow: float, characteristic_flow: float) -> float:
    """Static pump curve P_p = P_ci [2 + coth((Q_p - Q_p0)/Q_c)] (2.5a, 3.2r, 3.7f).

    Valid for Q_p < Q_p0; the result falls below zero past Q_p0 - 0.549 Q_c.
    """
    x = (flow - nominal_flow) / characteristic_flow
    if x >= 0.0:
        x = -1e-12  # the curve's pole at Q_p0; callers stay below it
    return cutin_pressure * (2.0 + 1.0 / math.tanh(x))


@scalar_law
def pump_cutoff_pressure(cutin_pressure: float, nominal_flow: float, characteristic_flow: float) -> float:
    """Zero-flow pressure P_p0 = P_ci (2 - coth(Q_p0/Q_c)) of (2.5a)."""
    return cutin_pressure * (2.0 - 1.0 / math.tanh(nominal_flow / characteristic_flow))


@scalar_law
def stribeck_friction(v: float, coulomb: float, static: float, stribeck_velocity: float, viscous: float) -> float:
    """F_f = {F_c + (F_s - F_c) exp(-(v/v_s)^2)} sgn(v) + sigma_v v (2.2a); sgn(0) = 0."""
    s = 1.0 if v > 0.0 else (-1.0 if v < 0.0 else 0.0)
    r = v / stribeck_velocity
    return (coulomb + (static - coulomb) * math.exp(-r * r)) * s + viscous * v


@scalar_law
def coulomb_friction(v: float, coulomb: float, viscous: float) -> float:
    """F_f = F_c sgn(v) + sigma_v v (2.2b); sgn(0) = 0."""
    s = 1.0 if v > 0.0 else (-1.0 if v < 0.0 else 0.0)
    return coulomb * s + viscous * v


@scalar_law
def bell_leakage(p_cap: float, p_rod: float, amplitude: float, floor: float, width: float) -> tuple[float, float]:
    """Bell-shaped valve leakage (2.3a) split between the ports by (2.3b).

    Returns (Q_lA, Q_lB) [m^3/s]; both zero-pressure chambers give an even split.
    """
    pc = p_cap if p_cap > 1.0 else 1.0
    pr = p_rod if p_rod > 1.0 else 1.0
    ratio = pc / pr
    z = (1.0 - ratio) / (1.0 + ratio)
    total = 2.0 * amplitude * math.exp(-width * z * z) + floor
    sc = math.sqrt(pc)
    sr = math.sqrt(pr)
    return sc * total / (sc + sr), sr * total / (sc + sr)


@scalar_law
def sqrt_pos(x: float) -> float:
    """sqrt(max(x, 0))."""
    return math.sqrt(x) if x > 0.0 else 0.0


@scalar_law
def signed_sqrt(x: float) -> float:
    """sgn(x) sqrt(|x|)."""
    return math.sqrt(x) if x >= 0.0 else -math.sqrt(-x)


@scalar_law
def orifice(dp: float, transition: float) -> float:
    """Turbulent orifice root sgn(dp) sqrt(|dp|), laminar (linear) below ``transition`` [A].

    The blend  dp / sqrt(dp_t)  for |dp| < dp_t  keeps the flow's pressure
    sensitivity finite at zero drop (the square root's is infinite), which is what
    makes the chamber equations integrable with a fixed step; it equals the root
    and is continuous at |dp| = dp_t.
    """
    if dp >= transition:
        return math.sqrt(dp)
    if dp <= -transition:
        return -math.sqrt(-dp)
    return dp / math.sqrt(transition)


@scalar_law
def orifice_and_slope(dp: float, transition: float) -> tuple[float, float]:
    """:func:`orifice` and its slope d r / d(dp), with one square root (for Newton iterations)."""
    if dp >= transition:
        r = math.sqrt(dp)
        return r, 0.5 / r
    if dp <= -transition:
        r = math.sqrt(-dp)
        return -r, 0.5 / r
    s = 1.0 / math.sqrt(transition)
    return dp * s, s
