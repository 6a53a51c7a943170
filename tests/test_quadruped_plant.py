"""The quadruped's plant (mechanism quadruped_body of the coupled stepper, rig quadruped): checks and the Radau test.

Acceptance scenario (spec manipulators 4.2 heave, 0.1 Hz, one cycle; issue 10): from the standing rest, the
body goes down 40 mm and back, all feet grounded. Drive, recorded on the kernel and replayed to both: every
10 ms (a 100 Hz D/A update, held) each valve gets V_i = V_hold,i + V_f0,i(y'_d,i) + V_fb,i with the basic OSFF
law of spec 3.4(a) on the true valve (y'_d from ``ehas_kinematics.quadruped.ik`` of the heave) and a
proportional holding term V_fb = -K_P (y_d - y) (spec 0.2 sign, K_P = 100 V/m on the kernel's strokes), so
the open-loop drift stays bounded. The compiled plant at the rig's substep must stay within 1 um (strokes)
and 5 um (body height) of the independent Radau solution (reference_quadruped.py, rtol 1e-10) at every
update. The 10 ms hold keeps the reference affordable (Radau restarts at each voltage step); even so the
whole cycle takes hours, so by default a window of it is compared (see the test).
"""
from __future__ import annotations

import dataclasses
import functools
import math
import os
import time
from pathlib import Path

import numpy as np
import pytest

from ehas_kinematics import quadruped as Q
from ehas_plant.errors import ConfigError, SimulationError
from ehas_plant.physics.plant import make_plant
from ehas_plant.physics.plant import CoupledPlant
from ehas_plant.physics.mechanisms.quadruped_body import MP_HOSE, QUADRUPED_CHANNELS
from ehas_plant.rig.description import load_rig

import reference_leg
import reference_quadruped
import scipy
import yaml
from ehas_bringup.bringup import effective_raw
from reference_cache import cached
from reference_quadruped import QuadRef, ReferenceQuadruped

HOLD = 0.010                     # s, D/A update of the acceptance drive
FREQUENCY = 0.1                  # Hz (spec 4.2)
HEAVE = 0.040                    # m, l_com (spec 4.2)
KP = 100.0                       # V/m, holding term of the drive (20 V/m lets the body drift off in X)
STROKE_BOUND = 1e-6              # m
HEIGHT_BOUND = 5e-6              # m
N_HOLDS = int(round(1.0 / FREQUENCY / HOLD))
WINDOW = (200, 30)               # holds of the default reference window: t = 2.0-2.3 s


@functools.lru_cache(maxsize=None)
def _rig():
    # the plant's numerics were measured on the leg's valve set C (the leakiest, the most damped hydraulic modes
    # and the largest holding voltages); the rig's default N_tight is checked in tests/test_quadruped_loop.py
    return load_rig('quadruped').with_overrides({'rig.valve_set': 'C'})


def _with(rig, **mech):
    return rig.with_overrides({f'mechanism.{k}': v for k, v in mech.items()})


def heave_demand(geo, t: float):
    """Twelve (y_d, y'_d) of the 0.1 Hz heave at t (spec 4.2: Z_C = z_a - l/2 (sin(w t - pi/2) + 1))."""
    w = 2.0 * math.pi * FREQUENCY
    z = geo.anchor_height - 0.5 * HEAVE * (math.sin(w * t - 0.5 * math.pi) + 1.0)
    dz = -0.5 * HEAVE * w * math.cos(w * t - 0.5 * math.pi)
    ddz = 0.5 * HEAVE * w * w * math.sin(w * t - 0.5 * math.pi)
    body = ((0.0, 0.0, z), (0.0, 0.0, dz), (0.0, 0.0, ddz), (0.0, 0.0, 0.0))
    feet = tuple((f, (0.0,) * 3, (0.0,) * 3, (0.0,) * 3) for f in geo.rest_feet())
    s = Q.ik(geo, body, feet).strokes()
    return np.array([r[0] for r in s]), np.array([r[1] for r in s])


