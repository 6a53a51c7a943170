"""The serial leg's K_D threshold (thesis 4.10a-g, spec manipulators 3.6) and its closed-loop check (issue 8).

Threshold: ehas_bringup.reports.leg_stability.leg_threshold (servo_error_dynamics along the plan's IK stroke
velocities). Closed loop: short runs of the thesis' PID (spec 3.5) on the emulated leg, vertical plan at
0.5 Hz, one cycle after a 2 s rest hold.
"""
import numpy as np
import pytest

from ehas_bringup.reports import leg_stability as L
from ehas_bringup.reports.stability_check import agreement
from ehas_control.laws.osff_servo import ServoValveModel, motive_gains
from ehas_kinematics.plans.foot import foot_plan
from ehas_plant.errors import ConfigError
from ehas_plant.rig.description import load_rig


@pytest.fixture(scope='module')
def rig():
    return load_rig('serial_leg').with_options(controller='pid', plan='vertical', frequency=0.5, cycles=1)


def test_demand_velocities_are_the_plans_stroke_rates(rig):
    vel = L.demand_velocities(rig, points_per_cycle=2000)
    fp = foot_plan(rig.plan, rig.mechanism.geometry)
    t = np.arange(2000) * 2.0 / 2000
    y = fp.stroke_demand_array(t)[:, :, 0]
    for i, name in enumerate(('lower', 'upper')):
        v = vel[name]
        assert v.max() > 0.01 and v.min() < -0.01                # both branches on the vertical reciprocation
        fd = np.gradient(y[:, i], t)                              # tests only: finite difference of the IK
        assert np.max(np.abs(fd[5:-5] - v[5:-5])) < 1e-3 * np.max(np.abs(v))


def test_thesis_reading_threshold_is_the_retraction_inverse_gain(rig):
    th = L.leg_threshold(rig, 27.0, 10.5, 0.22, reading='thesis')
    model = ServoValveModel.from_hydraulic_model(rig.controller_model(rig.actuators[0], 'osffpid'))
    k_ret = motive_gains(model)[1]                                 # |V_f0 / y_d'| retracting (4.7a), V s/m
    for name, a in th['actuators'].items():
        ret = a['branches']['retraction']
        assert ret['kd_threshold_max'] == pytest.approx(ret['inverse_gain_max'])
        assert ret['inverse_gain_max'] == pytest.approx(k_ret, rel=0.01)      # viscous term of D_x: < 1 %
        assert a['branches']['extension']['kd_threshold_max'] < 0.0           # extension never binds
        assert not a['stable'] and ret['stable_fraction'] == 0.0
    kd_star = th['kd_required']
    assert 1.0 < kd_star < 2.5                                     # set C: 1/g ~ 1.7 V s/m, 8x the thesis' 0.22
    assert L.leg_threshold(rig, 27.0, 10.5, 1.01 * kd_star, reading='thesis')['stable']
    assert not L.leg_threshold(rig, 27.0, 10.5, 0.99 * kd_star, reading='thesis')['stable']


def test_clean_reading_needs_no_derivative_gain(rig):
    for kd in (0.0, 0.14, 5.0):
        th = L.leg_threshold(rig, 9.5, 3.8, kd)
        assert th['reading'] == 'clean' and th['stable'] and th['kd_required'] == 0.0
    assert L.kd_sweep_values(0.0, 0.22) == [0.0, 0.22, 1.1, 4.4]
    vals = L.kd_sweep_values(1.7, 0.22)
    assert vals[0] == 0.0 and min(v for v in vals if v > 1.7) == pytest.approx(1.87)
    assert max(v for v in vals if v < 1.7) == pytest.approx(1.53)


def test_thesis_pid_gains_closed_loop_is_bounded(rig):
    cl = L.leg_closed_loop(rig, 'pid', *L.thesis_gains(rig, 'pid'), settle_time=2.0)
    assert cl.failure is None and cl.bounded and not cl.oscillating and not cl.saturating
    for a in cl.actuators.values():
        assert a['max_abs_error'] < 0.8 * a['amplitude'] and a['stop_contact_ticks'] == 0   # measured 0.44, 0.74
    clean = L.leg_threshold(rig, *L.thesis_gains(rig, 'pid'))
    thesis = L.leg_threshold(rig, *L.thesis_gains(rig, 'pid'), reading='thesis')
    assert agreement(clean['stable'], cl)['verdict'] == 'agree (stable)'
    assert agreement(thesis['stable'], cl)['verdict'] == 'conservative'
    js = cl.to_json()
    assert js['verdict'] == 'bounded' and set(js['actuators']) == {'lower', 'upper'}


def test_excessive_derivative_gain_is_caught(rig):
    """K_D = 40 V s/m (180x the thesis'): the emulated leg runs away, which neither reading of the
    inertia-free, continuous-time (4.10) predicts: the check reports it as optimistic."""
    cl = L.leg_closed_loop(rig, 'pid', 27.0, 10.5, 40.0, settle_time=2.0)
    assert cl.unstable and not cl.bounded
    for rd in ('clean', 'thesis'):
        th = L.leg_threshold(rig, 27.0, 10.5, 40.0, reading=rd)
        assert th['stable'] and agreement(th['stable'], cl)['verdict'] == 'optimistic'


def test_bad_input(rig):
    with pytest.raises(ConfigError):
        L.demand_velocities(load_rig('single_cylinder'))
    with pytest.raises(ConfigError):
        L.leg_closed_loop(rig.with_options(cycles=0.5), 'pid', 27.0, 10.5, 0.22)
