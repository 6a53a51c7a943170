"""Friction identification of the serial leg (thesis sec. 4.6, spec manipulators 3.7; issue 8).

The recording is a PID run (the thesis' gains) of the ``serial_leg_model`` rig on the vertical plan
(4.9a) at 0.5 Hz, one cycle after a 2 s settle (the rig file's 10 s is longer than these tests need):
no sensor noise, the supply at its relief setting, true friction away from the
thesis' 22.5 / 259.5 (32 N / 340 N s/m). The identification model (ehas_control.identification.leg_kernel) is the
thesis' incompressible quasi-static actuator with the links' inverse dynamics as its load.
"""
import argparse
import math
from dataclasses import replace

import numpy as np
import pytest

from ehas_bringup.offline.simulator import simulate
from ehas_control import identification as idn
from ehas_control.identification.leg_kernel import _residuals, solve_tick
from ehas_control.identification.leg_problem import (LEG_FRICTION_BOUNDS, leg_friction_parameters, leg_loads,
                                                     leg_problem_from_run)
from ehas_plant.physics.actuator import pack_servo_actuator
from ehas_plant.physics.plant import CoupledPlant
from ehas_plant.rig.description import load_rig

SETTLE = 2.0


@pytest.fixture(scope='module')
def model_rig():
    return (load_rig('serial_leg_model').with_overrides({'plan.settle_time': SETTLE})
            .with_options(controller='pid', plan='vertical', frequency=0.5, cycles=1))


@pytest.fixture(scope='module')
def recording(model_rig):
    return simulate(model_rig)


@pytest.fixture(scope='module')
def problem(model_rig, recording):
    return leg_problem_from_run(model_rig, recording)


@pytest.fixture(scope='module')
def truth(model_rig, problem):
    return problem.true_values(model_rig)


def test_model_rig_and_window(model_rig, problem, truth, recording):
    full = load_rig('serial_leg')
    for a in model_rig.actuators:
        assert a.sensors.lvdt_noise == 0.0 and a.plant.friction_model == 'coulomb'
        assert (a.plant.friction.coulomb, a.plant.friction.viscous) != (22.5, 259.5)
    assert truth == pytest.approx([32.0, 340.0])
    for lo_hi, t in zip((LEG_FRICTION_BOUNDS.coulomb, LEG_FRICTION_BOUNDS.viscous), truth):
        mid = 0.5 * (lo_hi[0] + lo_hi[1])
        assert lo_hi[0] < t < lo_hi[1] and abs(t - mid) > 0.05 * (lo_hi[1] - lo_hi[0])
    assert full.actuators[0].plant.friction.coulomb == 22.5
    # the scored window: the plan after the settle, one cycle at 0.5 Hz = 2000 ticks per actuator
    assert problem.actuators == ('lower', 'upper') and problem.coil.shape == (2, 2000)
    k0 = int(round(SETTLE / problem.dt))
    assert np.array_equal(problem.coil[0], recording['lower/coil'][k0:k0 + 2000])
    assert np.array_equal(problem.y_measured[1], recording['upper/y'][k0:k0 + 2000])
    assert problem.meta['window_start_s'] == pytest.approx(SETTLE)
    assert problem.supply_pressure == pytest.approx([7.0e6, 7.0e6])


def test_static_loads_are_the_plants_holding_forces(model_rig):
    """The inverse statics (loads='static' at the rest strokes) equal the forces that hold the plant's rest
    (CoupledPlant.rest_forces, -26.1 N lower, -140.8 N upper: docs/plant.md)."""
    plant = CoupledPlant(model_rig)
    y0 = plant.x0[:2]
    f = leg_loads(model_rig, y0[:, None], np.zeros((2, 1)), np.zeros((2, 1)))[:, 0]
    assert f == pytest.approx(plant.rest_forces(y0), rel=1e-9)
    assert f[1] == pytest.approx(-140.8, abs=0.5) and f[0] == pytest.approx(-26.1, abs=0.5)


def test_dynamic_loads_add_the_link_inertia(model_rig):
    """Forward dynamics under the inverse-dynamics loads give back the accelerations asked for."""
    from ehas_plant.physics.mechanisms.leg_links import leg_accelerations, pack_leg_mechanism
    mech = model_rig.mechanism
    mp = pack_leg_mechanism(mech.geometry.pack(), mech, mech.geometry.rest_foot()[1] - mech.floor.clearance)
    y = np.array([[0.028, 0.020], [0.031, 0.026]])
    v = np.array([[0.02, -0.03], [0.01, 0.015]])
    a = np.array([[0.3, -0.5], [-0.2, 0.4]])
    f = leg_loads(model_rig, y, v, a)
    static = leg_loads(model_rig, y, np.zeros_like(y), np.zeros_like(y))
    assert np.max(np.abs(f - static)) > 5.0            # the inertia is not negligible (stroke masses 18-256 kg)
    acc = np.empty(2)
    for k in range(2):
        leg_accelerations(mp, np.ascontiguousarray(y[:, k]), np.ascontiguousarray(v[:, k]),
                          np.ascontiguousarray(f[:, k]), acc, np.empty((11, 2)))
        assert acc == pytest.approx(a[:, k], abs=1e-9)


@pytest.mark.parametrize('u,load', [(0.0, -140.0), (-0.05, -26.0), (0.08, -140.0), (-2.0, 300.0), (3.0, -500.0),
                                    (-0.0015, -140.0)])