def _ff_opening(rig, yd: np.ndarray) -> np.ndarray:
    """Basic OSFF opening u_f0 = y'_d sqrt(Sigma / (P_rv A_x)) on the true valve (spec 3.4a)."""
    out = np.empty(len(yd))
    prv = rig.supply.relief_pressure
    for i, act in enumerate(rig.actuators):
        cyl, v = act.plant.cylinder, act.plant.valve
        sigma = cyl.cap_area ** 3 / v.valve_coefficient_a ** 2 + cyl.rod_area ** 3 / v.valve_coefficient_b ** 2
        area = cyl.cap_area if yd[i] >= 0.0 else cyl.rod_area
        out[i] = yd[i] * math.sqrt(sigma / (prv * area)) / v.wiring_sign
    return out


@functools.lru_cache(maxsize=None)
def kernel_heave(substep: float | None = None):
    """(voltages (N, 12), rows (N + 1, 13) = strokes and body Z, demand strokes (N + 1, 12)) on the kernel."""
    rig = _rig()
    if substep is not None:
        rig = dataclasses.replace(rig, timing=dataclasses.replace(rig.timing, plant_substep=substep))
    plant = make_plant(rig)
    geo = rig.mechanism.geometry
    volts, rows, dem = [], [], []

    def grab(t):
        s = plant.outputs()
        rows.append(np.concatenate([s.position, [s.mechanism['body/z']]]))
        dem.append(heave_demand(geo, t)[0])
    grab(0.0)
    for k in range(N_HOLDS):
        t = k * HOLD
        y_d, dy_d = heave_demand(geo, t)
        v = plant.holding_voltage + _ff_opening(rig, dy_d) - KP * (y_d - plant.outputs().position)
        plant.advance(v, HOLD)
        volts.append(v)
        grab(t + HOLD)
    return np.array(volts), np.array(rows), np.array(dem)


def kernel_replay(volts: np.ndarray, substep: float) -> np.ndarray:
    rig = dataclasses.replace(_rig(), timing=dataclasses.replace(_rig().timing, plant_substep=substep))
    plant = make_plant(rig)
    rows = [np.concatenate([plant.outputs().position, [plant.outputs().mechanism['body/z']]])]
    for v in volts:
        plant.advance(v, HOLD)
        s = plant.outputs()
        rows.append(np.concatenate([s.position, [s.mechanism['body/z']]]))
    return np.array(rows)


@functools.lru_cache(maxsize=None)
def reference_heave(first: int, holds: int):
    """The reference over holds first .. first + holds - 1, started from the kernel's state after ``first``
    holds (replayed: the same numbers as :func:`kernel_heave`)."""
    rig = _rig()
    plant = make_plant(rig)
    volts = kernel_heave()[0]
    for k in range(first):
        plant.advance(volts[k], HOLD)
    x0, aux0 = plant.x.copy(), float(plant.aux[0])
    window = np.asarray(volts[first:first + holds], dtype=float)
    out, seconds, stored = radau_rows(f'quadruped_heave_{first}_{holds}', rig, x0, aux0, window)
    return out['rows'], seconds, int(out['nfev']), stored


def radau_rows(name: str, rig, x0: np.ndarray, aux0: float, volts: np.ndarray):
    """(``{'rows': strokes and body Z at the start and after each 10 ms hold of ``volts``, 'nfev': evaluations}``,
    solve seconds, whether stored) of the Radau reference (rtol 1e-10) started from the kernel's state ``x0``,
    ``aux0``; stored by reference_cache, keyed by the references' sources, the rig as written and as resolved
    (its dataclasses' repr: a changed default in the code, e.g. of the contact law, is another key), the start
    and the drive."""
    def solve():
        ref = ReferenceQuadruped(QuadRef(rig), x0.copy(), aux0, rtol=1e-10)
        start = time.perf_counter()
        rows = []

        def grab():
            o = ref.outputs()
            rows.append(np.concatenate([o['y'], [o['body'][2]]]))
        grab()
        for v in volts:
            ref.advance(v, HOLD)
            grab()
        return {'rows': np.array(rows), 'nfev': np.int64(ref.nfev)}, time.perf_counter() - start
    return cached(name, [
        Path(reference_quadruped.__file__), Path(reference_leg.__file__),
        yaml.safe_dump(effective_raw(rig), sort_keys=True), repr((rig.mechanism, rig.actuators, rig.supply)),
        x0, aux0, volts, HOLD, 1e-10, scipy.__version__,
        np.__version__], solve)


