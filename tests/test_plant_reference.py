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
0.1 MPa, at every tick.
"""
from __future__ import annotations

import functools
import math
import time

import numpy as np
import pytest

from ehas_plant import cylinder_plant as cp
from ehas_plant.cylinder_plant import CylinderPlant
from ehas_plant.rig import load_rig

from reference_plant import RefParams, ReferencePlant, algebraic, net_force, rhs

TICK = 1e-3
FREQUENCY = 4.0
CYCLES = 3
OFFSET, AMPLITUDE = 1.0, 3.0          # V
POSITION_BOUND = 1e-6                 # m
PRESSURE_BOUND = 0.1e6                # Pa


def voltage(k: int) -> float:
    """Coil voltage held over tick k (sampled at the tick's start)."""
    return OFFSET + AMPLITUDE * math.sin(2.0 * math.pi * FREQUENCY * k * TICK)


N_TICKS = int(round(CYCLES / FREQUENCY / TICK))


@functools.lru_cache(maxsize=None)
def _rig():
    rig = load_rig('single_cylinder')
    return rig, rig.actuators[0]


@functools.lru_cache(maxsize=None)
def reference_run(mode: str):
    """Reference outputs (y, v, P_c, P_r, P_p) at every tick boundary, its segment log, run time."""
    _, act = _rig()
    ref = ReferencePlant(RefParams.from_rig(act.plant, act.effects, mode), rtol=1e-10)
    start = time.perf_counter()
    out = [ref.outputs()]
    for k in range(N_TICKS):
        ref.advance(voltage(k), TICK)
        out.append(ref.outputs())
    return np.array(out), tuple(ref.log), time.perf_counter() - start


def kernel_run(mode: str, substep: float):
    """Kernel outputs (y, v, P_c, P_r, P_p) at every tick boundary, stepped by ``advance(u, 1 ms)``."""
    _, act = _rig()
    plant = CylinderPlant(act.plant, act.effects, pump_mode=mode, substep=substep)
    o = plant.outputs()
    out = [(o.position, o.velocity, o.cap_pressure, o.rod_pressure, o.pump_pressure)]
    for k in range(N_TICKS):
        plant.advance(voltage(k), TICK)
        o = plant.outputs()
        out.append((o.position, o.velocity, o.cap_pressure, o.rod_pressure, o.pump_pressure))
    return np.array(out)


def errors(mode: str, substep: float) -> dict[str, float]:
    """Maximum absolute kernel-minus-reference differences over the run."""
    ref = reference_run(mode)[0]
    ker = kernel_run(mode, substep)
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


def _random_sliding_states(rng, p: RefParams, n: int, p_high: float):
    for _ in range(n):
        v = rng.choice([-1.0, 1.0]) * 10.0 ** rng.uniform(math.log10(2.0 * 1e-4), math.log10(0.4))
        yield (np.array([rng.uniform(-2e-4, p.stroke + 2e-4), v, rng.uniform(0.05e6, p_high),
                         rng.uniform(0.05e6, p_high), rng.uniform(-10.6, 10.6), rng.uniform(-800.0, 800.0)]),
               rng.uniform(-10.0, 10.0))


@pytest.mark.parametrize('mode', ['vd', 'fd'])
def test_kernel_rhs_matches_reference_rhs(mode):
    """At random sliding states (|v| beyond the stick band, chambers below P_p0) kernel dx/dt and P_p equal the reference's.

    Chamber pressures above the VD cut-off (back-flow into the pump line) are
    covered by test_plant_physics.test_pump_pressure_balances_supply_and_draw.
    """
    _, act = _rig()
    p = RefParams.from_rig(act.plant, act.effects, mode)
    params = cp.pack_params(act.plant, act.effects, mode)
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
