"""The safeguarded Newton step of the supply solvers (rtsafe kind): one iterate towards the root of an increasing g.

Used by the bench's FD pump (:func:`ehas_plant.physics.cylinder_plant._newton_pressure`) and the shared supply of
the leg and the quadruped (:func:`ehas_plant.physics.supply.fixed_supply_pressure`), both in P_p.
"""
from __future__ import annotations

from .jit import compiled


__all__ = ['safeguarded_step']


@compiled
def safeguarded_step(x: float, g: float, dg: float, lo: float, hi: float, dx_old: float,
                     tol: float) -> tuple[float, float, float, float, bool]:
    """From x with g = g(x) and dg = g'(x): (next x, lo, hi, its correction, done).

    The bracket [lo, hi] shrinks to x's side; Newton's step is taken when it at least halves the previous
    correction and lands strictly inside the bracket, else bisection (so the square-root shape of a draw
    near P = P_c cannot trap it in a cycle). Done at g = 0, when the correction or the bracket is below
    ``tol``, or when Newton's step is: that is convergence before the bracket test, since a step below one
    ulp of x (~2e-9 Pa at 9 MPa) does not move x strictly inside the bracket and would go to bisection.
    """
    if g > 0.0:
        hi = x
    elif g < 0.0:
        lo = x
    else:
        return x, lo, hi, dx_old, True
    ok = dg > 0.0 and abs(2.0 * g) < abs(dx_old * dg)
    if ok:
        step = g / dg
        if abs(step) <= tol:
            return x - step, lo, hi, step, True
        xn = x - step
        ok = lo < xn < hi
    if not ok:
        xn = 0.5 * (lo + hi)
    dx = xn - x
    return xn, lo, hi, dx, abs(dx) <= tol or hi - lo <= tol