# ------------------------------------------------------------------ the rig and the rest
def test_rig_loads_with_twelve_actuators_and_one_pump_at_9_mpa():
    rig = _rig()
    assert rig.mechanism_type == 'quadruped_body'
    assert tuple(a.name for a in rig.actuators) == Q.ACTUATOR_NAMES
    assert rig.supply.relief_pressure == 9.0e6
    plant = make_plant(rig)
    assert isinstance(plant, CoupledPlant) and plant.x0.shape == (4 * 12 + 20,)
    assert tuple(plant.outputs().mechanism) == QUADRUPED_CHANNELS


def test_standing_rest_carries_the_weight_on_four_feet():
    """At rest the four normal forces sum to the weight, the friction is zero, nothing accelerates; the
    holding voltages are left-right symmetric (legs 1/3 and 2/4 mirror in Y)."""
    rig = _rig()
    plant = make_plant(rig)
    geo = rig.mechanism.geometry
    m = plant.outputs().mechanism
    fz = [m[f'foot_{j}/fz'] for j in (1, 2, 3, 4)]
    weight = geo.masses.total * rig.mechanism.gravity
    assert abs(sum(fz) - weight) < 1e-6 * weight, (fz, weight)
    assert all(m[f'foot_{j}/contact'] == 1.0 and abs(m[f'foot_{j}/fx']) < 1e-9 for j in (1, 2, 3, 4))
    # the legs' link COMs lie forward of the anchors (all knees forward): the front feet carry more
    assert fz[0] > fz[1] and abs(fz[0] - fz[2]) < 1e-6 and abs(fz[1] - fz[3]) < 1e-6
    dx, _ = plant.derivatives(plant.x0, plant.holding_voltage)
    assert np.max(np.abs(dx[12:24])) < 1e-8 and np.max(np.abs(dx[48:68])) < 1e-8
    assert np.max(np.abs(dx[24:48])) < 1.0                    # Pa/s
    hv = plant.holding_voltage.reshape(4, 3)
    assert np.allclose(hv[0], hv[2], atol=1e-9) and np.allclose(hv[1], hv[3], atol=1e-9)
    # penetration = F / k (spec 8 spring)
    k = rig.mechanism.contact.stiffness
    assert abs(-m['foot_1/z'] - fz[0] / k) < 1e-9


def test_rest_state_matches_the_reference_equations():
    """At the rest state the reference's accelerations vanish too (its own Lagrange form of the same model)."""
    rig = _rig()
    plant = make_plant(rig)
    ref = ReferenceQuadruped(QuadRef(rig), plant.x0, plant.rest_pump_pressure)
    d = ref.rhs(0.0, ref.X, plant.holding_voltage)
    assert np.max(np.abs(d[18:36])) < 1e-8
    assert np.max(np.abs(ref.outputs()['y'] - plant.x0[:12])) < 1e-12


