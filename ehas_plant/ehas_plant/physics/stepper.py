"""The coupled stepper: every actuator, the mechanism and the shared supply in one compiled RK4 loop.

State ``x`` (flat, n actuators): ``[y_0..y_n-1, v_0..v_n-1, P_c,0..P_c,n-1, P_r,0..P_r,n-1]`` -
the strokes and their rates (the mechanism's generalized coordinates: the leg's two
strokes; a mechanism with coordinates of its own, such as the quadruped's body pose,
appends them after these) and the chamber pressures (compressible, spec manipulators 3.2
compressible variant). The supply pressure is algebraic, solved at every evaluation
(:func:`.supply.fixed_supply_pressure`); the zero-lap servo valves have no spool state
(spec 3.1 item 7).

One evaluation (:func:`servo_derivatives`):

1. openings u_i = s_w,i V_i (held over the tick);
2. P_p from the supply balance over all valves (the pump's flow limit couples them);
3. per actuator the port flows, the chamber rates and the force along the stroke
   (:mod:`.actuator`);
4. the mechanism turns the strokes, their rates and the forces into the stroke
   accelerations (``MECH_LEG``: :func:`.leg_links.leg_accelerations`; ``MECH_QUADRUPED``:
   :func:`.quadruped_body.quadruped_rates`, which also writes the body's rows x[4n:4n+12]).

Integration: classical RK4, the chamber pressure floor applied after each step (as the
bench's kernel). The step is ``timing.plant_substep`` or, when the held openings make
the chambers stiffer, the tick divided into more equal steps (:func:`stiffness_bound`):
the leg's chambers are small (V ~ 2e-5 m^3) and a wide-open valve's laminar orifice core
makes a chamber's pressure relax at up to beta/V (c_v |u| + 2 c_l)/sqrt(dp_t) ~ 3e5 1/s
at 10 V, which an explicit step of 100 us would not survive; the tick is split so that
|lambda| h <= ``timing.stiffness_step_limit`` for that bound (RK4 is stable for
|lambda h| < 2.78 on the real axis). The bound depends only on the held voltages and the
parameters, so a run splits its ticks the same way in the node and offline. The leg's
right-hand side has no discontinuity inside a tick: the valve's kink at u = 0 is
crossed only between ticks (u is held), friction is tanh-regularised (spec 3.2), the
laminar core and the relief are continuous; only end-stop contact is a kink (not
reached in normal operation).
"""
from __future__ import annotations

import math

import numpy as np
from .jit import compiled

from .actuator import (A_AR, A_BETA, A_CLA, A_CLB, A_CLC, A_CVA, A_CVB, A_DPT, A_PMIN, A_STROKE, A_V0C, A_V0R,
                       chamber_rates, cylinder_force, servo_opening, servo_port_flows)
from .mechanisms.leg_links import leg_accelerations
from .mechanisms.quadruped_body import quadruped_rates
from .supply import S_FLOW, fixed_supply_pressure

__all__ = ['MECH_LEG', 'MECH_QUADRUPED', 'servo_derivatives', 'mechanism_rates', 'advance_servo', 'stiffness_bound']

#: mechanism kinds of the coupled stepper
MECH_LEG = 1
MECH_QUADRUPED = 2


@compiled
def servo_derivatives(x: np.ndarray, coil: np.ndarray, ap: np.ndarray, sp: np.ndarray, mp: np.ndarray,
                      kind: int, guess: float, dx: np.ndarray, u: np.ndarray, force: np.ndarray,
                      acc: np.ndarray, draws: np.ndarray, pts: np.ndarray) -> float:
    """Write dx/dt into ``dx`` and each valve's draw into ``draws``; return the supply pressure P_p."""
    n = ap.shape[0]
    y = x[0:n]
    v = x[n:2 * n]
    pc = x[2 * n:3 * n]
    pr = x[3 * n:4 * n]
    for i in range(n):
        u[i] = servo_opening(coil[i], ap[i])
    pp = fixed_supply_pressure(u, pc, pr, ap, sp, guess)
    for i in range(n):
        a = ap[i]
        qa, qb, qp = servo_port_flows(u[i], pp, pc[i], pr[i], a)
        draws[i] = qp
        force[i] = cylinder_force(y[i], v[i], pc[i], pr[i], a)
        dpc, dpr = chamber_rates(y[i], v[i], pc[i], pr[i], qa, qb, a)
        dx[2 * n + i] = dpc
        dx[3 * n + i] = dpr
    for i in range(n):
        dx[i] = v[i]
    mechanism_rates(kind, mp, x, n, force, dx, acc, pts)
    return pp


