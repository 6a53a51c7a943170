"""Condition monitoring (issue 4): rig ageing / fault injection and the controller's feedback monitor.

Offline simulator runs of ``single_cylinder`` OSFFPI at 1 Hz, 9 cycles (one start-up cycle, two
baseline cycles, then monitoring), with the fault stepped in at the start of cycle 4.
"""
import dataclasses

import numpy as np
import pytest
from ehas_bringup.analysis.run import condition_summary, condition_trend
from ehas_bringup.offline.simulator import build_stages, simulate
from ehas_control.monitoring.monitor import ERROR, OK, WARN, ConditionMonitor, demand_phase
from ehas_plant.physics.ageing import AgeingProfile, aged_piston_leakage, ageing_factors
from ehas_plant.physics.cylinder_plant import _CLA, _CLB, _CLC, _CVA, _FC, _FS
from ehas_plant.errors import ConfigError
from ehas_plant.rig.description import load_rig, rig_from_dict
from ehas_plant.rig.schema import merge
from ehas_plant.runtime.topics import parameters_to_raw, rig_to_parameters

CYCLES = 9
FAULT_CYCLE = 4
#: WARN must come within this many completed cycles of the fault, ERROR within one more
MAX_WARN_DELAY = 2
#: piston leakage c_lc stepped in at the fault [m^3/(s Pa)]: 3e-5 m^3/s at 1 MPa across the piston, the size
#: of the valve's own leakage at this rig's pressures (c_lA sqrt(P) ~ 1e-5 m^3/s)
PISTON_FAULT = 3e-11


def _rig(controller='osffpi', frequency=1.0, **ageing):
    base = load_rig('single_cylinder')
    raw = merge(base.raw, {'demand': {'frequency': frequency, 'cycles': CYCLES}, 'controller': {'type': controller}})
    if ageing:
        raw = merge(raw, {'rig': {'ageing': ageing}})
    return rig_from_dict(raw)


def _monitored(rig):
    return [s for s in simulate(rig, monitor=ConditionMonitor()).meta['condition'] if s.state == 'monitor']


def _escalation(statuses):
    """Levels per cycle and the first WARN cycle, asserting OK before the fault, WARN within the bound,
    then ERROR one cycle later at most (OK -> WARN -> ERROR, one step per cycle)."""
    levels = {s.cycle: s.level for s in statuses}
    assert all(levels[c] == OK for c in levels if c < FAULT_CYCLE)
    warn = min(c for c, lv in levels.items() if lv >= WARN)
    err = min(c for c, lv in levels.items() if lv == ERROR)
    assert FAULT_CYCLE <= warn <= FAULT_CYCLE + MAX_WARN_DELAY - 1
    assert warn < err <= warn + 1, 'OK -> WARN -> ERROR, one step per cycle'
    return levels, warn


@pytest.fixture(scope='module')
def healthy():
    return _monitored(_rig())


@pytest.fixture(scope='module')
def leakage_fault():
    return _monitored(_rig(fault_time=float(FAULT_CYCLE), fault_leakage_factor=10.0))


@pytest.fixture(scope='module')
def piston_fault():
    return _monitored(_rig(fault_time=float(FAULT_CYCLE), fault_piston_leakage=PISTON_FAULT))


def test_existing_rig_is_healthy_and_section_validates():
    rig = load_rig('single_cylinder')
    assert rig.actuators[0].ageing.healthy
    with pytest.raises(ConfigError, match='rig.ageing'):
        _rig(fault_leakage_factor=-1.0)
    with pytest.raises(ConfigError, match='unknown'):
        _rig(leak_rate=0.1)
    with pytest.raises(ConfigError, match='fault_piston_leakage'):
        _rig(fault_piston_leakage=-1e-11)
    assert rig.actuators[0].plant.cylinder.piston_leakage_coefficient == 0.0, 'Ch. 2/3 neglect c_lc'
    assert not AgeingProfile(fault_piston_leakage=1e-11).healthy
    assert not AgeingProfile(piston_leakage_rate=1e-12).healthy


def test_ageing_survives_the_ros_parameter_round_trip():
    """The plant node rebuilds the rig from its parameters: the profile must arrive intact."""
    rig = _rig(fault_time=4.0, fault_leakage_factor=10.0, friction_rate=0.01, piston_leakage_rate=2.5e-12,
               fault_piston_leakage=3e-11)
    back = rig_from_dict(parameters_to_raw(rig_to_parameters(rig.raw)))
    assert back.actuators[0].ageing == rig.actuators[0].ageing