def test_rhs_matches_reference_at_random_states():
    """Stroke accelerations and body accelerations of the kernel equal the reference's at moving states."""
    rig = _rig()
    plant = make_plant(rig)
    ref = ReferenceQuadruped(QuadRef(rig), plant.x0, plant.rest_pump_pressure)
    rng = np.random.default_rng(5)
    for i in range(12):
        X = ref.X.copy()
        X[0:3] += rng.uniform(-2e-4, 1e-4, 3) * np.array([1, 1, 1])
        X[3:6] = rng.uniform(-2e-4, 2e-4, 3)
        X[6:18] += rng.uniform(-0.05, 0.05, 12)
        X[18:24] = rng.uniform(-0.02, 0.02, 6)
        X[24:36] = rng.uniform(-0.3, 0.3, 12)
        X[36:60] = rng.uniform(0.5e6, 8.5e6, 24)
        # bristles from well inside the elastic range to past z_ss (~0.1-2 mm): the elastoplastic law's three parts
        X[60:68] = rng.uniform(-1e-4, 1e-4, 8) * (1.0 if i < 4 else 20.0)
        coil = rng.uniform(-0.5, 0.5, 12)
        d = ref.rhs(0.0, X, coil)
        mm, f, jy, y, yd, feet = ref.mechanics(X[0:18], X[18:36], X[60:68])
        acc_ref = jy @ d[18:36] + ref.stroke_vp
        # the kernel's state of the same configuration
        x = np.zeros(68)
        x[0:12], x[12:24], x[24:48] = y, yd, X[36:60]
        x[60:68] = X[60:68]
        x[48:54] = X[0:6]
        phi, th, psi = X[3:6]
        from reference_quadruped import _rotation
        rot = _rotation(np.array([phi + 0j]), np.array([th + 0j]), np.array([psi + 0j]))[0].real
        x[54:57] = rot.T @ X[18:21]
        dphi, dth, dpsi = X[21:24]
        x[57:60] = (dphi - dpsi * math.sin(th), dth * math.cos(phi) + dpsi * math.sin(phi) * math.cos(th),
                    -dth * math.sin(phi) + dpsi * math.cos(phi) * math.cos(th))
        dx, pp = plant.derivatives(x, coil)
        assert abs(pp - ref.pp) < 1e-3
        scale = np.max(np.abs(acc_ref))
        assert np.max(np.abs(dx[12:24] - acc_ref)) < 1e-6 * scale + 1e-9, (dx[12:24], acc_ref)
        assert np.max(np.abs(dx[24:48] - d[36:60])) < 1e-6 * np.max(np.abs(d[36:60])) + 1e-3
        assert np.max(np.abs(dx[60:68] - d[60:68])) < 1e-9 * np.max(np.abs(d[60:68])) + 1e-12
        # body: p'' = R (v_b' + w_b x v_b)
        pdd = rot @ (dx[54:57] + np.cross(x[57:60], x[54:57]))
        assert np.max(np.abs(pdd - d[18:21])) < 1e-6 * max(np.max(np.abs(d[18:21])), 1.0), (pdd, d[18:21])


# ------------------------------------------------------------------ behaviour
def test_zero_volts_the_robot_sinks_and_stays_on_its_feet():
    """With 0 V on every coil the pistons creep (spec 3.2) and the pose changes; the feet stay grounded."""
    plant = make_plant(_rig())
    z0 = plant.outputs().mechanism['body/z']
    for _ in range(200):
        plant.advance(np.zeros(12), 1e-3)
    m = plant.outputs().mechanism
    assert abs(m['body/z'] - z0) > 1e-4
    assert all(m[f'foot_{j}/contact'] == 1.0 for j in (1, 2, 3, 4))


def test_holding_voltages_hold_the_pose():
    plant = make_plant(_rig())
    x0 = plant.x0.copy()
    for _ in range(500):
        plant.advance(plant.holding_voltage, 1e-3)
    assert np.max(np.abs(plant.x[:12] - x0[:12])) < 1e-7
    assert abs(plant.x[50] - x0[50]) < 1e-7


def test_heavier_body_sinks_deeper_and_needs_more_holding_force():
    light = make_plant(_rig())
    heavy = make_plant(_with(_rig(), **{'geometry.masses.body_mass': 120.0}))
    ml, mh = light.outputs().mechanism, heavy.outputs().mechanism
    assert mh['foot_1/fz'] > 1.5 * ml['foot_1/fz']
    assert mh['body/z'] < ml['body/z'] - 1e-4


def test_suspended_body_lets_the_legs_hang():
    """suspended [A]: the body does not move; the feet lift off the ground as the legs hang."""
    plant = make_plant(_with(_rig(), suspended=True))
    m = plant.outputs().mechanism
    assert all(m[f'foot_{j}/contact'] == 0.0 for j in (1, 2, 3, 4)) or plant.x0[50] == _rig().mechanism.geometry.anchor_height
    dx, _ = plant.derivatives(plant.x0, plant.holding_voltage)
    assert np.max(np.abs(dx[48:60])) == 0.0
    assert np.max(np.abs(dx[12:24])) < 1e-8


