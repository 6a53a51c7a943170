"""Serial leg (2 cylinders): geometry, inverse kinematics with derivatives up to jerk, forward kinematics.

Frame and angles as in spec 0.1 (see :mod:`ehas_kinematics.leg_kernel`). The inverse
kinematics follows spec 2.1 (thesis 4.1a-j) in its robust acos/epsilon form (spec 2.6)::

    hf = |f - h|,  eps = atan2(x - x_h, z_h - z)                              (steps 1-3)
    gamma_f = acos((hf^2 + kf^2 - hk^2)/(2 hf kf))                             (step 4)
    gamma_h = acos((hk^2 + hf^2 - kf^2)/(2 hk hf))                             (step 6, robust form)
    alpha = s gamma_f - eps,  beta = eps + s gamma_h,  s = knee_branch         (steps 5, 6)

``s = +1`` is the thesis' knee towards +x; ``s = -1`` the mirror solution of
triangle h-k-f (spec 2.6). The branch is a fixed geometry parameter, never switched.
Stroke velocity, acceleration and jerk follow by the exact chain rule (spec 2.1
velocities/accelerations, extended to jerk here): the foot equations

    x = x_h + hk sin beta - kf sin alpha,   z = z_h - hk cos beta - kf cos alpha  (thesis 4.8e,f)

differentiated n times are linear in the n-th angle derivatives with the matrix of
the velocity solve (determinant -hk kf sin(alpha + beta)), and the cylinder triangle
L^2 = a^2 + b^2 - 2ab cos psi is differentiated three times.

Feasibility (spec 2.6): a foot point is feasible when it is inside the reach
|hk - kf| < hf < hk + kf, each cylinder keeps its mounting side (sin psi > 0: the
cylinder triangle does not pass its dead point, so the forward kinematics returns
the same pose) and each stroke is in [0, stroke]. Inside the reach the knee side is
the chosen branch by construction (sin(alpha + beta) has the sign of s).

* :func:`ik_array` (plan checks, whole plans) raises :class:`ConfigError` naming the
  first failing time and point.
* :func:`ik` (scalar, the 1 kHz path, plain ``math``) raises :class:`SimulationError`
  naming the point; it never returns NaN. Plans are checked before start
  (:meth:`ehas_kinematics.plans.foot.FootPlan.check`), so this is a programming error.
* :func:`fk` never raises: the LVDT strokes of a running rig may be slightly out of
  range; its acos arguments are clipped (nearest straight triangle).
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Any, Callable, NamedTuple

import numpy as np

from ehas_plant.errors import ConfigError, SimulationError
from ehas_plant.rig.schema import param

from . import leg_kernel as K

__all__ = ['LegGeometry', 'LegIK', 'LegFK', 'STROKE_ROUNDING', 'joint_angles', 'ik', 'ik_array', 'fk',
           'foot_jacobian', 'infeasibility', 'ik_array_unchecked', 'triangle_length_derivatives']

_MM = 1e-3

#: Rounding allowance of the stroke-range check [m]: a point computed from a stroke
#: limit (e.g. the forward kinematics of y = 0) is not refused for a rounding error.
#: 1 pm, far below the LVDT resolution (5 um, spec 1.3).
STROKE_ROUNDING = 1e-12


@dataclass(frozen=True, kw_only=True)
class LegGeometry:
    """Link table of one serial leg (spec 1.1, thesis Table 2.2), SI units.

    Tags in the docs: [T] thesis, [R] rebuilt from the OCR, [A] assumption (spec 0).
    The initial pose is stored in rad.
    """

    hk: float = param(350 * _MM, unit='m', doc='hip pin -> knee pin, upper member M [T]', ref='Table 2.2, spec 1.1',
                      minimum=0, exclusive_minimum=True)
    kf: float = param(470 * _MM, unit='m', doc='knee pin -> foot tip, lower member L [T]', ref='Table 2.2, spec 1.1',
                      minimum=0, exclusive_minimum=True)
    hl_c: float = param(125 * _MM, unit='m', doc='hip pin -> lower-cylinder cap pin [R]', ref='Table 2.2, spec 1.1',
                        minimum=0, exclusive_minimum=True)
    kl_c: float = param(320 * _MM, unit='m', doc='knee pin -> lower-cylinder cap pin [R]', ref='Table 2.2, spec 1.1',
                        minimum=0, exclusive_minimum=True)
    kl_r: float = param(60 * _MM, unit='m', doc='knee pin -> lower-cylinder rod pin on k-f, lower moment arm [R]',
                        ref='Table 2.2, spec 1.1', minimum=0, exclusive_minimum=True)
    hu_c: float = param(330 * _MM, unit='m', doc='hip pin -> upper-cylinder cap pin [R]', ref='Table 2.2, spec 1.1',
                        minimum=0, exclusive_minimum=True)
    hu_r: float = param(60 * _MM, unit='m', doc='hip pin -> upper-cylinder rod pin on h-k, upper moment arm [R]',
                        ref='Table 2.2, spec 1.1', minimum=0, exclusive_minimum=True)
    au_c: float = param(212 * _MM, unit='m', doc='anchor -> upper-cylinder cap pin [R]', ref='Table 2.2, spec 1.1',
                        minimum=0, exclusive_minimum=True)
    x_h: float = param(0.0, unit='m', doc='hip pin x in the leg frame (anchor at the origin) [R]; '
                       'the alternative reading of Table 2.2 is 0.065', ref='spec 1.1, 7 G1')
    z_h: float = param(-280 * _MM, unit='m', doc='hip pin z in the leg frame, ah = 280 mm below the anchor [R]; '
                       'the alternative reading is -0.175', ref='spec 1.1, 7 G1', maximum=0)
    closed_length_lower: float = param(301.2 * _MM, unit='m', doc='lower cylinder pin-to-pin length at y_l = 0 [A]',
                                       ref='spec 1.1, 7 G2', minimum=0, exclusive_minimum=True)
    closed_length_upper: float = param(318.8 * _MM, unit='m', doc='upper cylinder pin-to-pin length at y_u = 0 [A]',
                                       ref='spec 1.1, 7 G2', minimum=0, exclusive_minimum=True)
    stroke: float = param(60 * _MM, unit='m', doc='usable stroke of both cylinders, y in [0, stroke] [T]',
                          ref='spec 0.1, 1.3', minimum=0, exclusive_minimum=True)
    kc_l: float = param(134 * _MM, unit='m', doc='knee -> COM c_l of the lower member, on k-f [R]',
                        ref='Table 2.2, spec 1.1', minimum=0)
    hc_u: float = param(157 * _MM, unit='m', doc='hip -> COM c_u of the upper member, on h-k [R]',
                        ref='Table 2.2, spec 1.1', minimum=0)
    cap_to_body_com: float = param(114 * _MM, unit='m', doc='l_c c_c: lower cap pin -> COM of the lower cylinder '
                                   'body, along l_c->l_r [R]', ref='Table 2.2, spec 1.1, 7 G3', minimum=0)
    rod_to_piston_com: float = param(185 * _MM, unit='m', doc='l_r c_p: lower rod pin -> COM of the lower piston + '
                                     'rod, along l_r->l_c [R]', ref='Table 2.2, spec 1.1, 7 G3', minimum=0)
    knee_branch: int = param(1, unit='1', doc='IK solution of triangle h-k-f: +1 knee towards +x (the thesis), '
                             '-1 the mirror; fixed, never switched at run time', ref='spec 2.6',
                             minimum=-1, maximum=1)
    initial_alpha: float = param(math.radians(26.6), unit='rad', doc='initial lower-member angle alpha_0 '
                                 '(26.6 deg) [T]', ref='Table 2.2, spec 1.1')
    initial_beta: float = param(math.radians(37.0), unit='rad', doc='initial upper-member angle beta_0 '
                                '(37.0 deg) [T]', ref='Table 2.2, spec 1.1')

    def validate(self, path: str = '') -> None:
        """Check the triangles close, the strokes fit the triangles and the rest pose is in range."""
        p = f'{path}.' if path else ''
        if self.knee_branch not in (-1, 1):
            raise ConfigError(f'parameter {p + "knee_branch"!r} = {self.knee_branch!r} must be +1 or -1')
        ah = math.hypot(self.x_h, self.z_h)
        for name, (a, b, c) in {'hl_c': (self.hk, self.kl_c, self.hl_c),
                                'au_c': (ah, self.hu_c, self.au_c)}.items():
            if not abs(a - b) < c < a + b:
                raise ConfigError(f'parameter {p + name!r} = {c!r} m does not close its triangle with sides '
                                  f'{a:.6g} m and {b:.6g} m (spec 1.1 delta/phi)')
        for name, closed, a, b in (('closed_length_lower', self.closed_length_lower, self.kl_c, self.kl_r),
                                   ('closed_length_upper', self.closed_length_upper, self.hu_c, self.hu_r)):
            if not (abs(a - b) < closed and closed + self.stroke < a + b):
                raise ConfigError(f'parameter {p + name!r} = {closed!r} m: the lengths {closed:.6g}..'
                                  f'{closed + self.stroke:.6g} m must lie inside the cylinder triangle '
                                  f'{abs(a - b):.6g}..{a + b:.6g} m')
        if not self.knee_branch * math.sin(self.initial_alpha + self.initial_beta) > 0.0:
            raise ConfigError(f'{p}initial pose (initial_alpha, initial_beta) has its knee on the other side than '
                              f'{p + "knee_branch"!r} = {self.knee_branch} (sin(alpha + beta) must have its sign)')
        y_l, y_u = K.strokes_from_angles(self.pack(), self.initial_alpha, self.initial_beta)
        for name, y in (('lower', y_l), ('upper', y_u)):
            if not 0.0 <= y <= self.stroke:
                raise ConfigError(f'{p}initial pose (initial_alpha, initial_beta): {name} stroke {y / _MM:.3f} mm '
                                  f'outside 0..{self.stroke / _MM:g} mm')

    @property
    def delta(self) -> float:
        """delta = angle(k->h, k->l_c) = acos((hk^2 + kl_c^2 - hl_c^2)/(2 hk kl_c)) [rad] (spec 1.1)."""
        return math.acos((self.hk ** 2 + self.kl_c ** 2 - self.hl_c ** 2) / (2.0 * self.hk * self.kl_c))

    @property
    def anchor_hip(self) -> float:
        """ah = |a - h| [m] with the anchor at the origin (spec 1.1)."""
        return math.hypot(self.x_h, self.z_h)

    @property
    def phi(self) -> float:
        """phi = angle(h->a, h->u_c) = acos((ah^2 + hu_c^2 - au_c^2)/(2 ah hu_c)) [rad] (spec 1.1)."""
        ah = self.anchor_hip
        return math.acos((ah ** 2 + self.hu_c ** 2 - self.au_c ** 2) / (2.0 * ah * self.hu_c))

    @property
    def tilt(self) -> float:
        """Angle of h->a from the upward vertical towards +x [rad]; 0 for h directly below a.

        Generalises spec 2.1 step 9 (psi_u = pi - beta - phi - tilt) to a hip off the
        anchor's vertical (spec 7 G1, alternative reading).
        """
        return math.atan2(-self.x_h, -self.z_h)

    def pack(self) -> np.ndarray:
        """The packed float64 array of :mod:`ehas_kinematics.leg_kernel` (layout ``G_*``)."""
        return np.array(self._packed, dtype=np.float64)

    @functools.cached_property
    def _packed(self) -> tuple[float, ...]:
        g = [0.0] * K.G_SIZE
        g[K.G_HK] = self.hk
        g[K.G_KF] = self.kf
        g[K.G_KLC] = self.kl_c
        g[K.G_KLR] = self.kl_r
        g[K.G_HUC] = self.hu_c
        g[K.G_HUR] = self.hu_r
        g[K.G_XH] = self.x_h
        g[K.G_ZH] = self.z_h
        g[K.G_LL_CLOSED] = self.closed_length_lower
        g[K.G_LU_CLOSED] = self.closed_length_upper
        g[K.G_DELTA] = self.delta
        g[K.G_PHI] = self.phi
        g[K.G_TILT] = self.tilt
        g[K.G_KCL] = self.kc_l
        g[K.G_HCU] = self.hc_u
        g[K.G_LCCC] = self.cap_to_body_com
        g[K.G_LRCP] = self.rod_to_piston_com
        g[K.G_STROKE] = self.stroke
        g[K.G_KNEE_BRANCH] = float(self.knee_branch)
        return tuple(float(v) for v in g)

    def rest_strokes(self) -> tuple[float, float]:
        """Strokes (y_l, y_u) [m] at the initial pose (spec 1.1: ~30 mm, mid-stroke)."""
        return _strokes(_MATH, self._packed, self.initial_alpha, self.initial_beta)[:2]

    def rest_foot(self) -> tuple[float, float]:
        """Foot at rest f0 = (x_f0, z_f0) [m], the forward kinematics of the initial pose (spec 1.1)."""
        return _foot(_MATH, self._packed, self.initial_alpha, self.initial_beta)


class LegIK(NamedTuple):
    """Inverse kinematics of a foot point and its derivatives (floats, or arrays over samples).

    Angles [rad] and their derivatives [rad/s^n]; strokes [m] and their derivatives [m/s^n].
    """

    alpha: Any
    beta: Any
    dalpha: Any
    dbeta: Any
    ddalpha: Any
    ddbeta: Any
    dddalpha: Any
    dddbeta: Any
    y_l: Any
    dy_l: Any
    ddy_l: Any
    dddy_l: Any
    y_u: Any
    dy_u: Any
    ddy_u: Any
    dddy_u: Any

    @property
    def lower(self) -> tuple[Any, Any, Any, Any]:
        """(y_l, y_l', y_l'', y_l''') of the lower (knee) cylinder."""
        return self.y_l, self.dy_l, self.ddy_l, self.dddy_l

    @property
    def upper(self) -> tuple[Any, Any, Any, Any]:
        """(y_u, y_u', y_u'', y_u''') of the upper (hip) cylinder."""
        return self.y_u, self.dy_u, self.ddy_u, self.dddy_u


class LegFK(NamedTuple):
    """Forward kinematics of measured strokes: angles [rad] and foot [m] (spec 2.2)."""

    alpha: Any
    beta: Any
    x_f: Any
    z_f: Any


class _Ops(NamedTuple):
    sin: Callable
    cos: Callable
    sqrt: Callable
    acos: Callable
    atan2: Callable


def _acos_clipped_math(c: float) -> float:
    return math.acos(1.0 if c > 1.0 else (-1.0 if c < -1.0 else c))


def _acos_clipped_numpy(c: np.ndarray) -> np.ndarray:
    return np.arccos(np.clip(c, -1.0, 1.0))


_MATH = _Ops(math.sin, math.cos, math.sqrt, _acos_clipped_math, math.atan2)
_NUMPY = _Ops(np.sin, np.cos, np.sqrt, _acos_clipped_numpy, np.arctan2)


def _foot(m: _Ops, g, alpha, beta):
    """Foot (x_f, z_f) (thesis 4.8e,f)."""
    return (g[K.G_XH] + g[K.G_HK] * m.sin(beta) - g[K.G_KF] * m.sin(alpha),
            g[K.G_ZH] - g[K.G_HK] * m.cos(beta) - g[K.G_KF] * m.cos(alpha))


def _strokes(m: _Ops, g, alpha, beta):
    """(y_l, y_u, psi_l, psi_u, L_l, L_u) (spec 2.1 steps 7-11)."""
    a_l, b_l, a_u, b_u = g[K.G_KLC], g[K.G_KLR], g[K.G_HUC], g[K.G_HUR]
    psi_l = math.pi - (alpha + beta) - g[K.G_DELTA]
    psi_u = math.pi - beta - g[K.G_PHI] - g[K.G_TILT]
    big_l = m.sqrt(a_l * a_l + b_l * b_l - 2.0 * a_l * b_l * m.cos(psi_l))
    big_u = m.sqrt(a_u * a_u + b_u * b_u - 2.0 * a_u * b_u * m.cos(psi_u))
    return big_l - g[K.G_LL_CLOSED], big_u - g[K.G_LU_CLOSED], psi_l, psi_u, big_l, big_u


def _hip_foot(g, x, z):
    """Steps 1-2 of spec 2.1: (dx, dz, hf^2) of h->f (dz > 0 below the hip)."""
    ex = x - g[K.G_XH]
    ez = g[K.G_ZH] - z
    return ex, ez, ex * ex + ez * ez


def _in_reach(g, hf2):
    """|hk - kf| < hf < hk + kf (spec 2.1 step 2, 2.6), on hf^2 (no sqrt of a zero distance)."""
    hk, kf = g[K.G_HK], g[K.G_KF]
    return ((hk - kf) ** 2 < hf2) & (hf2 < (hk + kf) ** 2)


def _angles(m: _Ops, g, ex, ez, hf2):
    """Spec 2.1 steps 3-6 (robust acos/epsilon form, spec 2.6); ``hf2`` must be inside the reach."""
    hk, kf = g[K.G_HK], g[K.G_KF]
    s = g[K.G_KNEE_BRANCH]
    hf = m.sqrt(hf2)
    eps = m.atan2(ex, ez)                                               # step 3
    gamma_f = m.acos((hf2 + kf * kf - hk * hk) / (2.0 * hf * kf))       # step 4
    gamma_h = m.acos((hk * hk + hf2 - kf * kf) / (2.0 * hk * hf))       # step 6, robust form
    return s * gamma_f - eps, eps + s * gamma_h                         # steps 5, 6


def _solve(m: _Ops, g, ex, ez, hf2, dx, dz, ddx, ddz, dddx, dddz) -> LegIK:
    """Spec 2.1 steps 3-11 and the derivative chain; ``hf2`` must be inside the reach."""
    hk, kf = g[K.G_HK], g[K.G_KF]
    alpha, beta = _angles(m, g, ex, ez, hf2)
    sa, ca, sb, cb = m.sin(alpha), m.cos(alpha), m.sin(beta), m.cos(beta)
    hks = hk * m.sin(alpha + beta)                                      # hk S, S = sin(alpha + beta)
    kfs = kf * m.sin(alpha + beta)
    # velocities (spec 2.1 velocities): J q' = p'
    db = (dx * sa + dz * ca) / hks
    da = (dz * cb - dx * sb) / kfs
    # accelerations (spec 2.1 accelerations): r = p'' minus the velocity-product terms
    rx = ddx + hk * sb * db * db - kf * sa * da * da
    rz = ddz - hk * cb * db * db - kf * ca * da * da
    ddb = (rx * sa + rz * ca) / hks
    dda = (rz * cb - rx * sb) / kfs
    # jerk (chain rule extended): (sin q)''' = -cos q q'^3 - 3 sin q q' q'' + cos q q''',
    # (cos q)''' = sin q q'^3 - 3 cos q q' q'' - sin q q'''
    rx = dddx - (hk * (-cb * db ** 3 - 3.0 * sb * db * ddb) - kf * (-ca * da ** 3 - 3.0 * sa * da * dda))
    rz = dddz - (-hk * (sb * db ** 3 - 3.0 * cb * db * ddb) - kf * (sa * da ** 3 - 3.0 * ca * da * dda))
    dddb = (rx * sa + rz * ca) / hks
    ddda = (rz * cb - rx * sb) / kfs
    y_l, y_u, psi_l, psi_u, big_l, big_u = _strokes(m, g, alpha, beta)  # steps 7-11
    lower = _length_derivatives(m, g[K.G_KLC] * g[K.G_KLR], psi_l, big_l,
                                -(da + db), -(dda + ddb), -(ddda + dddb))
    upper = _length_derivatives(m, g[K.G_HUC] * g[K.G_HUR], psi_u, big_u, -db, -ddb, -dddb)
    return LegIK(alpha, beta, da, db, dda, ddb, ddda, dddb, y_l, *lower, y_u, *upper)


def _length_derivatives(m: _Ops, ab, psi, big_l, dpsi, ddpsi, dddpsi):
    """L', L'', L''' of L^2 = a^2 + b^2 - 2ab cos psi (spec 2.1; third derivative extended).

    L L' = ab sin psi psi';  L'^2 + L L'' = ab (cos psi psi'^2 + sin psi psi'');
    3 L' L'' + L L''' = ab (-sin psi psi'^3 + 3 cos psi psi' psi'' + sin psi psi''').
    """
    sp, cp = m.sin(psi), m.cos(psi)
    d1 = ab * sp * dpsi / big_l
    d2 = (ab * (cp * dpsi * dpsi + sp * ddpsi) - d1 * d1) / big_l
    d3 = (ab * (-sp * dpsi ** 3 + 3.0 * cp * dpsi * ddpsi + sp * dddpsi) - 3.0 * d1 * d2) / big_l
    return d1, d2, d3


def _describe(g, hf2: float, r: LegIK | None) -> str:
    """The failing conditions of one point, '; '-joined (empty if feasible); spec 2.6."""
    if not bool(_in_reach(g, hf2)):
        hk, kf = g[K.G_HK], g[K.G_KF]
        return (f'hip-foot distance hf = {math.sqrt(hf2) / _MM:.1f} mm outside the reach '
                f'{abs(hk - kf) / _MM:g}..{(hk + kf) / _MM:g} mm')
    assert r is not None
    out = []
    psi = {'lower': math.pi - (r.alpha + r.beta) - g[K.G_DELTA],
           'upper': math.pi - r.beta - g[K.G_PHI] - g[K.G_TILT]}
    for name in ('lower', 'upper'):
        if not math.sin(psi[name]) > 0.0:
            wrapped = math.degrees(math.remainder(psi[name], 2.0 * math.pi))
            out.append(f'{name} cylinder off its mounting branch (psi = {wrapped:.1f} deg, must be in 0..180 deg)')
    stroke = g[K.G_STROKE]
    for name, y in (('lower', r.y_l), ('upper', r.y_u)):
        if not -STROKE_ROUNDING <= y <= stroke + STROKE_ROUNDING:
            out.append(f'{name} stroke {y / _MM:.1f} mm outside 0..{stroke / _MM:g} mm')
    return '; '.join(out)


def _feasible_mask(g, r: LegIK, reach: np.ndarray) -> np.ndarray:
    """Vectorised feasibility (spec 2.6): reach, mounting branches, stroke range."""
    sin_l = np.sin(np.pi - (r.alpha + r.beta) - g[K.G_DELTA])
    sin_u = np.sin(np.pi - r.beta - g[K.G_PHI] - g[K.G_TILT])
    lo, hi = -STROKE_ROUNDING, g[K.G_STROKE] + STROKE_ROUNDING
    return (reach & (sin_l > 0.0) & (sin_u > 0.0)
            & (r.y_l >= lo) & (r.y_l <= hi) & (r.y_u >= lo) & (r.y_u <= hi))


def joint_angles(geometry: LegGeometry, x: float, z: float) -> tuple[float, float]:
    """Geometric IK (alpha, beta) [rad] of a foot point [m] on the geometry's knee branch (spec 2.1 steps 1-6).

    Checks only the reach (not the cylinders): for plots and workspace studies.

    Raises
    ------
    SimulationError
        Outside the reach |hk - kf| < hf < hk + kf.
    """
    g = geometry._packed
    ex, ez, hf2 = _hip_foot(g, x, z)
    if not _in_reach(g, hf2):
        raise SimulationError(f'foot point (x = {x:.6g} m, z = {z:.6g} m): {_describe(g, hf2, None)}')
    return _angles(_MATH, g, ex, ez, hf2)


def ik(geometry: LegGeometry, x: float, z: float, dx: float = 0.0, dz: float = 0.0, ddx: float = 0.0,
       ddz: float = 0.0, dddx: float = 0.0, dddz: float = 0.0) -> LegIK:
    """Scalar inverse kinematics of a foot demand with derivatives (spec 2.1), plain ``math``.

    Parameters
    ----------
    geometry : LegGeometry
    x, z : float
        Foot demand in the leg frame [m].
    dx, dz, ddx, ddz, dddx, dddz : float
        Its first, second and third time derivatives [m/s, m/s^2, m/s^3].

    Returns
    -------
    LegIK
        Angles, strokes and their derivatives up to the third.

    Raises
    ------
    SimulationError
        If the point is infeasible (reach, mounting branch or stroke range, spec 2.6);
        the message names the point. Never returns NaN.
    """
    g = geometry._packed
    ex, ez, hf2 = _hip_foot(g, x, z)
    r = _solve(_MATH, g, ex, ez, hf2, dx, dz, ddx, ddz, dddx, dddz) if _in_reach(g, hf2) else None
    why = _describe(g, hf2, r)
    if why:
        raise SimulationError(f'foot demand (x = {x:.6g} m, z = {z:.6g} m): {why}')
    return r


def ik_array(geometry: LegGeometry, x, z, dx=0.0, dz=0.0, ddx=0.0, ddz=0.0, dddx=0.0, dddz=0.0,
             *, t=None) -> LegIK:
    """Vectorised :func:`ik` over samples (numpy arrays, broadcast together).

    Parameters
    ----------
    t : array_like, optional
        Sample times [s], only to name the failing sample in the error.

    Returns
    -------
    LegIK
        Each field an array of the broadcast shape.

    Raises
    ------
    ConfigError
        At the first infeasible sample (spec 2.6), naming its time (or index) and point,
        e.g. "foot demand at t = 0.412 s (x = 0.012 m, z = -0.95 m): lower stroke 61.2 mm
        outside 0..60 mm".
    """
    g = geometry._packed
    arrays = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (x, z, dx, dz, ddx, ddz, dddx, dddz)))
    x, z = arrays[0], arrays[1]
    ex, ez, hf2 = _hip_foot(g, x, z)
    reach = _in_reach(g, hf2)
    safe_hf2 = np.where(reach, hf2, g[K.G_HK] ** 2 + g[K.G_KF] ** 2)  # any in-reach value where refused below
    with np.errstate(all='ignore'):
        r = _solve(_NUMPY, g, ex, ez, safe_hf2, *arrays[2:])
    ok = _feasible_mask(g, r, reach)
    if not np.all(ok):
        j = int(np.argmin(ok.ravel()))                       # first failing sample (C order)
        at = np.unravel_index(j, ok.shape)
        point = LegIK(*(float(np.asarray(v)[at]) for v in r)) if bool(reach[at]) else None
        why = _describe(g, float(hf2[at]), point)
        if t is not None:
            when = f'at t = {float(np.broadcast_to(np.asarray(t, dtype=float), ok.shape)[at]):.3f} s '
        else:
            when = f'at sample {j} ' if ok.ndim else ''
        raise ConfigError(f'foot demand {when}(x = {float(x[at]):.6g} m, z = {float(z[at]):.6g} m): {why}')
    return r


def ik_array_unchecked(geometry: LegGeometry, x, z, dx=0.0, dz=0.0, ddx=0.0, ddz=0.0, dddx=0.0,
                       dddz=0.0) -> tuple[LegIK, np.ndarray]:
    """:func:`ik_array` without the refusal: the IK and its feasibility mask (spec 2.6).

    For callers that rank the failures of several legs before naming the first (the
    quadruped's plan check); :func:`infeasibility` gives the reason at a failing point.
    Where the mask is False the values are finite but meaningless.
    """
    g = geometry._packed
    arrays = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (x, z, dx, dz, ddx, ddz, dddx, dddz)))
    ex, ez, hf2 = _hip_foot(g, arrays[0], arrays[1])
    reach = _in_reach(g, hf2)
    safe_hf2 = np.where(reach, hf2, g[K.G_HK] ** 2 + g[K.G_KF] ** 2)
    with np.errstate(all='ignore'):
        r = _solve(_NUMPY, g, ex, ez, safe_hf2, *arrays[2:])
    return r, _feasible_mask(g, r, reach)


def triangle_length_derivatives(ab, psi, length, dpsi, ddpsi, dddpsi):
    """L', L'', L''' of a triangle side L^2 = a^2 + b^2 - 2 a b cos psi, from psi and its derivatives.

    ``ab`` = a b [m^2], ``length`` = L [m]; floats (plain ``math``) or arrays. The chain of
    spec 2.1 (velocities, accelerations) extended to the jerk, as the leg's cylinders use it.
    """
    m = _MATH if isinstance(psi, (float, int)) else _NUMPY      # only psi goes through sin/cos
    return _length_derivatives(m, ab, psi, length, dpsi, ddpsi, dddpsi)


def fk(geometry: LegGeometry, y_l, y_u) -> LegFK:
    """Forward kinematics strokes [m] -> angles [rad] and foot [m] (spec 2.2, thesis 4.8a-f).

    Floats or arrays. Never raises; acos arguments are clipped (module doc).
    """
    g = geometry._packed
    m = _MATH if np.ndim(y_l) == 0 and np.ndim(y_u) == 0 else _NUMPY
    if m is _MATH:
        y_l, y_u = float(y_l), float(y_u)
    else:
        y_l, y_u = np.asarray(y_l, dtype=float), np.asarray(y_u, dtype=float)
    a_l, b_l, a_u, b_u = g[K.G_KLC], g[K.G_KLR], g[K.G_HUC], g[K.G_HUR]
    big_l = y_l + g[K.G_LL_CLOSED]
    big_u = y_u + g[K.G_LU_CLOSED]
    psi_u = m.acos((a_u * a_u + b_u * b_u - big_u * big_u) / (2.0 * a_u * b_u))
    beta = math.pi - g[K.G_PHI] - g[K.G_TILT] - psi_u
    psi_l = m.acos((a_l * a_l + b_l * b_l - big_l * big_l) / (2.0 * a_l * b_l))
    alpha = math.pi - beta - g[K.G_DELTA] - psi_l
    return LegFK(alpha, beta, *_foot(m, g, alpha, beta))


def foot_jacobian(geometry: LegGeometry, y_l, y_u) -> np.ndarray:
    """d(x_f, z_f)/d(y_l, y_u) at the measured strokes: shape (2, 2) (or (..., 2, 2) over arrays).

    Rows (x_f, z_f), columns (y_l, y_u): J_foot(q) J_stroke(q)^-1 with the foot Jacobian
    of thesis 4.8e,f and the exact stroke Jacobian (spec 2.1). Infinite at a cylinder's
    dead point (sin psi = 0).
    """
    q = fk(geometry, y_l, y_u)
    g = geometry._packed
    alpha, beta = np.asarray(q.alpha, dtype=float), np.asarray(q.beta, dtype=float)
    hk, kf = g[K.G_HK], g[K.G_KF]
    _, _, psi_l, psi_u, big_l, big_u = _strokes(_NUMPY, g, alpha, beta)
    dl = -g[K.G_KLC] * g[K.G_KLR] * np.sin(psi_l) / big_l      # dy_l/dalpha = dy_l/dbeta
    du = -g[K.G_HUC] * g[K.G_HUR] * np.sin(psi_u) / big_u      # dy_u/dbeta
    # q = (alpha, beta): dalpha = dy_l/dl - dy_u/du, dbeta = dy_u/du
    dq_dy = np.stack([np.stack([1.0 / dl, -1.0 / du], axis=-1),
                      np.stack([np.zeros_like(dl), 1.0 / du], axis=-1)], axis=-2)
    dp_dq = np.stack([np.stack([-kf * np.cos(alpha), hk * np.cos(beta)], axis=-1),
                      np.stack([kf * np.sin(alpha), hk * np.sin(beta)], axis=-1)], axis=-2)
    return dp_dq @ dq_dy


def infeasibility(geometry: LegGeometry, x: float, z: float) -> str:
    """Why the foot point (x, z) [m] is infeasible (spec 2.6), or '' if it is feasible."""
    g = geometry._packed
    ex, ez, hf2 = _hip_foot(g, x, z)
    r = _solve(_MATH, g, ex, ez, hf2, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0) if _in_reach(g, hf2) else None
    return _describe(g, hf2, r)