@compiled
def mechanism_rates(kind: int, mp: np.ndarray, x: np.ndarray, n: int, force: np.ndarray, dx: np.ndarray,
                    acc: np.ndarray, pts: np.ndarray) -> None:
    """The mechanism's rows of dx/dt: the stroke accelerations dx[n:2n] under the actuator forces ``force``.

    The interface every mechanism kind fills: it reads the strokes x[0:n] and their rates
    x[n:2n] (and, for a mechanism with coordinates of its own, such as a quadruped's body
    pose and rates, x[4n:]) and writes dx[n:2n] (and dx[4n:]); ``mp`` is its packed row,
    ``acc`` (n) and ``pts`` scratch. ``MECH_LEG`` has no coordinates of its own.
    """
    if kind == MECH_LEG:
        leg_accelerations(mp, x[0:n], x[n:2 * n], force, acc, pts)
        for i in range(n):
            dx[n + i] = acc[i]
    elif kind == MECH_QUADRUPED:
        quadruped_rates(mp, x, n, force, dx)
    else:
        raise ValueError('unknown mechanism kind')


@compiled
def stiffness_bound(coil: np.ndarray, ap: np.ndarray) -> float:
    """Upper bound [1/s] of a chamber pressure's own relaxation rate under the held coil voltages.

    A chamber's pressure rate depends on its own pressure through the two metering edges
    it sees and the piston leak; the orifice root's slope is largest in its laminar core,
    1/sqrt(dp_t), so |d P'/d P| <= beta/V_min ((g_1 + g_2)/sqrt(dp_t) + c_lc), with V_min
    the chamber's smallest volume within the stroke (spec 3.2 compressible variant).
    """
    lam = 0.0
    for i in range(ap.shape[0]):
        a = ap[i]
        u = abs(servo_opening(coil[i], a))
        s = 1.0 / math.sqrt(a[A_DPT])
        cap = a[A_BETA] / a[A_V0C] * ((a[A_CVA] * u + 2.0 * a[A_CLA]) * s + a[A_CLC])
        rod = a[A_BETA] / (a[A_V0R] - a[A_AR] * a[A_STROKE]) * ((a[A_CVB] * u + 2.0 * a[A_CLB]) * s + a[A_CLC])
        lam = max(lam, cap, rod)
    return lam


@compiled
def advance_servo(x: np.ndarray, coil: np.ndarray, ap: np.ndarray, sp: np.ndarray, mp: np.ndarray, kind: int,
                  h: float, nsteps: int, step_limit: float, aux: np.ndarray, draws: np.ndarray) -> bool:
    """Integrate ``nsteps * h`` with the coil voltages held, in at least ``nsteps`` equal RK4 steps; in place.

    More steps when :func:`stiffness_bound` times the step exceeds ``step_limit``.
    ``aux`` = [P_p, pump delivery, steps taken] at the final state (P_p also the solver's
    warm start), ``draws`` each valve's draw from the supply there. Returns False if
    anything became non-finite (the coil voltages: before any step).
    """
    for i in range(coil.shape[0]):
        if not math.isfinite(coil[i]):
            return False          # nothing integrated: the caller reports the coil voltages
    span = h * nsteps
    need = int(math.ceil(stiffness_bound(coil, ap) * span / step_limit))
    if need > nsteps:
        nsteps = need
        h = span / nsteps
    n = ap.shape[0]
    m = x.shape[0]
    k = np.empty((4, m))
    xt = np.empty(m)
    u = np.empty(n)
    force = np.empty(n)
    acc = np.empty(n)
    pts = np.empty((11, 2))
    guess = aux[0]
    for _ in range(nsteps):
        guess = servo_derivatives(x, coil, ap, sp, mp, kind, guess, k[0], u, force, acc, draws, pts)
        for i in range(m):
            xt[i] = x[i] + 0.5 * h * k[0, i]
        guess = servo_derivatives(xt, coil, ap, sp, mp, kind, guess, k[1], u, force, acc, draws, pts)
        for i in range(m):
            xt[i] = x[i] + 0.5 * h * k[1, i]
        guess = servo_derivatives(xt, coil, ap, sp, mp, kind, guess, k[2], u, force, acc, draws, pts)
        for i in range(m):
            xt[i] = x[i] + h * k[2, i]
        guess = servo_derivatives(xt, coil, ap, sp, mp, kind, guess, k[3], u, force, acc, draws, pts)
        for i in range(m):
            x[i] += h / 6.0 * (k[0, i] + 2.0 * k[1, i] + 2.0 * k[2, i] + k[3, i])
        for i in range(n):
            floor = ap[i, A_PMIN]
            if x[2 * n + i] < floor:
                x[2 * n + i] = floor
            if x[3 * n + i] < floor:
                x[3 * n + i] = floor
    pp = servo_derivatives(x, coil, ap, sp, mp, kind, guess, k[0], u, force, acc, draws, pts)
    aux[0] = pp
    aux[1] = sp[S_FLOW]
    aux[2] = nsteps
    finite = math.isfinite(pp)
    for i in range(m):
        finite = finite and math.isfinite(x[i])
    return finite
