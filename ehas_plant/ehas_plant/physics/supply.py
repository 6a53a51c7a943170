"""The supply shared by all actuators of a plant: one pump and its relief valve.

Kinds:

* ``pump_mode`` vd / fd of the single-cylinder bench: the pressure-compensated
  variable-displacement pump (2.5a) or full displacement at the relief setting, solved
  inside the bench's fused kernel (:func:`ehas_plant.physics.cylinder_plant.solve_pump_pressure`).
* ``fixed_displacement`` (the leg and the quadruped; spec manipulators 1.3, 3.1 item 2,
  3.2 "Apply the supply limit"): a gear pump delivering Q_p into one line feeding
  every valve, the relief valve opening at P_rv with the flow gain G_rv [A] above it.
  The supply pressure is algebraic (spec 1.7 option A):

      Q_p = sum_i q_P,i(P_p) + G_rv max(P_p - P_rv, 0)

  so P_p sits just above P_rv while the valves draw less than the pump delivers
  (the relief returns the rest; spec 1.3 "the pump pressure stays at the relief
  setting") and falls below P_rv, for all valves at once, when their total draw
  would exceed Q_p: that is how the pump's flow limit couples the actuators.

Supply row (``pack_fixed_supply``, indices ``S_*``).
"""
from __future__ import annotations

import numpy as np
from .jit import compiled, inlined

from .actuator import servo_draw_and_slope
from .roots import safeguarded_step

__all__ = ['S_FLOW', 'S_RELIEF', 'S_GRADIENT', 'N_SP', 'pack_fixed_supply', 'fixed_supply_pressure']

S_FLOW, S_RELIEF, S_GRADIENT = 0, 1, 2
N_SP = 3


def pack_fixed_supply(supply) -> np.ndarray:
    """Row of a :class:`ehas_plant.rig.description.SupplyParams` (fixed displacement)."""
    return np.array([supply.flow, supply.relief_pressure, supply.relief_gradient], dtype=np.float64)


@inlined
def _balance(pp: float, u: np.ndarray, pc: np.ndarray, pr: np.ndarray, ap: np.ndarray,
             sp: np.ndarray) -> tuple[float, float, float]:
    """g(P_p) = sum draws + G_rv max(P_p - P_rv, 0) - Q_p, its slope, and the total draw."""
    draw = 0.0
    slope = 0.0
    for i in range(u.shape[0]):
        q, dq = servo_draw_and_slope(u[i], pp, pc[i], pr[i], ap[i])
        draw += q
        slope += dq
    g = draw - sp[S_FLOW]
    if pp > sp[S_RELIEF]:
        g += sp[S_GRADIENT] * (pp - sp[S_RELIEF])
        slope += sp[S_GRADIENT]
    return g, slope, draw


@compiled
def fixed_supply_pressure(u: np.ndarray, pc: np.ndarray, pr: np.ndarray, ap: np.ndarray, sp: np.ndarray,
                          guess: float) -> float:
    """Supply pressure P_p >= 0 of the fixed-displacement pump with its relief (the balance in the module doc).

    g(P_p) is increasing (every valve draws more at a higher supply pressure, the relief
    passes more), so a safeguarded Newton (:func:`~ehas_plant.physics.roots.safeguarded_step`)
    warm-started from the last solution converges in two to four evaluations. If the valves draw at least Q_p at P_p = 0 the pump is
    starved (P_p = 0).
    """
    lo = 0.0
    top = 0.0
    for i in range(pc.shape[0]):
        top = max(top, pc[i], pr[i])
    # above max(P_c, P_r) every draw is >= 0: the relief alone exceeds Q_p past P_rv + Q_p / G_rv
    hi = max(top, sp[S_RELIEF]) + 2.0 * sp[S_FLOW] / sp[S_GRADIENT]
    g0 = _balance(0.0, u, pc, pr, ap, sp)[0]
    if g0 >= 0.0:
        return 0.0
    x = guess if lo < guess < hi else sp[S_RELIEF]
    tol = 1e-12 * hi
    dx_old = hi - lo
    for _ in range(300):
        g, dg, _d = _balance(x, u, pc, pr, ap, sp)
        x, lo, hi, dx_old, done = safeguarded_step(x, g, dg, lo, hi, dx_old, tol)
        if done:
            return x
    return 0.5 * (lo + hi)
