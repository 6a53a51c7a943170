"""The quadruped's task space per tick: one compiled call from twelve strokes to the feet and the COM (no rclpy).

The 1 kHz path of :func:`ehas_kinematics.quadruped.fk` and :func:`~ehas_kinematics.quadruped.centre_of_mass`
(their numpy forms cost 0.2-0.4 ms a call, docs/quadruped.md): the same equations, scalar, in one numba
function. Per leg j (spec 2.2, 2.4, 2.5; thesis 4.8a-f, 2.13a-c, 2.14a-c)::

    (alpha, beta) = FK of (y_l, y_u)                                          (4.8a-d)
    (x, z)        = foot(alpha, beta)                                          (4.8e,f)
    theta         = acos((at_c^2 + at_r^2 - L_t^2)/(2 at_c at_r)) - pi/2       (2.13c), L_t = y_t + L_t,closed
    r_j           = (sigma x, s_y (-z sin theta), z cos theta)                 (spec 2.5 exact; 2.14c small angle:
                                                                                (sigma x, s_y (-z tan theta), z))

and the COM relative to C (spec 1.2): the body mass at (body_com_x, _y, _z), per leg the four Table 2.2
masses at their points (leg_kernel.leg_points) turned like the foot, divided by the total mass.

:func:`task_point` agrees with the numpy functions to rounding (tests/test_quadruped_loop.py); the
simulator and the ``forward_kinematics`` node both call it, so they agree bit for bit.
"""
from __future__ import annotations

import math

import numpy as np
from ehas_plant.physics.jit import compiled

from . import leg_kernel as K
from .quadruped import QuadrupedGeometry

__all__ = ['pack_task', 'task_point']


# packed row after the leg geometry g[:G_SIZE]
T_ATC, T_ATR, T_CLT, T_EXACT, T_MBODY, T_COM, T_MLEG, T_SIG, T_SY, T_OFF, T_TOTAL = (
    K.G_SIZE + i for i in (0, 1, 2, 3, 4, 5, 8, 12, 16, 20, 32))
N_TASK = K.G_SIZE + 33


def pack_task(geo: QuadrupedGeometry) -> np.ndarray:
    """The float64 row :func:`task_point` reads: leg geometry, transverse, roll model, masses, signs, anchors."""
    p = np.zeros(N_TASK)
    p[:K.G_SIZE] = geo.leg.pack()
    tg, ms = geo.transverse, geo.masses
    p[T_ATC], p[T_ATR], p[T_CLT] = tg.at_c, tg.at_r, tg.closed_length
    p[T_EXACT] = 1.0 if geo.roll_model == 'exact' else 0.0
    p[T_MBODY] = ms.body_mass
    p[T_COM:T_COM + 3] = (ms.body_com_x, ms.body_com_y, ms.body_com_z)
    p[T_MLEG:T_MLEG + 4] = ms.leg_masses
    sig, sy, off = geo._signs
    p[T_SIG:T_SIG + 4] = sig
    p[T_SY:T_SY + 4] = sy
    p[T_OFF:T_OFF + 12] = off.ravel()
    p[T_TOTAL] = ms.total
    return p


@compiled
def task_point(p, strokes, feet_rel, com_rel):
    """Twelve strokes [m] (ACTUATOR_NAMES order) -> ``feet_rel`` (4, 3): each foot relative to its anchor in
    {W} axes [m]; ``com_rel`` (3,): the COM relative to C [m] (module doc)."""
    g = p[:K.G_SIZE]
    pts = np.empty((K.N_POINTS, 2))
    a, b, closed = p[T_ATC], p[T_ATR], p[T_CLT]
    exact = p[T_EXACT] > 0.5
    mx = p[T_MBODY] * p[T_COM]
    my = p[T_MBODY] * p[T_COM + 1]
    mz = p[T_MBODY] * p[T_COM + 2]
    for j in range(4):
        y_l, y_u, y_t = strokes[3 * j], strokes[3 * j + 1], strokes[3 * j + 2]
        alpha, beta = K.angles_from_strokes(g, y_l, y_u)
        x, z = K.foot(g, alpha, beta)
        big = y_t + closed
        c = (a * a + b * b - big * big) / (2.0 * a * b)
        c = 1.0 if c > 1.0 else (-1.0 if c < -1.0 else c)
        th = math.acos(c) - 0.5 * math.pi
        sig, sy = p[T_SIG + j], p[T_SY + j]
        ox, oy, oz = p[T_OFF + 3 * j], p[T_OFF + 3 * j + 1], p[T_OFF + 3 * j + 2]
        if exact:
            ky, kz = -math.sin(th), math.cos(th)
        else:
            ky, kz = -math.tan(th), 1.0
        feet_rel[j, 0] = sig * x
        feet_rel[j, 1] = sy * (z * ky)
        feet_rel[j, 2] = z * kz
        K.leg_points(g, alpha, beta, pts)
        for i in range(4):
            q = (K.P_CU, K.P_CL, K.P_CC, K.P_CP)[i]
            m = p[T_MLEG + i]
            mx += m * (ox + sig * pts[q, 0])
            my += m * (oy + sy * (pts[q, 1] * ky))
            mz += m * (oz + pts[q, 1] * kz)
    total = p[T_TOTAL]
    com_rel[0] = mx / total
    com_rel[1] = my / total
    com_rel[2] = mz / total
