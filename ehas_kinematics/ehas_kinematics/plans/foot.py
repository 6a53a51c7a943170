"""Foot motion plans of the serial leg (spec 4.1, thesis 4.9a,b) and their stroke demands.

With w = 2 pi f and the foot at rest f0 = (x_f0, z_f0) = FK(initial pose) (spec 1.1)::

    vertical (4.9a):  x = x_f0,               z = z_f0 + (L_s/2){sin(w t - pi/2) + 1} = z_f0 + (L_s/2)(1 - cos w t)
    circle   (4.9b):  x = x_f0 + rho sin w t, z = z_c + rho sin(w t - pi/2)          = z_c - rho cos w t

The vertical plan starts at rest and goes up first. The circle's centre is
z_c = z_f0 + rho (``circle_centre: rest``, spec 4.1 [R]: it starts at its lowest point,
the rest point, and runs counter-clockwise, +x and up first) or the printed
z_c = z_f0 (``circle_centre: printed``, spec 7 K1: it starts rho below the rest point).

A plan runs ``cycles`` periods from t = 0; before 0 and after :attr:`FootPlan.duration`
it holds its start or end point with zero derivatives. :meth:`FootPlan.stroke_demand`
is the per-tick path (plain ``math``, one scalar IK); :meth:`FootPlan.check` runs the
whole plan at every tick before start and raises :class:`ConfigError` at the first
infeasible time (spec 2.6). The ``*_array`` forms are numpy-vectorised and agree with
the scalar path to rounding (not bit for bit); a loop that must be bit-identical
between the graph and the offline simulator uses the scalar path in both.
"""
from __future__ import annotations

import abc
import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from ehas_plant.errors import ConfigError, SimulationError
from ehas_plant.rig.schema import choice, param

from ..leg import LegGeometry, LegIK, ik, ik_array

__all__ = ['FootPlanSettings', 'FootPlan', 'VerticalPlan', 'CirclePlan', 'PlanCheck', 'foot_plan']


@dataclass(frozen=True, kw_only=True)
class FootPlanSettings:
    """The leg's foot plan (spec 4.1): vertical reciprocation (4.9a) or circle (4.9b)."""

    type: str = choice('vertical', choices=('vertical', 'circle'), doc='foot path: vertical (4.9a) or circle (4.9b)',
                       ref='spec 4.1')
    frequency: float = param(1.0, unit='Hz', doc='plan frequency f (thesis: 0.1, 0.2, 0.5, 1.0 Hz)', ref='spec 4.1',
                             minimum=0, exclusive_minimum=True)
    cycles: float = param(2.0, unit='1', doc='number of periods run (n = 2 inferred)', ref='spec 4.1, 7 M2',
                          minimum=0, exclusive_minimum=True)
    vertical_stroke: float = param(0.070, unit='m', doc='vertical reciprocation length L_s (amplitude L_s/2)',
                                   ref='(4.9a), spec 4.1', minimum=0)
    circle_radius: float = param(0.040, unit='m', doc='circle radius rho', ref='(4.9b), spec 4.1', minimum=0)
    circle_centre: str = choice('rest', choices=('rest', 'printed'),
                                doc="circle centre z_c: 'rest' = z_f0 + rho (starts at the rest point) [R], "
                                    "'printed' = z_f0 as the OCR prints (4.9b)", ref='spec 4.1, 7 K1')
    settle_time: float = param(10.0, unit='s', doc='the loop holds the rest pose this long before the plan starts '
                               '[A]: the thesis records start from a leg already held by its controller (its '
                               'integral carrying the weight-holding voltage, spec 5.3); the indices are scored '
                               'over the plan only', minimum=0)

    @property
    def duration(self) -> float:
        """Plan length n / f [s] (the scored part; the run is settle_time longer)."""
        return self.cycles / self.frequency

    @property
    def run_duration(self) -> float:
        """Run length: the settling hold, then the plan [s]."""
        return self.settle_time + self.duration


class PlanCheck(NamedTuple):
    """A checked plan: the tick times [s] and the inverse kinematics at each (arrays)."""

    t: np.ndarray
    ik: LegIK


