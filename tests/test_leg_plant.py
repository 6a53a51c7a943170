"""The serial leg's plant (ehas_plant.physics, rig serial_leg): physics checks and the Radau acceptance test.

Acceptance scenario (spec manipulators 4.1 circle, 1 Hz, 2 cycles): open loop from the
rest state, each valve driven by its holding voltage plus the motive voltage of the
circle's stroke speed, V_i(t) = V_hold,i + V_f0,i(y'_d,i(t)) with the OSFF basic law of
spec 3.4(a) on the rig's true valve (V_f0 = -y'_d sqrt(Sigma / (P_rv A_x)), A_x = A_c
extending, A_r retracting; y'_d from the leg's inverse kinematics of the circle),
sampled at each tick's start and held over it like a D/A output. The compiled plant
at the rig file's substep must stay within 1 um (strokes), 0.1 MPa (chamber
pressures) and 2 um (foot) of the independent Radau solution (reference_leg.py,
rtol 1e-10), at every tick. The reference takes about 5 minutes (Radau on 2000 held ticks): its solution is
stored by ``reference_cache`` and solved again whenever anything it depends on changes.
"""
from __future__ import annotations

import dataclasses
import functools
import math
import time
from pathlib import Path

import numpy as np
import pytest

from ehas_kinematics.leg import ik
from ehas_plant.physics.cylinder_plant import CylinderPlant
from ehas_plant.physics.plant import make_plant
from ehas_plant.physics.plant import BenchPlant, CoupledPlant
from ehas_plant.rig.description import load_rig

import reference_leg
import scipy
from reference_cache import cached
from reference_leg import ROW, LegRef, ReferenceLeg, jacobians

TICK = 1e-3
FREQUENCY = 1.0                  # Hz (spec 4.1)
CYCLES = 2                       # spec 4.1: n = 2
RADIUS = 0.040                   # m, rho of the circle (spec 4.1)
STROKE_BOUND = 1e-6              # m
PRESSURE_BOUND = 0.1e6           # Pa
FOOT_BOUND = 2e-6                # m
N_TICKS = int(round(CYCLES / FREQUENCY / TICK))


@functools.lru_cache(maxsize=None)
def _rig(valve_set: str = 'C'):
    rig = load_rig('serial_leg')
    return rig if valve_set == 'C' else rig.with_overrides({'rig.valve_set': valve_set})


def _with_substep(rig, substep: float):
    return dataclasses.replace(rig, timing=dataclasses.replace(rig.timing, plant_substep=substep))


def circle_voltages(rig, plant: CoupledPlant) -> np.ndarray:
    """(N_TICKS, 2) coil voltages of the open-loop circle drive (module doc)."""
    geo = rig.mechanism.geometry
    x0, z0 = geo.rest_foot()
    w = 2.0 * math.pi * FREQUENCY
    out = np.empty((N_TICKS, 2))
    prv = rig.supply.relief_pressure
    for k in range(N_TICKS):
        t = k * TICK
        s, c = math.sin(w * t), math.cos(w * t)
        r = ik(geo, x0 + RADIUS * s, z0 + RADIUS - RADIUS * c, RADIUS * w * c, RADIUS * w * s)
        for i, (act, yd) in enumerate(zip(rig.actuators, (r.dy_l, r.dy_u))):
            cyl, v = act.plant.cylinder, act.plant.valve
            sigma = cyl.cap_area ** 3 / v.valve_coefficient_a ** 2 + cyl.rod_area ** 3 / v.valve_coefficient_b ** 2
            area = cyl.cap_area if yd >= 0.0 else cyl.rod_area
            u_f0 = yd * math.sqrt(sigma / (prv * area))          # opening, extension-positive (spec 3.4a)
            out[k, i] = plant.holding_voltage[i] + u_f0 / v.wiring_sign
    return out


def kernel_run(substep: float):
    rig = _with_substep(_rig(), substep)
    plant = make_plant(rig)
    volts = circle_voltages(rig, plant)
    rows = []

    def grab():
        s = plant.outputs()
        rows.append(np.concatenate([s.position, s.cap_pressure, s.rod_pressure,
                                    [s.mechanism['foot/x'], s.mechanism['foot/z'], s.pump_pressure]]))
    grab()
    for k in range(N_TICKS):
        plant.advance(volts[k], TICK)
        grab()
    return np.array(rows)


