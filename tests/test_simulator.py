"""Offline simulator: determinism, tick sequence, and the must-show claims of issue 2."""
import numpy as np
import pytest
from ehas_bringup.analysis.run_data import COLUMNS, evaluate
from ehas_bringup.offline.simulator import simulate
from ehas_plant.rig.description import load_rig

RIG = load_rig('single_cylinder')


def _iae(controller, freq):
    return evaluate(simulate(RIG.with_options(controller=controller, frequency=freq, cycles=3)))['indices']['IAE']


def test_simulation_is_deterministic():
    """Two runs of the same rig, controller and demand are identical sample for sample."""
    rig = RIG.with_options(controller='osffpi', frequency=2.0, cycles=1)
    a, b = simulate(rig), simulate(rig)
    for c in COLUMNS:
        assert np.array_equal(a[c], b[c]), c


def test_tick_sequence_and_run_length():
    """n cycles at f Hz give n/(f dt) ticks at t_k = k dt, the demand sampled at t_k."""
    rig = RIG.with_options(frequency=2.0, cycles=1.5)
    run = simulate(rig)
    assert len(run) == 750
    assert run['t'][0] == 0.0 and run['t'][1] == pytest.approx(1e-3)
    a, w = rig.demand.amplitude, 2 * np.pi * 2.0
    assert np.allclose(run['yd'], a * (1 - np.cos(w * run['t'])), atol=1e-15)
    # the error the controller sees is demand minus the measured (A/D) position
    assert np.allclose(run['error'], run['yd'] - run['y'], atol=1e-15)


@pytest.mark.parametrize('freq', [0.5, 1.0, 2.0, 3.0, 4.0])
def test_osffpi_beats_pi_and_not_above_cffpi(freq):
    """Issue 2: OSFFPI IAE below PI IAE from 0.5 to 4 Hz, and not above CFFPI."""
    osff, pi, cff = _iae('osffpi', freq), _iae('pi', freq), _iae('cffpi', freq)
    assert osff < pi
    assert osff <= cff


def test_fixed_displacement_pump_power():
    """FD mode draws Q_p0 at the relief setting: about 10.6 kW (thesis Fig. 3.17a), saving ~0."""
    res = evaluate(simulate(RIG.with_options(pump_mode='fd', frequency=1.0, cycles=3)))
    assert res['pump_power_w'] == pytest.approx(10.6e3, rel=0.02)
    assert abs(res['power_saved_w']) < 0.03 * res['fd_power_w']


def test_power_saved_at_one_hz():
    """VD pump at 1 Hz saves 8-10 kW against FD (thesis: about 9 kW, Fig. 3.17b)."""
    res = evaluate(simulate(RIG.with_options(controller='osffpi', frequency=1.0, cycles=3)))
    assert 8e3 <= res['power_saved_w'] <= 10e3


def test_power_saved_falls_with_frequency():
    """The saving falls as the frequency (and the flow demand) rises (thesis sec. 3.10)."""
    saved = [evaluate(simulate(RIG.with_options(controller='osffpi', frequency=f, cycles=2)))['power_saved_w']
             for f in (0.5, 2.0, 5.0)]
    assert saved[0] > saved[1] > saved[2]
