"""What the feedback must supply on the serial leg (ehas_bringup.reports.leg_holding, issue 8): the measured voltage
statistics on synthetic columns, CE/TV -> standard deviation, the steady account's parts against the plant's
steady law, and the steady account against a measured OSFFPID run (docs/serial_leg.md, 'Why OSFFPID loses
below 0.5 Hz')."""
from __future__ import annotations

import math

import numpy as np
import pytest
from ehas_bringup.reports.leg_holding import (SPLIT_VARIANTS, holding_profile, holding_split, leg_rest_forces,
                                              voltage_std_from_indices, voltage_variation)
from ehas_bringup.reports.serial_leg import leg_rig
from ehas_bringup.analysis.run_data import RunData, scored
from ehas_bringup.offline.simulator import simulate
from ehas_control.laws.servo_steady import steady_opening
from ehas_plant.rig.description import load_rig

LEG = load_rig('serial_leg')


def test_voltage_std_from_indices():
    """sqrt(4 CE - (TV/nT)^2), V_max = 2 V: a constant 0.14 V has none, 0.14 + 0.02 sin has 0.02/sqrt(2);
    rounded indices with rms < mean give nan."""
    d = 20.0
    t = np.linspace(0.0, d, 200001)[:-1]
    for v, want in ((np.full(t.size, 0.14), 0.0), (0.14 + 0.02 * np.sin(2 * np.pi * 0.1 * t), 0.02 / math.sqrt(2))):
        ce, tv = np.mean(v ** 2) / 4.0, np.mean(np.abs(v)) * d
        assert voltage_std_from_indices(ce, tv, d) == pytest.approx(want, abs=1e-6)
    assert math.isnan(voltage_std_from_indices(5.0e-3, 2.88, 20.0))


def test_voltage_variation_on_synthetic_columns():
    """Over the scored window only: feedback, feedforward (v_f0 + v_fl + v_fbeta) and total statistics by hand."""
    rig = LEG.with_overrides({'plan.settle_time': 1.0}).with_options(plan='vertical', frequency=0.5, cycles=1)
    n = int(round(rig.duration / rig.timing.tick))
    t = np.arange(n) * rig.timing.tick
    cols = {'t': t}
    for a in ('lower', 'upper'):
        cols[f'{a}/v_b'] = np.where(t >= 1.0, 0.13 + 0.01 * np.sin(2 * np.pi * 0.5 * t), 5.0)
        cols[f'{a}/v_f0'] = np.where(t >= 1.0, 0.02, -5.0)
        cols[f'{a}/v_fl'] = np.full(n, 0.001)
        cols[f'{a}/v_fbeta'] = np.zeros(n)
        cols[f'{a}/coil'] = cols[f'{a}/v_b'] + cols[f'{a}/v_f0'] + cols[f'{a}/v_fl']
    run = RunData(cols, rig)
    m = scored(run)
    v = voltage_variation(run)
    fb = v['lower']['feedback']
    assert fb['mean_v'] == pytest.approx(0.13, abs=1e-4) and fb['std_v'] == pytest.approx(0.01 / math.sqrt(2), rel=1e-3)
    assert fb['ptp_smoothed_v'] == pytest.approx(0.02, rel=0.02)        # a 50 ms average of a 2 s sine
    assert v['upper']['feedforward']['std_v'] == pytest.approx(0.0, abs=1e-12)
    assert v['upper']['feedforward']['mean_v'] == pytest.approx(0.021)
    assert v['lower']['total']['mean_v'] == pytest.approx(np.mean(cols['lower/coil'][m]))


def test_steady_account_parts():
    """The account's holding variant is the plant's steady law at y' = 0 along the plan's postures; its slope
    in the rod force at rest is set by the piston leak (about 15x smaller without it); removing c_lc removes
    most of what the OSFFPID's feedback must supply at 0.1 Hz; the OSFF is the controller's model's."""
    rig = leg_rig(LEG, 'osffpid', 'vertical', 0.1)
    hold = holding_profile(rig, variant='holding', points_per_cycle=50)
    a = rig.actuators[1]
    cyl, va = a.plant.cylinder, a.plant.valve
    k = 17
    u = steady_opening(0.0, hold.force[1, k], 7.0e6, cyl.cap_area, cyl.rod_area, va.valve_coefficient_a,
                       va.valve_coefficient_b, va.leakage_coefficient_a, va.leakage_coefficient_b,
                       cyl.piston_leakage_coefficient, rig.controller.pressure_margin)[0]
    assert hold.v_need[1, k] == -u and np.all(hold.v_ff == 0.0)
    full = holding_profile(rig, variant='rig', points_per_cycle=50)
    assert np.array_equal(hold.force[:, 0], full.force[:, 0])           # y_d' = 0 at the plan's start: no friction
    assert np.allclose(leg_rest_forces(rig), hold.force[:, 0], rtol=5e-3)   # the rest pose, plus the start's inertia
    sp = holding_split(rig, points_per_cycle=100)
    assert set(sp['converged']) == set(SPLIT_VARIANTS) and sp['converged']['rig']
    for name, e in sp['actuators'].items():
        assert e['rest_force_n'] < 0.0 and e['v_hold_rest_v'] > 0.1                 # tension, retraction-sense bias
        assert abs(e['dv_hold_df_v_per_n']) > 10 * abs(e['dv_hold_df_no_piston_leak_v_per_n'])
        assert e['no_piston_leak']['osffpid_feedback']['ptp_v'] < 0.3 * e['rig']['osffpid_feedback']['ptp_v'], name


def test_steady_account_matches_a_measured_run():
    """The steady account predicts the measured OSFFPID feedback variation (peak-to-peak of the 50 ms average)
    within 25 % on the vertical plan at 0.1 Hz, 1 cycle after a 10 s hold."""
    rig = leg_rig(LEG, 'osffpid', 'vertical', 0.1, cycles=1)
    v = voltage_variation(simulate(rig))
    sp = holding_split(rig, points_per_cycle=400)
    for a in ('lower', 'upper'):
        measured, steady = v[a]['feedback']['ptp_smoothed_v'], sp['actuators'][a]['rig']['osffpid_feedback']['ptp_v']
        assert measured == pytest.approx(steady, rel=0.25), (a, measured, steady)
