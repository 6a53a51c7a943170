"""Quadruped kinematics: body centre and feet <-> the twelve strokes (thesis 2.7.3, 5.2; spec 0.3, 1.4, 2.4, 2.5).

Frames (spec 0.3, 1.4). World {W}: Z up, X the walking direction, origin at the ground
projection C' of the body centre C at t = 0. The body stays level and does not rotate
(spec 0.3 [T]: no roll, pitch or yaw in any experiment), so its pose is the position of C
alone, (X_C, Y_C, Z_C); the anchors a_j lie in the plane of C::

    a_j = C + (s_xj S0/2, s_yj B/2, 0),  (s_x, s_y) = (+,+), (-,-), (+,-), (-,+) for j = 1..4   (5.5a-l, spec 2.5)

Legs 1 and 3 (X = +S0/2) lead in the +X walk; the thesis labels RF, LB, RB, LF are names
only (spec 1.4, 7 K2). Each leg's plane contains X and turns about the roll axis t_j (parallel
to X through a_j) by theta_j, positive outwards. Relative foot (2.12a-c) r_j = F_j - a_j, its
outward lateral component v = s_yj r_y. Leg-plane coordinates (spec 2.5 step 4)::

    exact ('roll_model: exact', spec 2.5):   x = sigma_j r_x,  z = -sqrt(r_z^2 + v^2),  theta = atan2(v, -r_z)
    thesis ('small_angle', 2.14c, 7 K6):     x = sigma_j r_x,  z = r_z,                 theta = atan2(v, -r_z)

and back (FK): r = (sigma x, s_y (-z sin theta), z cos theta), resp. (sigma x, s_y (-z tan theta), z)
(2.14c). sigma_j is the leg's knee direction (``knee_layout``, spec 1.4 [A]). (x, z) go through
the serial leg's IK/FK (:mod:`ehas_kinematics.leg`, spec 2.1, 2.2; thesis 4.1, 4.8, 2.13a,b,
2.14a,b). The transverse cylinder (spec 2.4, thesis 2.13c; pins t_c, t_r at a t_c, a t_r from a_j,
angle t_c-a-t_r = 90 deg + theta, spec 1.4 [A])::

    L_t^2 = at_c^2 + at_r^2 + 2 at_c at_r sin theta,   y_t = L_t - L_t,closed          (spec 2.4 IK)
    theta = acos((at_c^2 + at_r^2 - L_t^2)/(2 at_c at_r)) - pi/2                         (2.13c)

Derivatives up to the jerk by the exact chain rule: the polar pair (rho, theta) of
w = -r_z + i v follows from (log w)' = w'/w, (log w)'' = w''/w - (w'/w)^2,
(log w)''' = w'''/w - 3 (w'/w)(w''/w) + 2 (w'/w)^3 (theta^(n) = Im, (ln rho)^(n) = Re), the
leg's strokes from its own chain (leg.py) and y_t from the triangle chain of spec 2.1.

Centre of mass (spec 1.2; thesis 2.7.1 concentrates the mass at C): the body mass at C plus
a body offset [A], and per leg the four Table 2.2 masses at their COM points
(:func:`ehas_kinematics.leg_kernel.leg_points`); the upper cylinder is left out (spec 7 G4).

Feasibility: the leg's (reach, mounting branch, stroke range, spec 2.6) and the transverse
stroke range. :func:`ik` (scalar, plain ``math``, the 1 kHz path) raises SimulationError,
:func:`ik_array` (plans) ConfigError naming the first failing time and leg; :func:`fk` never raises.
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
from ehas_plant.physics.jit import compiled

from ehas_plant.errors import ConfigError, SimulationError
from ehas_plant.rig.schema import choice, param

from . import leg_kernel as K
from .leg import (STROKE_ROUNDING, LegGeometry, LegIK, fk as leg_fk, foot_jacobian as leg_foot_jacobian, ik as leg_ik,
                  ik_array_unchecked as leg_ik_array_unchecked, infeasibility as leg_infeasibility,
                  triangle_length_derivatives)

__all__ = ['LEG_NUMBERS', 'LEG_LABELS', 'ANCHOR_SIGNS', 'ACTUATOR_KINDS', 'ACTUATOR_NAMES', 'N_ACTUATORS',
           'TransverseGeometry', 'QuadrupedMasses', 'QuadrupedGeometry', 'QuadrupedLegIK', 'QuadrupedIK',
           'QuadrupedFK', 'ik', 'ik_array', 'ik_array_unchecked', 'fk', 'foot_jacobian', 'centre_of_mass',
           'body_from_stance', 'leg_name']

_MM = 1e-3

#: leg numbers j (spec 1.4); index j - 1 in every per-leg array
LEG_NUMBERS = (1, 2, 3, 4)
#: the thesis' labels of legs 1..4 (names only: they do not match the coordinates, spec 1.4, 7 K2)
LEG_LABELS = ('RF', 'LB', 'RB', 'LF')
#: (s_x, s_y) of anchor j relative to C (spec 2.5 step 2, 5.5 with the signs rebuilt, 7 K2)
ANCHOR_SIGNS = ((1, 1), (-1, -1), (1, -1), (-1, 1))
#: the three actuators of a leg, in their order within the leg (spec 0.3)
ACTUATOR_KINDS = ('lower', 'upper', 'transverse')
#: the twelve valves, leg-major: lower_1, upper_1, transverse_1, lower_2, ...
ACTUATOR_NAMES = tuple(f'{k}_{j}' for j in LEG_NUMBERS for k in ACTUATOR_KINDS)
N_ACTUATORS = 12


def leg_name(j: int) -> str:
    """'leg 4 (LF)': leg number and thesis label, as the errors name a leg."""
    return f'leg {j} ({LEG_LABELS[j - 1]})'


@dataclass(frozen=True, kw_only=True)
class TransverseGeometry:
    """Transverse (roll) cylinder C_t between the body and the hip system H_j (spec 1.4, 2.4), SI units."""

    at_c: float = param(300 * _MM, unit='m', doc='anchor -> transverse cap pin t_c [A]', ref='spec 1.4, 7 M6',
                        minimum=0, exclusive_minimum=True)
    at_r: float = param(120 * _MM, unit='m', doc='anchor -> transverse rod pin t_r (on H_j); angle '
                        't_c-a-t_r = 90 deg + theta [A]', ref='spec 1.4, 7 M6', minimum=0, exclusive_minimum=True)
    closed_length: float = param(298.75 * _MM, unit='m', doc='pin-to-pin length at y_t = 0 [A]: the rest roll '
                                 'theta_0 = 2.925 deg (foot b/2 outwards) at mid-stroke (29.997 mm)',
                                 ref='spec 1.4', minimum=0, exclusive_minimum=True)
    stroke: float = param(60 * _MM, unit='m', doc='usable stroke, y_t in [0, stroke] (the same cylinder as the '
                          'legs\') [T]', ref='spec 1.3', minimum=0, exclusive_minimum=True)

    def validate(self, path: str = '') -> None:
        """The stroke's lengths must lie strictly inside the triangle |at_c - at_r| .. at_c + at_r."""
        p = f'{path}.' if path else ''
        lo, hi = abs(self.at_c - self.at_r), self.at_c + self.at_r
        if not (lo < self.closed_length and self.closed_length + self.stroke < hi):
            raise ConfigError(f'parameter {p + "closed_length"!r} = {self.closed_length!r} m: the lengths '
                              f'{self.closed_length:.6g}..{self.closed_length + self.stroke:.6g} m must lie inside '
                              f'the transverse triangle {lo:.6g}..{hi:.6g} m')

    def theta(self, y_t):
        """Roll theta [rad] of a stroke y_t [m] (2.13c); acos argument clipped (never NaN)."""
        a, b = self.at_c, self.at_r
        big = np.asarray(y_t, dtype=float) + self.closed_length
        th = np.arccos(np.clip((a * a + b * b - big * big) / (2.0 * a * b), -1.0, 1.0)) - 0.5 * math.pi
        return float(th) if np.ndim(y_t) == 0 else th

    def stroke_of(self, theta):
        """Stroke y_t [m] of a roll theta [rad] (spec 2.4 IK)."""
        a, b = self.at_c, self.at_r
        y = np.sqrt(a * a + b * b + 2.0 * a * b * np.sin(theta)) - self.closed_length
        return float(y) if np.ndim(theta) == 0 else y


