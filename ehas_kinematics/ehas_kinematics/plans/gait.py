"""Trajectory primitives of the quadruped's plans (thesis 2.7.1, eqs. 2.11a-k, 5.2a, 5.3b-f, 5.6; spec 4.2, 4.3).

Every primitive returns the value and its first three time derivatives (x, x', x'', x''') at
the local time tau in [0, T] of its motion; it runs on floats (:data:`MATH`, plain ``math``,
the 1 kHz path) and on numpy arrays (:data:`NUMPY`, the plan checks) from one formula.

Swing-foot x, stride s, blending a_f in [0, 0.5] (2.11a-e)::

    T_s = pi T a_f / (1 + (pi - 2) a_f),  T_c = T - T_s                                      (2.11a,b)
    0 <= tau <= T_s/2:            x = a_f s (1 - cos(pi tau / T_s))                           (2.11c)
    T_s/2 <= tau <= T_s/2 + T_c:  x = a_f s (1 + (pi/T_s)(tau - T_s/2))                       (2.11d)
    T_s/2 + T_c <= tau <= T:      x = a_f s (1 + pi T_c/T_s - cos(pi (tau - T_c)/T_s))        (2.11e)

(a_f = 0: the linear limit x = s tau/T.) The body's X uses the same family (2.11i-k); with
a_f = 0.5 (T_s = T) and the stride s = s_f/2 it is the experiment's X_C = (s_f/4)(1 - cos(pi tau/T))
(5.2a). Swing-foot lift s_z: sinusoidal z = (s_z/2)(1 - cos(2 pi tau/T)) (2.11h, the
one used) or triangular (2.11f,g). Heave (5.6): Z = -(l/2)(1 - cos(2 pi tau/T_h)) over whole periods.

A :class:`Move` places one primitive on the plan's clock: before its start it contributes
its start value, after its end its end value, with zero derivatives outside [t0, t0 + T].
"""
from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np

from ehas_plant.errors import ConfigError

__all__ = ['Ops', 'MATH', 'NUMPY', 'blend_times', 'sine_line_sine', 'lift_sine', 'lift_triangle', 'heave',
           'Move', 'PROFILES']


class Ops(NamedTuple):
    """The elementary functions a primitive needs, for floats or arrays."""

    sin: Any
    cos: Any
    where: Any


def _where_scalar(c, a, b):
    return a if c else b


MATH = Ops(math.sin, math.cos, _where_scalar)
NUMPY = Ops(np.sin, np.cos, np.where)


def blend_times(period: float, a_f: float) -> tuple[float, float]:
    """(T_s, T_c) [s] of the sine-line-sine profile (2.11a,b)."""
    if not 0.0 <= a_f <= 0.5:
        raise ConfigError(f'blending parameter a_f = {a_f!r} must be in [0, 0.5] (2.11b)')
    t_s = math.pi * period * a_f / (1.0 + (math.pi - 2.0) * a_f)
    return t_s, period - t_s


def sine_line_sine(m: Ops, tau, period: float, stride: float, a_f: float):
    """(x, x', x'', x''') of the sine-line-sine profile at tau in [0, T] (2.11c-e)."""
    if a_f == 0.0:
        v = stride / period
        return tau * v, v + 0.0 * tau, 0.0 * tau, 0.0 * tau
    t_s, t_c = blend_times(period, a_f)
    amp, k = a_f * stride, math.pi / t_s
    # first and last pieces: a_f s (1 - cos phi) and a_f s (1 + k T_c - cos phi); same derivatives in phi
    first = tau <= 0.5 * t_s
    last = tau >= 0.5 * t_s + t_c
    phi = m.where(last, k * (tau - t_c), k * tau)
    s, c = m.sin(phi), m.cos(phi)
    curve = m.where(last, amp * (1.0 + k * t_c - c), amp * (1.0 - c))
    line = amp * (1.0 + k * (tau - 0.5 * t_s))
    on_curve = first | last
    return (m.where(on_curve, curve, line),
            m.where(on_curve, amp * k * s, amp * k + 0.0 * s),
            m.where(on_curve, amp * k * k * c, 0.0 * c),
            m.where(on_curve, -amp * k ** 3 * s, 0.0 * s))


def lift_sine(m: Ops, tau, period: float, lift: float):
    """(z, z', z'', z''') of the sinusoidal lift (s_z/2)(1 - cos(2 pi tau/T)) (2.11h, 5.3f)."""
    w = 2.0 * math.pi / period
    s, c = m.sin(w * tau), m.cos(w * tau)
    a = 0.5 * lift
    return a * (1.0 - c), a * w * s, a * w * w * c, -a * w ** 3 * s


def lift_triangle(m: Ops, tau, period: float, lift: float):
    """(z, z', z'', z''') of the triangular lift: up at 2 s_z/T to T/2, down after (2.11f,g)."""
    rising = tau <= 0.5 * period
    v = 2.0 * lift / period
    return (m.where(rising, v * tau, lift - v * (tau - 0.5 * period)), m.where(rising, v, -v) + 0.0 * tau,
            0.0 * tau, 0.0 * tau)


def heave(m: Ops, tau, period: float, length: float):
    """(Z, Z', Z'', Z''') of the heave offset -(l/2)(1 - cos(2 pi tau/T)): down by l and back (5.6, spec 4.2)."""
    z = lift_sine(m, tau, period, length)
    return -z[0], -z[1], -z[2], -z[3]


#: primitive names of a :class:`Move`
PROFILES = ('sine_line_sine', 'lift_sine', 'lift_triangle', 'heave')


class Move(NamedTuple):
    """One primitive on the plan's clock.

    ``target``: ('body', axis) or ('foot', leg, axis), axis 0..2 = X, Y, Z; ``duration`` T of the
    primitive (for 'heave' one period, run ``cycles`` times); ``size`` the stride, lift or heave length.
    """

    target: tuple
    profile: str
    t0: float
    duration: float
    size: float
    a_f: float = 0.5
    cycles: float = 1.0

    @property
    def t1(self) -> float:
        """End time [s]."""
        return self.t0 + self.duration * (self.cycles if self.profile == 'heave' else 1.0)

    def evaluate(self, m: Ops, t):
        """(value, d/dt, d2/dt2, d3/dt3) of the move's contribution at plan time t (held outside its span)."""
        t1 = self.t1
        tau = m.where(t < self.t0, 0.0, m.where(t > t1, t1 - self.t0, t - self.t0))
        inside = (t >= self.t0) & (t <= t1)
        if self.profile == 'sine_line_sine':
            out = sine_line_sine(m, tau, self.duration, self.size, self.a_f)
        elif self.profile == 'lift_sine':
            out = lift_sine(m, tau, self.duration, self.size)
        elif self.profile == 'lift_triangle':
            out = lift_triangle(m, tau, self.duration, self.size)
        elif self.profile == 'heave':
            out = heave(m, tau, self.duration, self.size)
        else:
            raise ConfigError(f'move profile = {self.profile!r}; valid choices are {list(PROFILES)}')
        return out[0], out[1] * inside, out[2] * inside, out[3] * inside
