"""Acceptance test: the RK4 plant kernel against an independent stiff reference (reference_plant.py).

Scenario: the full single-cylinder rig (every rig effect of the rig file on), from
the spec's rest state at y = 0, under the open-loop coil voltage
V(t) = 1 V + 3 V sin(2 pi 4 Hz t), held over each 1 ms tick like a D/A output,
for 3 cycles (0.75 s). It leaves the retraction stop, crosses the spool overlap
twice a cycle, reverses, and creeps by leakage-driven stick-slip while the spool
dwells in the overlap. The kernel runs at the rig file's plant substep
(``timing.plant_substep``); the reference is Radau at rtol = 1e-10 (atol scaled
per state), restarted at every tick and at every switching surface, with ideal
stick phases integrated as separate segments.

Bounds (project acceptance): position within 1 um, cap/rod/pump pressures within
0.1 MPa, at every tick. The same scenario is repeated with a piston (cross-port)
leakage c_lc = PISTON_LEAKAGE (4.7j,k), which the rig file leaves at 0.
"""
from __future__ import annotations

import dataclasses
import functools
import math
import time
from pathlib import Path

import numpy as np
import pytest

from ehas_plant.physics import cylinder_plant as cp
from ehas_plant.physics.cylinder_plant import CylinderPlant
from ehas_plant.rig.description import load_rig

import reference_plant
import scipy
from reference_cache import cached
from reference_plant import RefParams, ReferencePlant, algebraic, rhs

TICK = 1e-3
FREQUENCY = 4.0
CYCLES = 3
OFFSET, AMPLITUDE = 1.0, 3.0          # V
POSITION_BOUND = 1e-6                 # m
PRESSURE_BOUND = 0.1e6                # Pa
#: piston leakage of the c_lc case [m^3/(s Pa)]: the size of the condition-monitoring fault
#: (docs/assumptions.md, "Condition monitoring"): 3e-5 m^3/s (1.8 l/min) at 1 MPa across the piston
PISTON_LEAKAGE = 3e-11


def voltage(k: int) -> float:
    """Coil voltage held over tick k (sampled at the tick's start)."""
    return OFFSET + AMPLITUDE * math.sin(2.0 * math.pi * FREQUENCY * k * TICK)


N_TICKS = int(round(CYCLES / FREQUENCY / TICK))


@functools.lru_cache(maxsize=None)
def _rig():
    rig = load_rig('single_cylinder')
    return rig, rig.actuators[0]


def _model(clc: float):
    """The rig's true model with the piston leakage coefficient c_lc [m^3/(s Pa)]."""
    _, act = _rig()
    return dataclasses.replace(act.plant, cylinder=dataclasses.replace(act.plant.cylinder,
                                                                     piston_leakage_coefficient=clc))


@functools.lru_cache(maxsize=None)
def reference_run(mode: str, clc: float = 0.0):
    """Reference outputs (y, v, P_c, P_r, P_p) at every tick boundary, its segment log, solve time; stored by
    reference_cache, keyed by the reference's source, its parameters and the drive."""
    _, act = _rig()
    params = RefParams.from_rig(_model(clc), act.effects, mode)
    volts = np.array([voltage(k) for k in range(N_TICKS)])

    def solve():
        ref = ReferencePlant(params, rtol=1e-10)
        start = time.perf_counter()
        out = [ref.outputs()]
        for k in range(N_TICKS):
            ref.advance(volts[k], TICK)
            out.append(ref.outputs())
        log = list(ref.log)
        return ({'rows': np.array(out), 'log_t': np.array([t for t, _ in log], dtype=float),
                 'log_kind': np.array([k for _, k in log], dtype=str)}, time.perf_counter() - start)
    got, seconds, _stored = cached(f'bench_{mode}_{clc:g}', [Path(reference_plant.__file__), repr(params), volts,
                                                             TICK, 1e-10, scipy.__version__, np.__version__], solve)
    return got['rows'], tuple(zip(got['log_t'].tolist(), got['log_kind'].tolist())), seconds


def kernel_run(mode: str, substep: float, clc: float = 0.0):
    """Kernel outputs (y, v, P_c, P_r, P_p) at every tick boundary, stepped by ``advance(u, 1 ms)``."""
    _, act = _rig()
    plant = CylinderPlant(_model(clc), act.effects, pump_mode=mode, substep=substep)
    o = plant.outputs()
    out = [(o.position, o.velocity, o.cap_pressure, o.rod_pressure, o.pump_pressure)]
    for k in range(N_TICKS):
        plant.advance(voltage(k), TICK)
        o = plant.outputs()
        out.append((o.position, o.velocity, o.cap_pressure, o.rod_pressure, o.pump_pressure))
    return np.array(out)


def errors(mode: str, substep: float, clc: float = 0.0) -> dict[str, float]:
    """Maximum absolute kernel-minus-reference differences over the run."""
    ref = reference_run(mode, clc)[0]
    ker = kernel_run(mode, substep, clc)
    e = np.abs(ker - ref)
    return {'position': e[:, 0].max(), 'cap': e[:, 2].max(), 'rod': e[:, 3].max(), 'pump': e[:, 4].max(),
            'worst_tick': int(e[:, 0].argmax())}