@dataclass(frozen=True, kw_only=True)
class QuadrupedMasses:
    """Masses of the centre-of-mass estimate [kg] (spec 1.2, Table 2.2 read as kg, spec 7 G3)."""

    body_mass: float = param(60.0, unit='kg', doc='body: frame, manifold, 12 valves, hips, transverse cylinders '
                             '[A] (spec range 40-130 kg)', ref='spec 1.2, 7 M6', minimum=0, exclusive_minimum=True)
    body_com_x: float = param(0.0, unit='m', doc='body COM relative to the body centre C along X [A]: at C '
                              '(thesis 2.7.1: the mass at the geometric centre)', ref='thesis 2.7.1')
    body_com_y: float = param(0.0, unit='m', doc='body COM relative to C along Y [A]', ref='thesis 2.7.1')
    body_com_z: float = param(0.0, unit='m', doc='body COM relative to C along Z [A]', ref='thesis 2.7.1')
    upper_member_mass: float = param(3.6, unit='kg', doc='W_u, upper member M of each leg, COM at hc_u [T]',
                                     ref='Table 2.2, spec 1.1, 7 G3', minimum=0)
    lower_member_mass: float = param(2.5, unit='kg', doc='W_l, lower member L of each leg, COM at kc_l [T]',
                                     ref='Table 2.2, spec 1.1, 7 G3', minimum=0)
    lower_cylinder_body_mass: float = param(2.4, unit='kg', doc='W_c, lower cylinder body, COM at l_c c_c [T]',
                                            ref='Table 2.2, spec 1.1, 7 G3', minimum=0)
    lower_piston_mass: float = param(0.4, unit='kg', doc='W_p, lower piston + rod, COM at l_r c_p [T]',
                                     ref='Table 2.2, spec 1.1, 7 G3', minimum=0)

    @property
    def leg_masses(self) -> tuple[float, float, float, float]:
        """(upper member, lower member, lower cylinder body, lower piston) [kg] of one leg."""
        return (self.upper_member_mass, self.lower_member_mass, self.lower_cylinder_body_mass,
                self.lower_piston_mass)

    @property
    def total(self) -> float:
        """Whole machine [kg]: the body and four legs."""
        return self.body_mass + 4.0 * sum(self.leg_masses)