def test_plant_parameters_follow_the_profile():
    prof = AgeingProfile(leakage_rate=0.1, fault_time=2.0, fault_friction_factor=3.0, fault_valve_factor=0.5)
    assert ageing_factors(prof, 1.0) == pytest.approx((1.1, 1.0, 1.0))
    assert ageing_factors(prof, 2.0) == pytest.approx((1.2, 3.0, 0.5))
    rig = dataclasses.replace(_rig(), actuators=(dataclasses.replace(_rig().actuators[0], ageing=prof),))
    plant = build_stages(rig).plant
    base = plant.baseline.copy()
    for _ in range(2100):
        plant.advance(0.0, rig.timing.tick)
    t = plant.time - rig.timing.tick   # the last tick's start: parameters held over it
    assert plant.params[_CLA] == pytest.approx(base[_CLA] * (1 + 0.1 * t), rel=1e-12)
    assert plant.params[_CLB] == pytest.approx(base[_CLB] * (1 + 0.1 * t), rel=1e-12)
    assert plant.params[_FC] == pytest.approx(3 * base[_FC]) and plant.params[_FS] == pytest.approx(3 * base[_FS])
    assert plant.params[_CVA] == pytest.approx(0.5 * base[_CVA])
    assert plant.params[_CLC] == base[_CLC] == 0.0, 'no piston ageing in this profile'
    plant.reset()
    assert np.array_equal(plant.params, base)


def test_piston_leakage_ages_by_absolute_terms():
    """c_lc(t) = max(0, c_lc0 + rate t + fault from fault_time on), written into the plant's vector each tick."""
    prof = AgeingProfile(piston_leakage_rate=1e-12, fault_time=2.0, fault_piston_leakage=2e-11)
    assert aged_piston_leakage(prof, 0.0, 1.0) == pytest.approx(1e-12)
    assert aged_piston_leakage(prof, 0.0, 2.0) == pytest.approx(2.2e-11)
    assert aged_piston_leakage(prof, 5e-12, 1.0) == pytest.approx(6e-12)
    assert aged_piston_leakage(AgeingProfile(piston_leakage_rate=-1e-12), 3e-12, 10.0) == 0.0, 'kept >= 0'
    rig = dataclasses.replace(_rig(), actuators=(dataclasses.replace(_rig().actuators[0], ageing=prof),))
    plant = build_stages(rig).plant
    base = plant.baseline.copy()
    for _ in range(2100):
        plant.advance(0.0, rig.timing.tick)
    t = plant.time - rig.timing.tick
    assert plant.params[_CLC] == pytest.approx(1e-12 * t + 2e-11, rel=1e-12)
    assert plant.params[_CLA] == base[_CLA] and plant.params[_CVA] == base[_CVA], 'the other terms stay healthy'
    plant.reset()
    assert np.array_equal(plant.params, base)


def test_demand_phase():
    a, f = 0.02, 1.0
    for t in (0.0, 0.1, 0.25, 0.5, 0.74, 0.99):
        th = 2 * np.pi * f * t
        d = (a * (1 - np.cos(th)), a * 2 * np.pi * f * np.sin(th), 0.0, 0.0)
        assert demand_phase(d, a, f) == pytest.approx(t, abs=1e-9)


def test_healthy_run_raises_nothing(healthy):
    assert len(healthy) == CYCLES - 3
    assert all(s.level == OK and not s.likely_cause for s in healthy), [(s.cycle, s.score) for s in healthy]
    assert max(s.score for s in healthy) < 0.2 * ConditionMonitor().warn


def test_leakage_step_is_flagged_within_bound(leakage_fault):
    levels, warn = _escalation(leakage_fault)
    assert levels[CYCLES - 1] == ERROR
    first_warn = next(s for s in leakage_fault if s.cycle == warn)
    assert first_warn.transition
    assert 'leakage' in first_warn.likely_cause and 'valve wear' in first_warn.likely_cause
    assert all('leakage' in s.likely_cause for s in leakage_fault if s.level)


def test_piston_leakage_step_is_flagged_and_named_piston_clearance(piston_fault):
    """A cross-port leak needs a steady bias flow: a same-sign offset of v_b over the whole cycle."""
    print(f'\nc_lc +{PISTON_FAULT:g} m^3/(s Pa) at cycle {FAULT_CYCLE} (cycle:score/offset share level): ' + ', '.join(
        f'{s.cycle}:{s.score:.3f}/{s.offset_share:.2f} {s.level_name}' for s in piston_fault))
    levels, warn = _escalation(piston_fault)
    flagged = [s for s in piston_fault if s.level]
    assert all('piston clearance' in s.likely_cause and 'valve' not in s.likely_cause for s in flagged), \
        [s.likely_cause for s in flagged]
    assert all(s.offset_share >= ConditionMonitor().offset_threshold for s in flagged)