def _lift_run(substep: float, ticks: int = 300):
    rig = _rig()
    rig = dataclasses.replace(rig, timing=dataclasses.replace(rig.timing, plant_substep=substep))
    plant = make_plant(rig)
    v = plant.holding_voltage.copy()
    v[9] += 0.3                   # lower_4 retracts (positive volts, spec 0.2): its foot lifts off at once
    rows, contact, load = [], [], []
    for _ in range(ticks):
        plant.advance(v, 1e-3)
        m = plant.outputs().mechanism
        rows.append(np.concatenate([plant.x[:12], plant.x[48:51]]))
        contact.append(m['foot_4/contact'])
        load.append((m['foot_4/fz'], m['foot_1/fz'] + m['foot_2/fz'] + m['foot_3/fz'], m['foot_4/z']))
    return np.array(rows), np.array(contact), np.array(load)


def test_lift_off_and_touchdown_are_crossed_at_the_rig_substep():
    """Leg 4's lower cylinder retracts: its foot lifts off in the second tick (no force, above the ground, the
    other three carry the weight), the body then tips about the 1-2 diagonal (the COM sits on it) and the
    foot touches down again at 58 ms. Across both events the rig's RK4 (largest step 500 us, split to 6-7
    steps a tick here by the chambers' stiffness) stays within 0.5 um of a 10 us run (measured 0.28 um
    strokes, 0.30 um body under the elastoplastic pad, largest after the touchdown where the rising normal
    force sweeps the bristle law's transition; 0.15 / 0.17 um under LuGre): the continuous contact force leaves
    only kinks and that transition, which the steps cross without splitting."""
    rig = _rig()
    weight = rig.mechanism.geometry.masses.total * rig.mechanism.gravity
    coarse, c_contact, load = _lift_run(rig.timing.plant_substep)
    fine, f_contact, _ = _lift_run(1e-5)
    changes = np.flatnonzero(np.diff(c_contact))
    assert c_contact[0] == 1.0 and len(changes) >= 2 and c_contact[changes[0] + 1] == 0.0 \
        and c_contact[changes[1] + 1] == 1.0, changes
    assert changes[0] <= 1, changes                      # lifts off at once
    swing = c_contact == 0.0
    # no force in swing; the foot rises off the ground (it may leave while the damper still holds it within
    # the rest penetration: F_n reaches 0 before the penetration does)
    assert np.all(load[swing, 0] == 0.0) and np.all(load[swing, 2] > -3e-4) and load[swing, 2].max() > 1e-4
    assert np.all(np.abs(load[swing, 1] - weight) < 0.5 * weight)
    assert np.array_equal(c_contact, f_contact)
    e = np.abs(coarse - fine)
    print(f'\n[lift-off/touchdown] contact changes at ticks {changes.tolist()}; {rig.timing.plant_substep * 1e6:g} us '
          f'vs 10 us: max |dy| = {e[:, :12].max():.3g} m, max |d body| = {e[:, 12:].max():.3g} m')
    assert e[:, :12].max() < 5e-7 and e[:, 12:].max() < 5e-7


def _held(plant, seconds: float):
    """Hold the rest strokes with a proportional law (K_P as the heave drive's, 10 ms updates); hose forces."""
    y0 = plant.x0[:12]
    f = []
    for _ in range(int(round(seconds / HOLD))):
        plant.advance(plant.holding_voltage - KP * (y0 - plant.outputs().position), HOLD)
        m = plant.outputs().mechanism
        f.append((m['hose/fx'], m['hose/fy'], m['hose/fz']))
    return np.array(f)


