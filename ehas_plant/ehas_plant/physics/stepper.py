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
   accelerations (``MECH_LEG``: :func:`.leg_links.leg_accelerations`).

Integration: classical RK4 with the fixed step ``h`` (``timing.plant_substep``), the
chamber pressure floor applied after each step (as the bench's kernel). The leg's
right-hand side has no discontinuity inside a tick: the valve's kink at u = 0 is
crossed only between ticks (u is held), friction is tanh-regularised (spec 3.2), the
laminar core and the relief are continuous; only end-stop contact is a kink (not
reached in normal operation).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..hydraulics import JIT_OPTIONS
from .actuator import A_PMIN, chamber_rates, cylinder_force, servo_opening, servo_port_flows
from .leg_links import leg_accelerations
from .supply import S_FLOW, fixed_supply_pressure

__all__ = ['MECH_LEG', 'servo_derivatives', 'advance_servo']

#: mechanism kinds of the coupled stepper
MECH_LEG = 1


@njit(**JIT_OPTIONS)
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
    if kind == MECH_LEG:
        leg_accelerations(mp, y, v, force, acc, pts)
    else:
        raise ValueError('unknown mechanism kind')
    for i in range(n):
        dx[i] = v[i]
        dx[n + i] = acc[i]
    return pp


@njit(**JIT_OPTIONS)
def advance_servo(x: np.ndarray, coil: np.ndarray, ap: np.ndarray, sp: np.ndarray, mp: np.ndarray, kind: int,
                  h: float, nsteps: int, aux: np.ndarray, draws: np.ndarray) -> bool:
    """Integrate ``nsteps`` RK4 steps of size ``h`` with the coil voltages held; in place.

    ``aux`` = [P_p, pump delivery] at the final state (P_p also the solver's warm start),
    ``draws`` each valve's draw from the supply there. Returns False if anything became
    non-finite.
    """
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
    finite = math.isfinite(pp)
    for i in range(m):
        finite = finite and math.isfinite(x[i])
    return finite