@dataclass(frozen=True, kw_only=True)
class QuadrupedGeometry:
    """The quadruped: four serial legs on a level body (spec 1.4), SI units."""

    leg: LegGeometry = LegGeometry()
    transverse: TransverseGeometry = TransverseGeometry()
    masses: QuadrupedMasses = QuadrupedMasses()
    anchor_spacing_x: float = param(800 * _MM, unit='m', doc='S0, anchor spacing along X [A]', ref='spec 1.4, 7 M6',
                                    minimum=0, exclusive_minimum=True)
    anchor_spacing_y: float = param(500 * _MM, unit='m', doc='B, anchor spacing along Y [A]', ref='spec 1.4, 7 M6',
                                    minimum=0, exclusive_minimum=True)
    foot_offset: float = param(100 * _MM, unit='m', doc='b: each foot b/2 outwards (Y) of its anchor [A]',
                               ref='spec 1.4, thesis 2.7.1, 7 M6', minimum=0)
    anchor_height: float = param(978.5 * _MM, unit='m', doc='z_a, height of C and the anchors above the ground at '
                                 'rest [A]: 979.8 mm in-plane foot distance at (alpha_0, beta_0) times cos theta_0',
                                 ref='spec 1.4, 7 M6', minimum=0, exclusive_minimum=True)
    knee_layout: str = choice('all_forward', choices=('all_forward', 'rear_mirrored'),
                              doc="knee direction sigma_j: 'all_forward' sigma = +1 for all legs [A]; "
                                  "'rear_mirrored' sigma_2 = sigma_4 = -1 (the thesis' pairing remark, 7 K3)",
                              ref='spec 1.4, 7 K3')
    roll_model: str = choice('exact', choices=('exact', 'small_angle'),
                             doc="leg-plane z and roll: 'exact' z = -sqrt(r_z^2 + v^2) (spec 2.5); "
                                 "'small_angle' z = r_z, v = -z tan theta (thesis 2.14c, 7 K6)",
                             ref='spec 2.5, 7 K6')

    def validate(self, path: str = '') -> None:
        """The leg and transverse geometry, and the rest rectangle (5.1) feasible on every actuator."""
        p = f'{path}.' if path else ''
        self.leg.validate(p + 'leg')
        self.transverse.validate(p + 'transverse')
        try:
            ik(self, _rest_demand_body(self), _rest_demand_feet(self))
        except SimulationError as err:
            raise ConfigError(f'{path or "quadruped"}: rest rectangle (5.1) at anchor_height = '
                              f'{self.anchor_height!r} m is infeasible: '
                              f'{err}') from None

    def sigma(self, j: int) -> int:
        """Knee direction sigma_j = +-1 of leg j (sign of its leg-frame +x along world +X, spec 1.4)."""
        return -1 if (self.knee_layout == 'rear_mirrored' and j in (2, 4)) else 1

    def anchor_offset(self, j: int) -> tuple[float, float, float]:
        """a_j - C [m] (5.5a-l, spec 2.5 step 2)."""
        sx, sy = ANCHOR_SIGNS[j - 1]
        return (0.5 * sx * self.anchor_spacing_x, 0.5 * sy * self.anchor_spacing_y, 0.0)

    def rest_body(self) -> tuple[float, float, float]:
        """C at t = 0: (0, 0, z_a) (5.1a)."""
        return (0.0, 0.0, self.anchor_height)

    def rest_feet(self) -> tuple[tuple[float, float, float], ...]:
        """Feet of the rest rectangle (5.1b-e): (s_x S0/2, s_y (B + b)/2, 0) for legs 1..4."""
        return tuple((0.5 * sx * self.anchor_spacing_x, 0.5 * sy * (self.anchor_spacing_y + self.foot_offset), 0.0)
                     for sx, sy in ANCHOR_SIGNS)

    def rest_strokes(self) -> tuple[float, ...]:
        """The twelve strokes [m] of the rest rectangle (order ACTUATOR_NAMES)."""
        return tuple(s[0] for s in ik(self, _rest_demand_body(self), _rest_demand_feet(self)).strokes())

    @functools.cached_property
    def _signs(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(sigma_j, s_yj, anchor offsets (4, 3)) as arrays."""
        sig = np.array([self.sigma(j) for j in LEG_NUMBERS], dtype=float)
        sy = np.array([s[1] for s in ANCHOR_SIGNS], dtype=float)
        off = np.array([self.anchor_offset(j) for j in LEG_NUMBERS], dtype=float)
        return sig, sy, off


def _rest_demand_body(geo: QuadrupedGeometry):
    return (geo.rest_body(), (0.0,) * 3, (0.0,) * 3, (0.0,) * 3)


def _rest_demand_feet(geo: QuadrupedGeometry):
    return tuple((f, (0.0,) * 3, (0.0,) * 3, (0.0,) * 3) for f in geo.rest_feet())


class QuadrupedLegIK(NamedTuple):
    """One leg's inverse kinematics: the leg-plane IK, the roll and the transverse stroke (floats or arrays).

    ``plane`` holds the leg-plane foot (x, z) and its derivatives, order 0..3 [m, m/s^n].
    """

    leg: LegIK
    theta: Any
    dtheta: Any
    ddtheta: Any
    dddtheta: Any
    y_t: Any
    dy_t: Any
    ddy_t: Any
    dddy_t: Any
    plane: tuple

    @property
    def lower(self) -> tuple[Any, Any, Any, Any]:
        """(y_l, y_l', y_l'', y_l''')."""
        return self.leg.lower

    @property
    def upper(self) -> tuple[Any, Any, Any, Any]:
        """(y_u, y_u', y_u'', y_u''')."""
        return self.leg.upper

    @property
    def transverse(self) -> tuple[Any, Any, Any, Any]:
        """(y_t, y_t', y_t'', y_t''')."""
        return self.y_t, self.dy_t, self.ddy_t, self.dddy_t


class QuadrupedIK(NamedTuple):
    """The four legs' inverse kinematics (index j - 1)."""

    legs: tuple[QuadrupedLegIK, QuadrupedLegIK, QuadrupedLegIK, QuadrupedLegIK]

    def strokes(self):
        """The twelve (y, y', y'', y''') in the order ACTUATOR_NAMES: a tuple of 4-tuples (scalar IK) or an
        array (n, 12, 4) (array IK)."""
        rows = [a for lg in self.legs for a in (lg.lower, lg.upper, lg.transverse)]
        if isinstance(rows[0][0], float):
            return tuple(rows)
        return np.stack([np.stack(np.broadcast_arrays(*r), axis=-1) for r in rows], axis=-2)


def _polar(m, exact: bool, u, v):
    """Leg-plane z and roll theta, each with derivatives 0..3, of the pair u = -r_z, v = outward r_y
    (module doc: w = u + i v, log w)."""
    w0 = u[0] + 1j * v[0]
    q1, q2, q3 = (u[1] + 1j * v[1]) / w0, (u[2] + 1j * v[2]) / w0, (u[3] + 1j * v[3]) / w0
    l1 = q1
    l2 = q2 - q1 * q1
    l3 = q3 - 3.0 * q1 * q2 + 2.0 * q1 * q1 * q1
    theta = (m.atan2(v[0], u[0]), l1.imag, l2.imag, l3.imag)
    if exact:
        rho = m.sqrt(u[0] * u[0] + v[0] * v[0])
        g1, g2, g3 = l1.real, l2.real, l3.real
        z = (-rho, -rho * g1, -rho * (g2 + g1 * g1), -rho * (g3 + 3.0 * g1 * g2 + g1 * g1 * g1))
    else:
        z = (-u[0], -u[1], -u[2], -u[3])
    return z, theta


def _transverse_chain(m, tg: TransverseGeometry, theta):
    """(y_t, y_t', y_t'', y_t''') of theta and its derivatives (spec 2.4; psi_t = pi/2 + theta, spec 1.4)."""
    a, b = tg.at_c, tg.at_r
    psi = theta[0] + 0.5 * math.pi
    big = m.sqrt(a * a + b * b - 2.0 * a * b * m.cos(psi))
    return (big - tg.closed_length, *triangle_length_derivatives(a * b, psi, big, theta[1], theta[2], theta[3]))


class _Ops(NamedTuple):
    sin: Any
    cos: Any
    sqrt: Any
    atan2: Any


_MATH = _Ops(math.sin, math.cos, math.sqrt, math.atan2)
_NUMPY = _Ops(np.sin, np.cos, np.sqrt, np.arctan2)


def _plane_demand(m, geo: QuadrupedGeometry, j: int, r):
    """Leg j: relative foot r[n][k] (world axes) -> leg-plane x, z and roll theta, each order 0..3."""
    sy = ANCHOR_SIGNS[j - 1][1]
    s = geo.sigma(j)
    x = tuple(s * r[n][0] for n in range(4))
    z, theta = _polar(m, geo.roll_model == 'exact', tuple(-r[n][2] for n in range(4)),
                      tuple(sy * r[n][1] for n in range(4)))
    return x, z, theta


def _transverse_why(tg: TransverseGeometry, y_t: float, theta: float) -> str:
    if not math.cos(theta) > 0.0:
        return f'roll theta = {math.degrees(theta):.1f} deg past the transverse dead point (|theta| < 90 deg)'
    if not -STROKE_ROUNDING <= y_t <= tg.stroke + STROKE_ROUNDING:
        return f'transverse stroke {y_t / _MM:.1f} mm outside 0..{tg.stroke / _MM:g} mm'
    return ''


def ik(geometry: QuadrupedGeometry, body, feet) -> QuadrupedIK:
    """Scalar inverse kinematics of the body centre and the four feet, plain ``math`` (spec 2.5).

    Parameters
    ----------
    body : sequence
        C and its derivatives: body[n] = (X, Y, Z)^(n), n = 0..3 [m, m/s^n] (the body is level).
    feet : sequence
        feet[j - 1][n] = (X, Y, Z)^(n) of foot j in {W}.

    Raises
    ------
    SimulationError
        Naming the leg and its leg-plane point if a demand is infeasible (leg: spec 2.6;
        transverse: stroke range, dead point). Never returns NaN.
    """
    legs = []
    for j in LEG_NUMBERS:
        off = geometry.anchor_offset(j)
        fj = feet[j - 1]
        f0, c0 = fj[0], body[0]
        r = ((f0[0] - c0[0] - off[0], f0[1] - c0[1] - off[1], f0[2] - c0[2] - off[2]),
             *((fn[0] - cn[0], fn[1] - cn[1], fn[2] - cn[2]) for fn, cn in zip(fj[1:], body[1:])))
        x, z, theta = _plane_demand(_MATH, geometry, j, r)
        try:
            lr = leg_ik(geometry.leg, x[0], z[0], x[1], z[1], x[2], z[2], x[3], z[3])
        except SimulationError as err:
            raise SimulationError(f'quadruped {leg_name(j)}: {err}') from None
        tr = _transverse_chain(_MATH, geometry.transverse, theta)
        why = _transverse_why(geometry.transverse, tr[0], theta[0])
        if why:
            raise SimulationError(f'quadruped {leg_name(j)}: {why}')
        legs.append(QuadrupedLegIK(lr, *theta, *tr, plane=(x, z)))
    return QuadrupedIK(tuple(legs))


def ik_array_unchecked(geometry: QuadrupedGeometry, body, feet) -> tuple[QuadrupedIK, np.ndarray]:
    """Vectorised IK without refusal: (QuadrupedIK of arrays (n,), feasibility mask (n, 4) per leg).

    ``body`` array (n, 4, 3) [sample, order, axis]; ``feet`` array (n, 4, 4, 3) [sample, leg, order, axis].
    """
    body = np.asarray(body, dtype=float)
    feet = np.asarray(feet, dtype=float)
    if body.ndim != 3 or body.shape[1:] != (4, 3) or feet.shape != (body.shape[0], 4, 4, 3):
        raise ConfigError(f'quadruped IK arrays: body (n, 4, 3) and feet (n, 4, 4, 3) expected, got '
                          f'{body.shape} and {feet.shape}')
    legs, ok = [], np.ones((body.shape[0], 4), dtype=bool)
    tg = geometry.transverse
    for j in LEG_NUMBERS:
        rel = feet[:, j - 1] - body
        rel[:, 0] -= np.asarray(geometry.anchor_offset(j))
        r = tuple(tuple(rel[:, n, k] for k in range(3)) for n in range(4))
        x, z, theta = _plane_demand(_NUMPY, geometry, j, r)
        lr, leg_ok = leg_ik_array_unchecked(geometry.leg, x[0], z[0], x[1], z[1], x[2], z[2], x[3], z[3])
        tr = _transverse_chain(_NUMPY, tg, theta)
        t_ok = ((np.cos(theta[0]) > 0.0) & (tr[0] >= -STROKE_ROUNDING) & (tr[0] <= tg.stroke + STROKE_ROUNDING))
        ok[:, j - 1] = leg_ok & t_ok
        legs.append(QuadrupedLegIK(lr, *theta, *tr, plane=(x, z)))
    return QuadrupedIK(tuple(legs)), ok


def _failure(geometry: QuadrupedGeometry, q: QuadrupedIK, i: int, j: int) -> str:
    """Why leg j fails at sample i (leg-plane point and reason)."""
    lg = q.legs[j - 1]
    x, z = float(lg.plane[0][0][i]), float(lg.plane[1][0][i])
    why = leg_infeasibility(geometry.leg, x, z)
    t_why = _transverse_why(geometry.transverse, float(lg.y_t[i]), float(lg.theta[i]))
    return (f'leg-plane point (x = {x:.6g} m, z = {z:.6g} m), roll {math.degrees(float(lg.theta[i])):.3f} deg: '
            + '; '.join(w for w in (why, t_why) if w))


def ik_array(geometry: QuadrupedGeometry, body, feet, *, t=None) -> QuadrupedIK:
    """Vectorised :func:`ik` over samples (see :func:`ik_array_unchecked` for the array layout).

    Raises
    ------
    ConfigError
        At the first infeasible sample (lowest leg number among those failing there),
        naming its time (or index), the leg and the reason, e.g. "quadruped demand at
        t = 23.500 s, leg 4 (LF): leg-plane point (...): lower stroke 61.2 mm outside 0..60 mm".
    """
    q, ok = ik_array_unchecked(geometry, body, feet)
    if not np.all(ok):
        bad = ~ok
        i = int(np.argmax(bad.any(axis=1)))
        j = int(np.argmax(bad[i])) + 1
        when = f't = {float(np.asarray(t, dtype=float).ravel()[i]):.3f} s' if t is not None else f'sample {i}'
        raise ConfigError(f'quadruped demand at {when}, {leg_name(j)}: {_failure(geometry, q, i, j)}')
    return q


class QuadrupedFK(NamedTuple):
    """Forward kinematics of the twelve strokes: arrays (..., 4) per leg, feet (..., 4, 3) relative to the anchors
    in {W} axes [m]; angles [rad]; (x_plane, z_plane) the leg-plane foot (spec 2.2)."""

    alpha: np.ndarray
    beta: np.ndarray
    theta: np.ndarray
    x_plane: np.ndarray
    z_plane: np.ndarray
    feet: np.ndarray


def _split(strokes) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    s = np.asarray(strokes, dtype=float)
    if s.shape[-1:] != (N_ACTUATORS,):
        raise ConfigError(f'quadruped strokes: last axis must hold the {N_ACTUATORS} actuators {ACTUATOR_NAMES}, '
                          f'got shape {s.shape}')
    s = s.reshape(s.shape[:-1] + (4, 3))
    return s[..., 0], s[..., 1], s[..., 2]


def _plane_to_world(geometry: QuadrupedGeometry, x, z, theta) -> np.ndarray:
    """Leg-plane point (x, z) of each leg at roll theta -> anchor-relative (X, Y, Z) (..., 4, 3) (2.14c, spec 2.5)."""
    sig, sy, _ = geometry._signs
    if geometry.roll_model == 'exact':
        return np.stack([sig * x, sy * (-z * np.sin(theta)), z * np.cos(theta)], axis=-1)
    return np.stack([sig * x, sy * (-z * np.tan(theta)), z + 0.0 * theta], axis=-1)


def fk(geometry: QuadrupedGeometry, strokes) -> QuadrupedFK:
    """Twelve strokes [m] (..., 12) in the order ACTUATOR_NAMES -> each foot relative to its anchor (spec 2.5
    step 6; thesis 4.8a-f, 2.13a-c, 2.14a-c). Never raises on a stroke value (acos arguments clipped)."""
    y_l, y_u, y_t = _split(strokes)
    p = leg_fk(geometry.leg, y_l, y_u)
    theta = np.asarray(geometry.transverse.theta(y_t), dtype=float)
    x, z = np.asarray(p.x_f, dtype=float), np.asarray(p.z_f, dtype=float)
    return QuadrupedFK(np.asarray(p.alpha), np.asarray(p.beta), theta, x, z, _plane_to_world(geometry, x, z, theta))


def foot_jacobian(geometry: QuadrupedGeometry, strokes) -> np.ndarray:
    """d(r_X, r_Y, r_Z)/d(y_l, y_u, y_t) of each foot relative to its anchor: shape (..., 4, 3, 3).

    Rows X, Y, Z; columns lower, upper, transverse. For the plant: the actuator forces of a
    leg carrying the foot force F are J^T F. dtheta/dy_t = L_t/(at_c at_r cos theta) (spec 2.4).
    """
    y_l, y_u, y_t = _split(strokes)
    q = fk(geometry, strokes)
    jl = leg_foot_jacobian(geometry.leg, y_l, y_u)            # (..., 4, 2, 2): rows (x, z), cols (y_l, y_u)
    tg = geometry.transverse
    dth = (y_t + tg.closed_length) / (tg.at_c * tg.at_r * np.cos(q.theta))
    sig, sy, _ = geometry._signs
    th, z = q.theta, q.z_plane
    out = np.zeros(q.feet.shape[:-1] + (3, 3))
    out[..., 0, 0:2] = sig[..., None] * jl[..., 0, :]
    if geometry.roll_model == 'exact':
        out[..., 1, 0:2] = (sy * -np.sin(th))[..., None] * jl[..., 1, :]
        out[..., 2, 0:2] = np.cos(th)[..., None] * jl[..., 1, :]
        out[..., 1, 2] = sy * -z * np.cos(th) * dth
        out[..., 2, 2] = -z * np.sin(th) * dth
    else:
        out[..., 1, 0:2] = (sy * -np.tan(th))[..., None] * jl[..., 1, :]
        out[..., 2, 0:2] = jl[..., 1, :]
        out[..., 1, 2] = sy * -z * dth / np.cos(th) ** 2
    return out


@compiled
def _leg_com_points(g, alpha, beta, out):
    """out[i] (4, 2): in-plane COMs of the upper member, lower member, lower cylinder body, lower piston."""
    pts = np.empty((K.N_POINTS, 2))
    for i in range(alpha.size):
        K.leg_points(g, alpha[i], beta[i], pts)
        for c in range(2):
            out[i, 0, c] = pts[K.P_CU, c]
            out[i, 1, c] = pts[K.P_CL, c]
            out[i, 2, c] = pts[K.P_CC, c]
            out[i, 3, c] = pts[K.P_CP, c]


def centre_of_mass(geometry: QuadrupedGeometry, strokes, body=None) -> np.ndarray:
    """COM estimate (spec 1.2): relative to C (..., 3), or in {W} if ``body`` (C, (..., 3)) is given.

    Body mass at C + (body_com_x, _y, _z) [A]; per leg the Table 2.2 masses at their COM points
    (leg_kernel.leg_points), turned with the leg's roll like its foot.
    """
    q = fk(geometry, strokes)
    shape = q.alpha.shape                                     # (..., 4)
    pts = np.empty((int(np.prod(shape)), 4, 2))
    _leg_com_points(geometry.leg.pack(), q.alpha.ravel().astype(float), q.beta.ravel().astype(float), pts)
    pts = pts.reshape(shape + (4, 2))                         # (..., leg, link, xz)
    th = np.broadcast_to(q.theta[..., None], shape + (4,))
    sig, sy, off = geometry._signs
    xyz = _plane_to_world_links(geometry, pts[..., 0], pts[..., 1], th, sig, sy) + off[:, None, :]
    ms = geometry.masses
    w = np.asarray(ms.leg_masses)
    moment = np.einsum('...lkc,k->...c', xyz, w) + ms.body_mass * np.array([ms.body_com_x, ms.body_com_y,
                                                                            ms.body_com_z])
    com = moment / ms.total
    return com if body is None else com + np.asarray(body, dtype=float)


def _plane_to_world_links(geometry, x, z, theta, sig, sy):
    """As :func:`_plane_to_world` for several points per leg (..., 4, k)."""
    s, y = sig[:, None], sy[:, None]
    if geometry.roll_model == 'exact':
        return np.stack([s * x, y * (-z * np.sin(theta)), z * np.cos(theta)], axis=-1)
    return np.stack([s * x, y * (-z * np.tan(theta)), z + 0.0 * theta], axis=-1)


def body_from_stance(geometry: QuadrupedGeometry, strokes, feet, stance) -> np.ndarray:
    """Body centre C in {W} (..., 3) from the measured strokes and the known positions of the grounded feet:
    the mean over the stance legs of F_j - (a_j - C) - r_j(strokes). ``feet`` (..., 4, 3), ``stance`` (..., 4)
    bool; NaN where no leg is in stance (the robot suspended)."""
    r = fk(geometry, strokes).feet
    _, _, off = geometry._signs
    est = np.asarray(feet, dtype=float) - off - r
    st = np.asarray(stance, dtype=bool)
    n = st.sum(axis=-1)
    with np.errstate(invalid='ignore', divide='ignore'):
        return np.where(n[..., None] > 0, (est * st[..., None]).sum(axis=-2) / n[..., None], np.nan)