@pytest.mark.parametrize('mode', ['vd', 'fd'])
def test_kernel_matches_reference_open_loop_4hz(mode):
    """Kernel at the rig's substep tracks the Radau reference: |dy| <= 1 um, |dP| <= 0.1 MPa (VD and FD)."""
    rig, _ = _rig()
    substep = rig.timing.plant_substep
    ref, log, seconds = reference_run(mode)
    kinds = [k for _, k in log]
    # the scenario exercises what it is meant to
    assert kinds.count('stick') >= 10 and kinds.count('spool') >= 6 and 'stop' in kinds
    assert ref[:, 0].min() < 0.0 < ref[:, 0].max() < rig.actuators[0].plant.cylinder.stroke
    assert np.all(ref[:, 2:4] > 1e6), 'the chamber pressures stay clear of the floor'
    e = errors(mode, substep)
    print(f'\n[{mode}] substep {substep:g} s: max |dy| = {e["position"] * 1e6:.4f} um (tick {e["worst_tick"]}), '
          f'max |dP_c| = {e["cap"] / 1e6:.5f} MPa, |dP_r| = {e["rod"] / 1e6:.5f} MPa, '
          f'|dP_p| = {e["pump"] / 1e6:.6f} MPa; reference {seconds:.1f} s')
    assert e['position'] <= POSITION_BOUND, e
    assert max(e['cap'], e['rod'], e['pump']) <= PRESSURE_BOUND, e


def test_kernel_matches_reference_with_piston_leakage():
    """With c_lc > 0 (4.7j,k) the kernel still tracks the reference within the bounds, and the leak matters.

    The c_lc run must differ from the c_lc = 0 run by more than the bounds, so a kernel
    that dropped (or mis-signed) the cross-port term could not pass.
    """
    rig, _ = _rig()
    substep = rig.timing.plant_substep
    ref, log, seconds = reference_run('vd', PISTON_LEAKAGE)
    tight = reference_run('vd')[0]
    assert np.all(ref[:, 2:4] > 1e6), 'the chamber pressures stay clear of the floor'
    effect = np.abs(ref - tight)
    assert effect[:, 0].max() > POSITION_BOUND and effect[:, 2:4].max() > PRESSURE_BOUND, \
        'the piston leak changes the run by more than the bounds'
    e = errors('vd', substep, PISTON_LEAKAGE)
    print(f'\n[vd, c_lc = {PISTON_LEAKAGE:g}] max |dy| = {e["position"] * 1e6:.4f} um (tick {e["worst_tick"]}), '
          f'max |dP_c| = {e["cap"] / 1e6:.5f} MPa, |dP_r| = {e["rod"] / 1e6:.5f} MPa, |dP_p| = '
          f'{e["pump"] / 1e6:.6f} MPa; leak effect |dy| {effect[:, 0].max() * 1e3:.3f} mm, |dP| '
          f'{effect[:, 2:4].max() / 1e6:.3f} MPa; reference {seconds:.1f} s')
    assert e['position'] <= POSITION_BOUND, e
    assert max(e['cap'], e['rod'], e['pump']) <= PRESSURE_BOUND, e


def _random_sliding_states(rng, p: RefParams, n: int, p_high: float):
    for _ in range(n):
        v = rng.choice([-1.0, 1.0]) * 10.0 ** rng.uniform(math.log10(2.0 * 1e-4), math.log10(0.4))
        yield (np.array([rng.uniform(-2e-4, p.stroke + 2e-4), v, rng.uniform(0.05e6, p_high),
                         rng.uniform(0.05e6, p_high), rng.uniform(-10.6, 10.6), rng.uniform(-800.0, 800.0)]),
               rng.uniform(-10.0, 10.0))


@pytest.mark.parametrize('clc', [0.0, PISTON_LEAKAGE])
@pytest.mark.parametrize('mode', ['vd', 'fd'])
def test_kernel_rhs_matches_reference_rhs(mode, clc):
    """At random sliding states (|v| beyond the stick band, chambers below P_p0) kernel dx/dt and P_p equal the reference's.

    Chamber pressures above the VD cut-off (back-flow into the pump line) are
    covered by test_plant_physics.test_pump_pressure_balances_supply_and_draw.
    """
    _, act = _rig()
    model = _model(clc)
    p = RefParams.from_rig(model, act.effects, mode)
    params = cp.pack_params(model, act.effects, mode)
    assert act.effects.stick_velocity < 2e-4
    rng = np.random.default_rng(7)
    dx = np.empty(6)
    for x, u in _random_sliding_states(rng, p, 2000, 0.999 * RefParams.from_rig(act.plant, act.effects, 'vd').cutoff_pressure):
        pp_k, _, _ = cp.derivatives(x, u, params, 0.5 * (x[2] + x[3]), 0.0, dx)
        pp_r = algebraic(x, p)[0]
        ref = rhs(0.0, x, u, 1 if x[1] > 0 else -1, p)
        assert pp_k == pytest.approx(pp_r, rel=1e-9, abs=1e-3), (x, u)
        atol = np.array([0.0, 1e-6, 1.0, 1.0, 0.0, 1e-6])     # m/s, m/s^2, Pa/s, Pa/s, V/s, V/s^2
        assert np.all(np.abs(dx - ref) <= 1e-9 * np.abs(ref) + atol), (x, u, dx, ref)