@pytest.mark.parametrize('size', [1e-11, 1e-10])
def test_piston_leakage_sizes_are_named_piston_clearance(size):
    """Smaller and larger c_lc steps: flagged within the bound and named piston clearance (scores printed, -s)."""
    st = _monitored(_rig(fault_time=float(FAULT_CYCLE), fault_piston_leakage=size))
    print(f'\nc_lc +{size:g} m^3/(s Pa) at cycle {FAULT_CYCLE}: ' + ', '.join(
        f'{s.cycle}:{s.score:.3f}/{s.offset_share:.2f} {s.level_name}' for s in st))
    flagged = [s for s in st if s.level]
    assert flagged and FAULT_CYCLE <= flagged[0].cycle <= FAULT_CYCLE + MAX_WARN_DELAY - 1
    assert all('piston clearance' in s.likely_cause for s in flagged), [s.likely_cause for s in flagged]


def test_valve_faults_are_not_called_piston_clearance(leakage_fault):
    """Valve leakage growth changes sign with the motion: little of its deviation is a cycle-mean offset."""
    flagged = [s for s in leakage_fault if s.level]
    assert flagged and all(s.offset_share < ConditionMonitor().offset_threshold for s in flagged)
    assert not any('piston' in s.likely_cause for s in flagged)


def test_valve_coefficient_loss_is_not_called_leakage():
    st = _monitored(_rig(fault_time=float(FAULT_CYCLE), fault_valve_factor=0.7))
    flagged = [s for s in st if s.level]
    assert flagged and flagged[0].cycle <= FAULT_CYCLE + MAX_WARN_DELAY - 1
    assert all('valve coefficient' in s.likely_cause for s in flagged), [s.likely_cause for s in flagged]


@pytest.mark.parametrize('fault', [{'fault_leakage_factor': 10.0}, {'fault_piston_leakage': PISTON_FAULT}])
def test_replay_of_recorded_columns_gives_the_same_verdicts(fault):
    """analyze's trend (from the command columns, feedforward pressure estimates included) equals the
    in-loop monitor's."""
    rig = _rig(fault_time=float(FAULT_CYCLE), **fault)
    run = simulate(rig, monitor=ConditionMonitor())
    replay = condition_trend(run)
    assert [(s.cycle, s.level, s.likely_cause) for s in replay] == \
        [(s.cycle, s.level, s.likely_cause) for s in run.meta['condition']]
    assert [s.score for s in replay] == pytest.approx([s.score for s in run.meta['condition']], rel=1e-9, abs=1e-12)
    assert [s.pressure_difference for s in replay] == [s.pressure_difference for s in run.meta['condition']]
    assert condition_summary(replay)['worst_level'] == 'ERROR'



def test_steady_offsets_are_told_apart_by_the_sign_of_the_feedforward_pressures():
    """At 0.5 Hz a tenfold valve leakage also shows as a steady offset of v_b, but of the sign opposite to a
    cross-port leak's: the cap/rod pressure difference P_cf - P_rf of the OSFF model (negative on this rig all
    cycle) says which. Both deviations are offset-dominated, so the sign is what decides."""
    mon = ConditionMonitor()
    at = float(FAULT_CYCLE) / 0.5
    valve = [s for s in _monitored(_rig(frequency=0.5, fault_time=at, fault_leakage_factor=10.0)) if s.level]
    piston = [s for s in _monitored(_rig(frequency=0.5, fault_time=at, fault_piston_leakage=PISTON_FAULT)) if s.level]
    assert valve and piston
    assert all(s.offset_share >= mon.offset_threshold for s in valve + piston)
    assert all(s.pressure_difference < -mon.sign_pressure for s in valve + piston)
    assert all(s.likely_cause.startswith('leakage growth') for s in valve), [s.likely_cause for s in valve]
    assert all(s.likely_cause.startswith('piston clearance:') for s in piston), [s.likely_cause for s in piston]


def test_without_feedforward_pressures_a_steady_offset_is_named_ambiguously():
    """PI computes no P_cf, P_rf: a piston leak is flagged but not told from valve leakage."""
    flagged = [s for s in _monitored(_rig('pi', fault_time=float(FAULT_CYCLE), fault_piston_leakage=PISTON_FAULT))
               if s.level]
    assert flagged and all(s.pressure_difference == 0.0 for s in flagged)
    assert all(s.likely_cause.startswith('piston clearance or valve leakage') for s in flagged)


def test_condition_table_reports_each_fault(capsys):
    """`ehas condition` rows: the healthy control is never flagged, a fault is, with its WARN cycle and cause."""
    from ehas_bringup.reports.condition import condition_table
    res = condition_table('single_cylinder', ('osffpi',), (1.0,),
                          {'healthy': {}, 'piston': {'fault_piston_leakage': PISTON_FAULT}}, progress=False)
    healthy, piston = res['rows']
    assert healthy['first_warn_cycle'] is None and healthy['worst_level'] == 'OK'
    assert FAULT_CYCLE <= piston['first_warn_cycle'] <= FAULT_CYCLE + MAX_WARN_DELAY - 1
    assert piston['worst_level'] == 'ERROR' and piston['last']['likely_cause'].startswith('piston clearance:')
    assert '| OSFFPI 1 Hz | - (' in res['text'] and 'ERROR piston clearance' in res['text']