@functools.lru_cache(maxsize=None)
def reference_run():
    """(rows, solve seconds, stored): the Radau solution of the circle drive, stored by reference_cache (keyed
    by the reference's source, its parameters, the kernel's rest state and the voltages)."""
    rig = _rig()
    plant = make_plant(rig)
    volts = circle_voltages(rig, plant)
    params = LegRef.from_rig(rig)
    x0, pp0 = np.asarray(plant.x0, dtype=float), float(plant.rest_pump_pressure)

    def solve():
        ref = ReferenceLeg(params, x0, pp0, rtol=1e-10)
        rows = []
        start = time.perf_counter()

        def grab():
            o = ref.outputs()
            rows.append(np.concatenate([o['y'], o['pc'], o['pr'], o['foot'], [o['pp']]]))
        grab()
        for k in range(N_TICKS):
            ref.advance(volts[k], TICK)
            grab()
        return {'rows': np.array(rows)}, time.perf_counter() - start
    out, seconds, stored = cached('leg_circle', [Path(reference_leg.__file__), repr(params), x0, pp0, volts, TICK,
                                                 1e-10, scipy.__version__, np.__version__], solve)
    return out['rows'], seconds, stored


def errors(substep: float) -> dict[str, float]:
    ref = reference_run()[0]
    ker = kernel_run(substep)
    e = np.abs(ker - ref)
    return {'stroke': e[:, 0:2].max(), 'pressure': e[:, 2:6].max(), 'foot': e[:, 6:8].max(),
            'pump': e[:, 8].max(), 'worst_tick': int(e[:, 0:2].max(axis=1).argmax())}


def test_leg_kernel_matches_radau_reference_on_the_circle():
    """Compiled leg plant vs the Radau reference: strokes 1 um, pressures 0.1 MPa, foot 2 um (1 Hz circle, 2 cycles)."""
    rig = _rig()
    ref, seconds, stored = reference_run()
    # the scenario does what it is meant to: the foot travels round a loop of about the circle's size
    span_x = ref[:, 6].max() - ref[:, 6].min()
    span_z = ref[:, 7].max() - ref[:, 7].min()
    assert 0.04 < span_x < 0.12 and 0.04 < span_z < 0.12, (span_x, span_z)
    assert np.all(ref[:, 0:2] > 0.0) and np.all(ref[:, 0:2] < 0.060), 'no end-stop contact'
    assert np.all(ref[:, 2:6] > 0.2e6), 'the chambers stay clear of the floor'
    e = errors(rig.timing.plant_substep)
    print(f'\n[leg circle 1 Hz] substep {rig.timing.plant_substep:g} s: max |dy| = {e["stroke"]:.3g} m '
          f'(tick {e["worst_tick"]}), max |dP_c|, |dP_r| = {e["pressure"]:.3g} Pa, |dP_p| = {e["pump"]:.3g} Pa, '
          f'|d foot| = {e["foot"]:.3g} m; foot span {span_x * 1e3:.1f} x {span_z * 1e3:.1f} mm; '
          f'reference {seconds:.1f} s' + (' (stored solution, tests/reference_cache.py)' if stored else ''))
    assert e['stroke'] <= STROKE_BOUND, e
    assert e['pressure'] <= PRESSURE_BOUND, e
    assert e['foot'] <= FOOT_BOUND, e


# ------------------------------------------------------------------ the bench through make_plant
@pytest.mark.parametrize('mode', ['vd', 'fd'])
def test_bench_through_make_plant_is_bit_identical_to_cylinder_plant(mode):
    """The single-cylinder rig through make_plant gives exactly CylinderPlant's numbers (every output, every tick)."""
    rig = load_rig('single_cylinder').with_options(pump_mode=mode)
    plant = make_plant(rig)
    assert isinstance(plant, BenchPlant) and plant.names == ('cylinder',)
    act = rig.actuators[0]
    old = CylinderPlant(act.plant, act.effects, pump_mode=mode, substep=rig.timing.plant_substep, ageing=act.ageing)
    rng = np.random.default_rng(3)
    for k in range(400):
        u = 1.0 + 3.0 * math.sin(2 * math.pi * 4.0 * k * TICK) + 0.5 * rng.standard_normal()
        plant.advance([u], TICK)
        old.advance(u, TICK)
        s, o = plant.outputs(), old.outputs()
        got = (s.position[0], s.velocity[0], s.cap_pressure[0], s.rod_pressure[0], s.pump_pressure, s.pump_flow,
               s.valve_flow[0], s.spool[0])
        assert got == tuple(o), (k, got, o)
    assert plant.time == old.time and s.mechanism == {}