class FootPlan(abc.ABC):
    """Base of the foot plans: timing, the hold outside [0, duration], IK of the demand.

    Parameters
    ----------
    geometry : LegGeometry
        The leg the plan is for; its rest foot f0 is the plan's reference point.
    frequency : float
        f [Hz] (> 0).
    cycles : float
        Number of periods (> 0).
    """

    def __init__(self, geometry: LegGeometry, frequency: float, cycles: float) -> None:
        f, n = float(frequency), float(cycles)
        if not (math.isfinite(f) and f > 0.0):
            raise ConfigError(f'foot plan frequency = {frequency!r} Hz must be finite and > 0')
        if not (math.isfinite(n) and n > 0.0):
            raise ConfigError(f'foot plan cycles = {cycles!r} must be finite and > 0')
        self.geometry = geometry
        self.frequency = f
        self.cycles = n
        self.omega = 2.0 * math.pi * f
        self.duration = n / f
        self.x0, self.z0 = geometry.rest_foot()
        self._end = self._motion(self.duration)[:2]

    @abc.abstractmethod
    def _motion(self, t: float) -> tuple[float, float, float, float, float, float, float, float]:
        """The analytic foot path and derivatives at 0 <= t <= duration (math)."""

    @abc.abstractmethod
    def _motion_array(self, t: np.ndarray) -> tuple[np.ndarray, ...]:
        """The same over an array of times (numpy)."""

    def sample(self, t: float) -> tuple[float, float, float, float, float, float, float, float]:
        """Foot demand at ``t`` [s]: (x, z, x', z', x'', z'', x''', z''') [m, m/s, m/s^2, m/s^3].

        Raises
        ------
        SimulationError
            If ``t`` is NaN or infinite.
        """
        if t - t != 0.0:
            raise SimulationError(f'foot plan time t = {t!r} s is not finite')
        if t < 0.0:
            x, z = self._motion(0.0)[:2]
            return (x, z, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        if t > self.duration:
            return (self._end[0], self._end[1], 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        return self._motion(t)

    def sample_array(self, t) -> np.ndarray:
        """Vectorised :meth:`sample`: shape (len(t), 8), columns as in :meth:`sample`."""
        tt = np.asarray(t, dtype=float).ravel()
        if not np.all(np.isfinite(tt)):
            raise SimulationError('foot plan times must be finite')
        inside = (tt >= 0.0) & (tt <= self.duration)
        cols = self._motion_array(np.clip(tt, 0.0, self.duration))
        out = np.column_stack([np.broadcast_to(c, tt.shape) for c in cols]).astype(float)
        out[~inside, 2:] = 0.0
        return out

    def stroke_demand(self, t: float) -> tuple[tuple[float, float, float, float], tuple[float, float, float, float]]:
        """Stroke demands at ``t`` [s] through the IK, one scalar call per tick (spec 2.1).

        Returns
        -------
        tuple
            ((y_l, y_l', y_l'', y_l'''), (y_u, y_u', y_u'', y_u''')) [m, m/s, m/s^2, m/s^3].

        Raises
        ------
        SimulationError
            If the demand is infeasible (cannot happen for a plan that passed :meth:`check`).
        """
        r = ik(self.geometry, *self.sample(t))
        return (r.y_l, r.dy_l, r.ddy_l, r.dddy_l), (r.y_u, r.dy_u, r.ddy_u, r.dddy_u)

    def stroke_demand_array(self, t) -> np.ndarray:
        """Vectorised :meth:`stroke_demand`: shape (len(t), 2, 4) (actuator lower/upper, order 0..3).

        Raises
        ------
        ConfigError
            At the first infeasible time, naming it and the foot point.
        """
        tt = np.asarray(t, dtype=float).ravel()
        r = ik_array(self.geometry, *self.sample_array(tt).T, t=tt)
        return np.stack([np.column_stack(r.lower), np.column_stack(r.upper)], axis=1)

    def check(self, geometry: LegGeometry, dt: float) -> PlanCheck:
        """Run the whole plan at every tick t_k = k dt, 0 <= t_k <= duration (plus the end), on ``geometry``.

        Raises
        ------
        ConfigError
            At the first infeasible tick (reach, mounting branch or stroke range, spec 2.6),
            naming its time and foot point.
        """
        if not (math.isfinite(dt) and dt > 0.0):
            raise ConfigError(f'plan check tick dt = {dt!r} s must be finite and > 0')
        n = math.ceil(self.duration / dt - 1e-9)
        t = np.minimum(dt * np.arange(n + 1), self.duration)
        return PlanCheck(t, ik_array(geometry, *self.sample_array(t).T, t=t))


class VerticalPlan(FootPlan):
    """Vertical reciprocation (4.9a): z = z_f0 + (L_s/2)(1 - cos w t), x = x_f0, up first."""

    def __init__(self, geometry: LegGeometry, frequency: float, cycles: float, stroke: float) -> None:
        if not (math.isfinite(stroke) and stroke >= 0.0):
            raise ConfigError(f'vertical plan stroke L_s = {stroke!r} m must be finite and >= 0')
        self.stroke = float(stroke)
        super().__init__(geometry, frequency, cycles)

    def _motion(self, t):
        a, w = 0.5 * self.stroke, self.omega
        s, c = math.sin(w * t), math.cos(w * t)
        return (self.x0, self.z0 + a * (1.0 - c), 0.0, a * w * s, 0.0, a * w * w * c, 0.0, -a * w ** 3 * s)

    def _motion_array(self, t):
        a, w = 0.5 * self.stroke, self.omega
        s, c = np.sin(w * t), np.cos(w * t)
        return (self.x0, self.z0 + a * (1.0 - c), 0.0, a * w * s, 0.0, a * w * w * c, 0.0, -a * w ** 3 * s)


class CirclePlan(FootPlan):
    """Circle (4.9b): x = x_f0 + rho sin w t, z = z_c - rho cos w t, counter-clockwise.

    ``centre`` 'rest': z_c = z_f0 + rho (spec 4.1 [R]); 'printed': z_c = z_f0 (spec 7 K1).
    """

    def __init__(self, geometry: LegGeometry, frequency: float, cycles: float, radius: float,
                 centre: str = 'rest') -> None:
        if not (math.isfinite(radius) and radius >= 0.0):
            raise ConfigError(f'circle plan radius rho = {radius!r} m must be finite and >= 0')
        if centre not in ('rest', 'printed'):
            raise ConfigError(f"circle plan centre = {centre!r}; valid choices are ['rest', 'printed']")
        self.radius = float(radius)
        self.centre = centre
        super().__init__(geometry, frequency, cycles)

    def _motion(self, t):
        r, w = self.radius, self.omega
        s, c = math.sin(w * t), math.cos(w * t)
        return (self.x0 + r * s, self.z_c - r * c, r * w * c, r * w * s, -r * w * w * s, r * w * w * c,
                -r * w ** 3 * c, -r * w ** 3 * s)

    def _motion_array(self, t):
        r, w = self.radius, self.omega
        s, c = np.sin(w * t), np.cos(w * t)
        return (self.x0 + r * s, self.z_c - r * c, r * w * c, r * w * s, -r * w * w * s, r * w * w * c,
                -r * w ** 3 * c, -r * w ** 3 * s)

    @property
    def z_c(self) -> float:
        """Circle centre height z_c [m] (spec 4.1, 7 K1)."""
        return self.z0 + (self.radius if self.centre == 'rest' else 0.0)


def foot_plan(settings: FootPlanSettings, geometry: LegGeometry) -> FootPlan:
    """Build the plan of ``settings`` for the leg ``geometry`` (spec 4.1)."""
    if settings.type == 'vertical':
        return VerticalPlan(geometry, settings.frequency, settings.cycles, settings.vertical_stroke)
    if settings.type == 'circle':
        return CirclePlan(geometry, settings.frequency, settings.cycles, settings.circle_radius,
                          settings.circle_centre)
    raise ConfigError(f"foot plan type = {settings.type!r}; valid choices are ['vertical', 'circle']")