def test_hose_tension_is_off_by_default_and_bounded_when_on():
    """Off by default; on, each axis stays within 0..A_k (Z: A_Z = -50 N), varies slowly, is seeded (the same
    run twice) and pushes the held robot (open loop, at the holding voltages, a sideways push tips it over:
    nothing holds the strokes)."""
    off = make_plant(_rig())
    assert np.all(_held(off, 0.5) == 0.0)
    on = make_plant(_with(_rig(), **{'hose.enabled': True}))
    f = _held(on, 5.0)
    assert np.all(f[:, 0:2] >= 0.0) and np.all(f[:, 0:2] <= 50.0) and np.all(f[:, 2] <= 0.0) and np.all(f[:, 2] >= -50.0)
    assert np.ptp(f[:, 1]) > 5.0 and np.max(np.abs(np.diff(f, axis=0))) < 1.0    # varies, slowly (N per 10 ms)
    again = make_plant(_with(_rig(), **{'hose.enabled': True}))
    _held(again, 5.0)
    assert np.array_equal(again.x, on.x)
    ref = make_plant(_rig())
    _held(ref, 5.0)
    assert abs(on.x[49] - ref.x[49]) > 1e-6 and on.x[50] < ref.x[50]                 # pushed sideways, pulled down


def _pads(plant, s0: float) -> np.ndarray:
    """Where each foot's pad grips the floor (X, Y) [m]: the foot tip less its bristle deflection z = -F_t / s0
    (loaded feet, F_n > f_on; the damping term is negligible at these speeds)."""
    m = plant.outputs().mechanism
    return np.array([[m[f'foot_{j}/x'] + m[f'foot_{j}/fx'] / s0, m[f'foot_{j}/y'] + m[f'foot_{j}/fy'] / s0]
                     for j in (1, 2, 3, 4)])


def test_an_elastoplastic_pad_does_not_creep_under_a_varying_load_where_lugre_does():
    """The hose tension (0-50 N per axis, slowly varying) on the held robot, 5 s: the pads deform, but under the
    elastoplastic law (the default) their grip on the floor does not move (measured 0.03 um); under LuGre every
    movement of a loaded pad slides a share of it (measured 18 um in 5 s, 40 um in 15 s; FootContact's doc)."""
    slid = {}
    for model in ('elastoplastic', 'lugre'):
        rig = _with(_rig(), **{'hose.enabled': True, 'contact.friction_model': model})
        plant = make_plant(rig)
        s0 = rig.mechanism.contact.tangential_stiffness
        start = _pads(plant, s0)
        _held(plant, 5.0)
        slid[model] = float(np.max(np.hypot(*(_pads(plant, s0) - start).T)))
    assert slid['elastoplastic'] < 0.5e-6 and slid['lugre'] > 5e-6, slid


def test_ageing_hook_is_off_by_default():
    plant = make_plant(_rig())
    assert not plant._ageing_active


# ------------------------------------------------------------------ the acceptance test
def test_quadruped_kernel_matches_radau_reference_on_the_heave():
    """Compiled quadruped vs the Radau reference: strokes 1 um, body height 5 um on the 0.1 Hz heave.

    The reference costs ~5-10 s of Radau per 10 ms hold (~550 evaluations of a 13 ms right-hand side at
    rtol 1e-10): the whole cycle (1000 holds, 1.5-3 h) runs with EHAS_QUADRUPED_FULL_CYCLE=1; by default the
    window t = 2.0-2.3 s (the descent at its fastest, 12.6 mm/s body speed), started from the kernel's state."""
    volts, ker, dem = kernel_heave()
    # the scenario does what it is meant to: the body goes down ~40 mm and back, nothing in the stops
    dz = ker[:, 12] - ker[0, 12]
    assert -0.045 < dz.min() < -0.035 and abs(dz[-1]) < 0.002, (dz.min(), dz[-1])
    assert np.all(ker[:, :12] > 0.002) and np.all(ker[:, :12] < 0.058)
    first, holds = (0, N_HOLDS) if os.environ.get('EHAS_QUADRUPED_FULL_CYCLE') == '1' else WINDOW
    ref, seconds, nfev, stored = reference_heave(first, holds)
    e = np.abs(ker[first:first + holds + 1] - ref)
    print(f'\n[quadruped heave 0.1 Hz] substep {_rig().timing.plant_substep:g} s, t = {first * HOLD:.2f}-'
          f'{(first + holds) * HOLD:.2f} s: max |dy| = {e[:, :12].max():.3g} m, max |dZ_body| = {e[:, 12].max():.3g} m; '
          f'body travel {dz.min() * 1e3:.2f} mm over the cycle; tracking max |y_d - y| '
          f'{np.abs(dem - ker[:, :12]).max() * 1e3:.2f} mm; reference {seconds:.0f} s, {nfev} evaluations'
          + (' (stored solution, tests/reference_cache.py)' if stored else ''))
    assert e[:, :12].max() <= STROKE_BOUND
    assert e[:, 12].max() <= HEIGHT_BOUND