# ------------------------------------------------------------------ the leg's equations
def test_leg_rhs_matches_reference_rhs_at_random_states():
    """Compiled stroke accelerations, chamber rates and P_p equal the reference's (joint-space Lagrange) at random states."""
    rig = _rig()
    plant = make_plant(rig)
    ref = ReferenceLeg(LegRef.from_rig(rig), plant.x0, plant.rest_pump_pressure)
    rng = np.random.default_rng(11)
    for _ in range(40):
        X = ref.X.copy()
        X[0:2] += rng.uniform(-0.08, 0.08, 2)
        X[2:4] = rng.uniform(-1.0, 1.0, 2)
        X[4:8] = rng.uniform(0.05e6, 6.9e6, 4)
        coil = rng.uniform(-1.0, 1.0, 2)
        d = ref.rhs(0.0, X, coil)
        m, hvec, qg, jy, y, yd, _ = ref._mechanics(X[0:2], X[2:4])
        if np.any(y < 0.0) or np.any(y > 0.06):
            continue
        eps = 1e-6
        jyp = ref._mechanics(X[0:2] + eps * X[2:4], X[2:4])[3]
        jym = ref._mechanics(X[0:2] - eps * X[2:4], X[2:4])[3]
        ydd = jy @ d[2:4] + ((jyp - jym) @ X[2:4]) / (2 * eps)       # y'' = J_y q'' + J_y' q'
        dk, pp = plant.derivatives(np.concatenate([y, yd, X[4:8]]), coil)
        assert pp == pytest.approx(ref.pp, rel=1e-10)
        assert np.allclose(dk[0:2], yd, rtol=1e-12, atol=1e-15)
        assert np.allclose(dk[2:4], ydd, rtol=1e-6, atol=1e-6), (dk[2:4], ydd)
        assert np.allclose(dk[4:8], d[4:8], rtol=1e-9, atol=1.0), (dk[4:8], d[4:8])


def test_rest_state_holds_the_weight():
    """At the initial pose with the holding voltages held, nothing moves; the holding forces are dV/dy (statics)."""
    rig = _rig()
    plant = make_plant(rig)
    geo = rig.mechanism.geometry
    assert np.allclose(plant.x0[:2], geo.rest_strokes(), atol=1e-15)
    s0 = plant.outputs()
    assert s0.mechanism['joint/alpha'] == pytest.approx(geo.initial_alpha, abs=1e-12)
    for _ in range(500):
        plant.advance(plant.holding_voltage, TICK)
    s = plant.outputs()
    assert np.max(np.abs(s.position - s0.position)) < 1e-9
    assert np.max(np.abs(s.cap_pressure - s0.cap_pressure)) < 1.0
    # independent statics: F_i = dV/dy_i, V = sum m g z_COM, from the reference geometry (central differences in y)
    p = LegRef.from_rig(rig)
    ref = ReferenceLeg(p, plant.x0, plant.rest_pump_pressure)

    def potential(yl, yu):
        val, _, _ = jacobians(p, ref._angles_from_strokes(yl, yu))[0]
        return sum(p.bodies[b][0] * p.gravity * val[ROW[com] + 1] for b, com in
                   (('upper', 'cu'), ('lower', 'cl'), ('lower_body', 'cc'), ('lower_piston', 'cp')))
    y0 = plant.x0[:2]
    h = 1e-6
    dv = [(potential(y0[0] + h, y0[1]) - potential(y0[0] - h, y0[1])) / (2 * h),
          (potential(y0[0], y0[1] + h) - potential(y0[0], y0[1] - h)) / (2 * h)]
    assert np.allclose(plant.rest_forces(y0), dv, rtol=1e-6)
    assert dv[0] < 0.0 and dv[1] < 0.0, 'the hanging leg pulls both rods out (tension, spec 1.2)'


def test_zero_voltage_creeps_out_and_holding_voltages():
    """Spec 3.2 'Plant behaviour to expect': at 0 V both pistons creep out; set N, c_lc = 0 holds the upper's ~141 N
    with ~+0.03 V; set C (the default) and set N with c_lc = 1.2e-11 hold at the Table 4.1 levels 0.13-0.19 V (spec 5.3)."""
    plant = make_plant(_rig())
    for _ in range(20):
        plant.advance([0.0, 0.0], TICK)
    assert np.all(plant.outputs().velocity > 0.0)
    tight = make_plant(_rig().with_overrides({'rig.valve_set': 'N',
                                              'rig.valve_sets.N.cylinder.piston_leakage_coefficient': 0.0}))
    assert 0.02 < tight.holding_voltage[1] < 0.04
    assert tight.rest_forces(tight.x0[:2])[1] == pytest.approx(-141.0, abs=3.0)
    for vs in ('C', 'N'):
        hold = make_plant(_rig(vs)).holding_voltage
        assert 0.12 < hold[0] < 0.16 and 0.13 < hold[1] < 0.19, (vs, hold)


