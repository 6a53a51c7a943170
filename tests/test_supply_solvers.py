"""The supply pressure solvers' safeguarded Newton (rtsafe kind): from a warm start, a few evaluations to the root.

Their last Newton step is below one ulp of P_p (~9 MPa: ~2e-9 Pa), so it cannot lie strictly inside the bracket;
a solver that sends such a step to bisection still ends at the root, but only after some thirty halvings of a
bracket whose far end never moved, on every evaluation of the stepper. These tests count the evaluations of the
balance (the pure-Python bodies of the same functions, with the counted callee patched in).
"""
from __future__ import annotations

import numpy as np
import pytest

from ehas_plant.physics import cylinder_plant as cp
from ehas_plant.physics import supply
from ehas_plant.physics.actuator import servo_opening
from ehas_plant.physics.plant import make_plant, rest_holding_voltages
from ehas_plant.rig.description import load_rig

#: g(0) (the starvation check) and the Newton steps from a warm start (the stepper's guess is the last stage's
#: P_p, within 1e-3 of the root): quadratic convergence from 1e-3 needs three; before the fix 15-41
MAX_EVALUATIONS = 6


def _counted(monkeypatch, module, name: str) -> list[int]:
    calls = [0]
    inner = getattr(module, name)

    def counting(*args):
        calls[0] += 1
        return inner(*args)

    monkeypatch.setattr(module, name, counting)
    return calls


@pytest.mark.parametrize('offset', [1e-3, -1e-3, 1e-7, -1e-7])
@pytest.mark.parametrize('rig_name', ['serial_leg', 'quadruped'])
def test_fixed_displacement_supply_converges_in_a_few_evaluations(monkeypatch, rig_name, offset):
    """The leg's and the quadruped's shared supply, at a state of a running plant, from a guess off by `offset`."""
    rig = load_rig(rig_name)
    plant = make_plant(rig)
    coil = rest_holding_voltages(rig) + np.linspace(-0.5, 0.5, len(rig.actuators))
    for _ in range(20):
        plant.advance(coil, 1e-3)
    n = plant.ap.shape[0]
    u = np.array([servo_opening(coil[i], plant.ap[i]) for i in range(n)])
    pc, pr = plant.x[2 * n:3 * n].copy(), plant.x[3 * n:4 * n].copy()
    root = supply.fixed_supply_pressure(u, pc, pr, plant.ap, plant.sp, plant.aux[0])
    assert root > 0.0
    calls = _counted(monkeypatch, supply, '_balance')
    got = supply.fixed_supply_pressure.py_func(u, pc, pr, plant.ap, plant.sp, root * (1.0 + offset))
    assert got == pytest.approx(root, rel=1e-12)
    assert calls[0] <= MAX_EVALUATIONS, f'{calls[0]} evaluations of the balance from a guess off by {offset:g}'


@pytest.mark.parametrize('offset', [1e-3, -1e-3, 1e-7, -1e-7])
@pytest.mark.parametrize('opening', [0.0, 2e-3, -2e-3])
def test_bench_fixed_displacement_pump_converges_in_a_few_evaluations(monkeypatch, opening, offset):
    """The single cylinder's FD pump (relief at P_rv): the same Newton in P_p, the same bound."""
    rig = load_rig('single_cylinder')
    act = rig.actuators[0]
    params = cp.pack_params(act.plant, act.effects, 'fd')
    pc, pr = 4e6, 2.5e6
    root = cp.solve_pump_pressure(opening, pc, pr, params, 1e7, 0.0)[0]
    assert root > 0.0
    monkeypatch.setattr(cp, '_newton_pressure', cp._newton_pressure.py_func)
    calls = _counted(monkeypatch, cp, '_pump_draw')
    got = cp.solve_pump_pressure.py_func(opening, pc, pr, params, root * (1.0 + offset), 0.0)[0]
    assert got == pytest.approx(root, rel=1e-12)
    assert calls[0] <= MAX_EVALUATIONS, f'{calls[0]} evaluations of the draw from a guess off by {offset:g}'