#: the voltage-step scenario: valve sets, holds of 10 ms, step size [V]. Under the default N_tight the kernel
#: misses the strokes' 1 um against Radau across such steps at any of the steps measured (2026-12-24: 500 us
#: 5.65 um, 250 us 1.84 um, 100 us 3.5 um, 10 us 0.023 um; 150x for a tenth of the step, near h^2, the mark of
#: the contact's and friction's kinks inside a step, not RK4's h^4): a strict xfail, which breaks the day the numerics
#: meet it (docs/quadruped_plant.md, "Numerics and events"). Set C passes (5 nm).
STEP_SETS = (pytest.param('N_tight', marks=pytest.mark.xfail(
    strict=True, reason='N_tight across voltage steps: 5.65 um at the 500 us step (100 us: 3.5 um) > 1 um')), 'C')
STEP_HOLDS = 5
STEP_VOLTS = 0.2


def step_drive(rig, seed: int = 3) -> np.ndarray:
    """Holding voltages plus a fresh random +-STEP_VOLTS step on every valve at every 10 ms hold."""
    rng = np.random.default_rng(seed)
    return make_plant(rig).holding_voltage + rng.uniform(-STEP_VOLTS, STEP_VOLTS, (STEP_HOLDS, len(rig.actuators)))


@pytest.mark.parametrize('valve_set', STEP_SETS)
def test_quadruped_kernel_matches_radau_reference_across_voltage_steps(valve_set):
    """Voltage steps are what the RK4 pays for (the heave's smooth drive barely excites the hydraulic modes):
    from the standing rest, every valve gets a new random step of up to +-0.2 V every 10 ms for 50 ms, and the
    kernel at the rig's step (largest 500 us, the chambers' stiffness split deciding) stays within 1 um
    (strokes) and 5 um (body height) of the Radau reference at every update."""
    rig = load_rig('quadruped').with_overrides({'rig.valve_set': valve_set})
    volts = step_drive(rig)
    plant = make_plant(rig)
    x0, aux0 = plant.x.copy(), float(plant.aux[0])
    ker = [np.concatenate([plant.outputs().position, [plant.outputs().mechanism['body/z']]])]
    steps = []
    for v in volts:
        plant.advance(v, HOLD)
        steps.append(plant.last_substeps)
        o = plant.outputs()
        ker.append(np.concatenate([o.position, [o.mechanism['body/z']]]))
    ker = np.array(ker)
    out, seconds, stored = radau_rows(f'quadruped_steps_{valve_set}', rig, x0, aux0, volts)
    e = np.abs(ker - out['rows'])
    moved = np.abs(ker[-1, :12] - ker[0, :12]).max()
    print(f'\n[quadruped voltage steps, {valve_set}] {STEP_HOLDS} x 10 ms, RK4 steps per 1 ms tick in the last hold '
          f'{steps[-1] // 10}: max |dy| = {e[:, :12].max():.3g} m, max |dZ_body| = {e[:, 12].max():.3g} m; strokes moved '
          f'up to {moved * 1e3:.3f} mm; reference {seconds:.0f} s' + (' (stored)' if stored else ''))
    assert moved > 1e-4                                  # the steps move the strokes (0.1 mm at least)
    assert e[:, :12].max() <= STROKE_BOUND
    assert e[:, 12].max() <= HEIGHT_BOUND