def test_tick_solve_meets_continuity_and_force_balance(model_rig, u, load):
    row = pack_servo_actuator(model_rig.actuators[1].plant, model_rig.actuators[1].effects)
    pp = 7.0e6
    for guess in ((3e6, 4e6, 0.0), (1e6, 6e6, 0.05), (6e6, 1e6, -0.05)):
        pc, pr, v, ok = solve_tick(u, load, 32.0, 420.0, pp, *guess, row)
        assert ok
        r1, r2, r3, *_ = _residuals(u, load, 32.0, 420.0, pp, pc, pr, v, row)
        assert abs(r1) < 1e-12 and abs(r2) < 1e-12 and abs(r3) < 1e-5
        ref = solve_tick(u, load, 32.0, 420.0, pp, 3e6, 4e6, 0.0, row)
        assert v == pytest.approx(ref[2], abs=1e-9)
    # a positive opening (P->A, B->T) extends against the hanging load, a negative one retracts
    assert solve_tick(0.5, -140.0, 32.0, 420.0, pp, 3e6, 4e6, 0.0, row)[2] > 0.01
    assert solve_tick(-0.5, -140.0, 32.0, 420.0, pp, 3e6, 4e6, 0.0, row)[2] < -0.01


def test_true_friction_cost_is_near_the_floor(problem, truth):
    c_true = problem.cost(truth[None])[0]
    assert c_true < 4.0 * problem.quantisation_floor               # measured 2.7x (compressibility lag left)
    assert problem.cost(np.array([[22.5, 259.5]]))[0] > 30.0 * c_true   # the thesis' values are far worse
    sim = problem.simulate(truth)
    assert sum(sim[a]['Is'] for a in problem.actuators) == pytest.approx(c_true, rel=1e-12)
    assert np.max(np.abs(sim['lower']['y'] - problem.y_measured[0])) < 50e-6


def test_shared_and_per_actuator_costs_agree(model_rig, recording, problem, truth):
    per = leg_problem_from_run(model_rig, recording, sharing='per_actuator')
    assert per.names == ('Fc_lower', 'alpha_v_lower', 'Fc_upper', 'alpha_v_upper')
    x = np.array([[30.0, 300.0], [40.0, 500.0]])
    assert per.cost(np.hstack([x, x])) == pytest.approx(problem.cost(x), rel=0, abs=0)
    assert per.actuator_costs(np.array([[30.0, 300.0, 40.0, 500.0]]))[0] == pytest.approx(
        [problem.actuator_costs(x[:1])[0, 0], problem.actuator_costs(x[1:])[0, 1]], rel=0, abs=0)
    assert per.true_values(model_rig) == pytest.approx(np.tile(truth, 2))
    assert np.isinf(problem.cost(np.array([[-1.0, 300.0]]))[0])


def test_self_recording_is_recovered_exactly(problem):
    """A recording made by the model itself (friction 40 N, 300 N s/m) costs 0 there, and DE finds it."""
    x0 = np.array([40.0, 300.0])
    sim = problem.simulate(x0)
    y = np.array([sim[a]['y'] for a in problem.actuators])
    n = 600
    own = replace(problem, y_measured=y[:, :n], coil=problem.coil[:, :n], load=problem.load[:, :n])
    assert own.cost(x0[None])[0] == 0.0
    de = idn.identify_de(own, seed=1, maxiter=60)
    assert de.best == pytest.approx(x0, rel=5e-3)


def test_rcga_recovers_the_model_rig_friction(problem, truth, model_rig):
    """The bench's RCGA (thesis settings) on the leg's problem: 5 runs (measured on this recording:
    F_c 32.1 N, alpha_v 335.5 N s/m, SD 0.5 % / 4.1 %, best Is 9.9e-6 m s = 1.6x the floor)."""
    res = idn.identify(problem, runs=5, seed=0)
    rel = np.abs(res.mean / truth - 1.0)
    assert rel[0] < 0.03 and rel[1] < 0.06, (res.mean, truth)
    assert res.sd_percent[0] < 5.0 and res.sd_percent[1] < 15.0
    assert np.min(res.costs) < 3.0 * problem.quantisation_floor
    rep = idn.bias_report(res, truth)
    assert rep['Fc']['at_bound'] is None and rep['alpha_v']['at_bound'] is None
    assert rep['alpha_v']['rel_bias'] == pytest.approx(res.mean[1] / truth[1] - 1.0)


def test_identify_report_on_a_leg_problem(problem, model_rig, tmp_path):
    """``ehas identify``'s leg report (DE, no plots): per parameter bounds, value, true value and rel_err."""
    from ehas_bringup.reports import identification as report
    args = argparse.Namespace(mcap=str(tmp_path / 'run.mcap'), seed=0, generations=40, no_plots=True,
                              model='osff')
    out, text, identified = report.fit_report(args, 'de', 1, model_rig, problem)
    assert out['model'] == 'leg_friction' and out['sharing'] == 'shared' and out['plan'] == 'vertical'
    fc = out['parameters']['Fc']
    assert (fc['lower'], fc['upper'], fc['true']) == (5.0, 70.0, 32.0)
    assert abs(fc['rel_err']) < 0.05 and math.isfinite(out['actuator_Is_m_s']['true']['upper'])
    assert 'friction shared (lower, upper)' in text[0]


def test_leg_decision_vectors():
    shared = leg_friction_parameters(('lower', 'upper'))
    assert [p.path for p in shared] == ['friction.coulomb', 'friction.viscous']
    assert [p.thesis_mean for p in shared] == [22.5, 259.5]
    per = leg_friction_parameters(('lower', 'upper'), 'per_actuator')
    assert [p.path for p in per][2:] == ['upper.friction.coulomb', 'upper.friction.viscous']
    with pytest.raises(ValueError):
        leg_friction_parameters(('lower',), 'both')