def test_unloaded_creep_speed_at_zero_volts():
    """Spec 3.2 [D]: with set N, c_lc = 0 and no load (no gravity, no friction), the pistons creep out at ~4.9 mm/s
    at u = 0 (equal null pressures on unequal areas)."""
    rig = _rig().with_overrides({'rig.valve_set': 'N', 'rig.valve_sets.N.cylinder.piston_leakage_coefficient': 0.0,
                                 'mechanism.gravity': 0.0, 'known.friction.coulomb': 0.0,
                                 'known.friction.viscous': 0.0})
    plant = make_plant(rig)
    for _ in range(200):
        plant.advance([0.0, 0.0], TICK)
    assert np.allclose(plant.outputs().velocity, 4.9e-3, atol=0.1e-3), plant.outputs().velocity


def test_one_pump_couples_the_valves():
    """Spec 3.2 'Apply the supply limit': both valves wide open draw more than the pump delivers, so P_p falls below
    the relief setting for both, the relief closes and the draws add up to Q_p; one valve alone keeps more pressure."""
    rig = _rig()
    prv, qp = rig.supply.relief_pressure, rig.supply.flow

    def lowest(open_upper: bool):
        plant = make_plant(rig)
        volts = [-10.0, -10.0 if open_upper else plant.holding_voltage[1]]     # negative volts extend (spec 0.2)
        rows = []
        for _ in range(40):
            plant.advance(volts, TICK)
            s = plant.outputs()
            rows.append((s.pump_pressure, s.valve_flow.sum(), s.velocity[0]))
        return min(rows)
    both, one = lowest(True), lowest(False)
    assert both[0] < prv and both[1] == pytest.approx(qp, rel=1e-9), both
    assert both[0] < one[0] - 1e6, (both, one)
    assert both[2] > 0.0


def test_mechanism_couples_the_strokes():
    """A force on the lower cylinder alone accelerates both strokes (the links' mass matrix is not diagonal)."""
    from ehas_plant.physics.mechanisms.leg_links import leg_accelerations
    plant = make_plant(_rig())
    y = plant.x0[:2].copy()
    acc0, acc1 = np.empty(2), np.empty(2)
    pts = np.empty((11, 2))
    f = plant.rest_forces(y)
    leg_accelerations(plant.mp, y, np.zeros(2), f, acc0, pts)
    assert np.max(np.abs(acc0)) < 1e-9
    leg_accelerations(plant.mp, y, np.zeros(2), f + np.array([10.0, 0.0]), acc1, pts)
    assert acc1[0] > 0.0 and abs(acc1[1]) > 1e-3 * abs(acc1[0])


def test_saturated_valves_into_the_stops_stay_finite():
    """+-10 V held into the end stops: the tick is split by the stiffness bound and the state stays bounded."""
    plant = make_plant(_rig())
    base = int(round(TICK / plant.substep))
    for volts in ([10.0, 10.0], [-10.0, -10.0]):
        plant.reset()
        for _ in range(300):
            plant.advance(volts, TICK)
        s = plant.outputs()
        assert plant.last_substeps > base
        assert np.all(s.position > -1e-3) and np.all(s.position < 0.061)
        assert np.all(s.cap_pressure <= 7.2e6) and np.all(s.rod_pressure <= 7.2e6)


def test_floor_contact_holds_the_foot():
    """With the optional floor at the rest foot height, the extending leg at 0 V is stopped by the floor."""
    rig = _rig().with_overrides({'mechanism.floor.enabled': True})
    plant = make_plant(rig)
    z0 = plant.outputs().mechanism['foot/z']
    free = make_plant(_rig())
    for _ in range(300):
        plant.advance([0.0, 0.0], TICK)
        free.advance([0.0, 0.0], TICK)
    assert free.outputs().mechanism['foot/z'] < z0 - 0.01
    assert plant.outputs().mechanism['foot/z'] > z0 - 0.005


def test_piston_leakage_fault_ages_the_leg():
    """rig.ageing on a leg actuator: the piston-leak step fault enters its row at fault_time and moves the run."""
    from ehas_plant.physics.actuator import A_CLC
    rig = _rig().with_overrides({'actuators': [{'name': 'lower', 'rig': {'ageing': {
        'fault_time': 0.05, 'fault_piston_leakage': 1e-10}}}, {'name': 'upper'}]})
    aged, healthy = make_plant(rig), make_plant(_rig())
    for _ in range(200):
        aged.advance(aged.holding_voltage, TICK)
        healthy.advance(healthy.holding_voltage, TICK)
    assert aged.ap[0, A_CLC] == pytest.approx(healthy.ap[0, A_CLC] + 1e-10)
    assert aged.ap[1, A_CLC] == healthy.ap[1, A_CLC]
    assert abs(aged.outputs().position[0] - healthy.outputs().position[0]) > 1e-5