def test_a_state_that_blows_up_is_reported_with_the_body_pose_it_started_from():
    """A tick whose state becomes non-finite raises SimulationError naming the tick's start time, the body pose
    and the strokes at its start and the pump pressure (not the 68-number state vector)."""
    plant = make_plant(_rig())
    plant.advance(plant.holding_voltage, 1e-3)
    plant.x[48 + 9] = 1e200                 # the body's roll rate: w x (w x c) overflows in the first substep
    with pytest.raises(SimulationError, match=r'in the tick from t = 0\.0010 s; the body at its start: x .* m, '
                                              r'.*pitch .*strokes \[mm\] lower_1 .*pump 9\.\d\d MPa'):
        plant.advance(plant.holding_voltage, 1e-3)


# ---------------------------------------------------------------- the hoist of a plan that starts suspended

def _hoist_rig(**mech):
    rig = load_rig('quadruped').with_overrides({'plan.init_time': 0.2, 'plan.hold_time': 0.4,
                                                **{f'mechanism.{k}': v for k, v in mech.items()}})
    return rig.with_options(plan='walk_representative')


def test_a_suspended_plan_starts_on_the_hoist_is_lowered_and_handed_to_its_feet():
    """spec 4.5 on the hoist: the ramp with the body held level hoist_lift above its standing height, the feet
    in the air; lowered on a half cosine to the standing height by mid-hold, arriving there to the nanometre;
    then free on its feet while the hoist's force at C ramps from what the feet do not carry to 0 at the hold's
    end (the plan's 0.6 s)."""
    rig = _hoist_rig()
    plant = make_plant(rig)
    hoist = plant._hoist
    geo = rig.mechanism.geometry
    assert hoist is not None and hoist.z_top == pytest.approx(geo.anchor_height + 0.02)
    z_stand = hoist.z_stand
    assert z_stand == pytest.approx(geo.anchor_height - 0.234e-3, abs=2e-6)      # the standing rest's sink
    fz = [f'foot_{j}/fz' for j in range(1, 5)]
    z, up, load = [], [], []
    for _ in range(700):
        plant.advance(plant.holding_voltage, 1e-3)
        m = plant.outputs().mechanism
        z.append(m['body/z'])
        up.append(plant.mp[MP_HOSE + 2])
        load.append(sum(m[k] for k in fz))
    z, up, load = np.array(z), np.array(up), np.array(load)
    assert np.all(z[:200] == pytest.approx(geo.anchor_height + 0.02, abs=1e-12))   # held during the ramp
    assert np.all(load[:200] == 0.0)                                                # the feet in the air
    assert z[399] == pytest.approx(z_stand, abs=1e-9)                              # lowered by mid-hold (0.4 s)
    assert np.all(np.diff(z[200:400]) <= 1e-15)                                    # going down all the way
    # (row k: the tick from k ms) the force from the handover tick, ramped out by the release
    assert up[:400].max() == 0.0 and up[400] > 0.0
    assert np.all(np.diff(up[400:600]) < 0.0) and np.all(up[600:] == 0.0)
    assert up[400] + load[399] == pytest.approx(rig.mechanism.geometry.masses.total * rig.mechanism.gravity,
                                                rel=1e-9)
    assert hoist.state == 'free'
    plant.reset()
    assert hoist.state == 'suspended' and plant.x[48 + 2] == pytest.approx(geo.anchor_height + 0.02)


def test_no_hoist_without_suspended_phases_or_when_the_mechanism_does_not_follow_them():
    """The heave starts standing; ``follow_plan_suspension: false`` keeps a walk standing from t = 0 (the
    robot drags its feet through the ramp, the former behaviour); ``hoist_lift`` is checked."""
    assert make_plant(load_rig('quadruped').with_options(plan='heave'))._hoist is None
    plant = make_plant(_hoist_rig(follow_plan_suspension=False))
    assert plant._hoist is None
    assert plant.outputs().mechanism['foot_1/fz'] > 200.0
    with pytest.raises(ConfigError, match='hoist_lift'):
        _hoist_rig(hoist_lift=-0.01)
