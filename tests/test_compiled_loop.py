"""The compiled offline loop (issue 9) equals the Python loop bit for bit, column by column.

``simulate(rig)`` runs :mod:`ehas_bringup.offline.compiled_loop`; ``simulate(rig, compiled=False)`` the Python
tick loop that the lockstep graph equals (tests/test_graph_lockstep.py). Compared by the bytes of every
column (so -0.0 against +0.0 or one ulp anywhere fails). The stage kernels the loop uses beside the
controllers' own (A/D quantisation, the demand table, the pre-drawn noise) are checked against the
Python functions they stand for, and the refactored feedback kernel against the plain-Python law it
replaced.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from ehas_bringup.offline import compiled_loop as cl
from ehas_bringup.analysis.run_data import COLUMNS
from ehas_bringup.offline.simulator import simulate
from ehas_control.laws.feedback import pid_kernel
from ehas_kinematics.plans.demand import SinusoidDemand
from ehas_plant.errors import SimulationError
from ehas_plant.io.crio import quantize
from ehas_plant.physics.jit import compiled_law
from ehas_plant.rig.description import load_rig

BENCH = load_rig('single_cylinder')


def _same(a, b) -> list[str]:
    """Columns whose bytes differ (or that one run lacks)."""
    assert list(a.columns) == list(b.columns)
    return [c for c in a.columns if a[c].tobytes() != b[c].tobytes()]


@pytest.mark.parametrize('controller', ['pi', 'pid', 'cffpi', 'osffpi', 'osffpid'])
@pytest.mark.parametrize('freq', [1.0, 4.0])
def test_bench_every_column_equals_the_python_loop(controller, freq):
    """Every column of every controller type on the bench, 2 cycles (the 4 Hz run, K_P 3000, saturates the valve)."""
    rig = BENCH.with_overrides({'controller.gains.kd': 0.5}).with_options(
        controller=controller, frequency=freq, cycles=2, kp=3000.0 if freq == 4.0 else None)
    assert rig.demand.frequency == freq
    ref, got = simulate(rig, compiled=False), simulate(rig)
    assert got.meta['loop'] == 'compiled' and 'loop' not in ref.meta
    assert list(got.columns) == list(COLUMNS)
    assert _same(ref, got) == []
    if controller != 'pi':
        assert np.any(ref['v_f0'] != 0.0) or controller == 'pid'
    if freq == 4.0:
        assert np.any(np.abs(ref['voltage']) == BENCH.actuators[0].plant.valve.max_voltage), 'saturation exercised'


@pytest.mark.parametrize('options', [dict(pump_mode='fd'), dict(retraction_signs='thesis')])
def test_bench_variants_equal_the_python_loop(options):
    """The fixed-displacement pump and the thesis' retraction signs, OSFFPI and CFFPI."""
    for c in ('osffpi', 'cffpi'):
        rig = BENCH.with_options(controller=c, frequency=2.0, cycles=1, **options) if 'pump_mode' in options \
            else BENCH.with_overrides({'controller.retraction_signs': options['retraction_signs']}).with_options(
                controller=c, frequency=2.0, cycles=1)
        assert _same(simulate(rig, compiled=False), simulate(rig)) == [], (c, options)


def test_bench_with_ageing_equals_the_python_loop():
    """An aged rig (valve-wear fault mid-run): the per-tick parameter table equals CylinderPlant's own ageing."""
    rig = load_rig('single_cylinder_valve_wear').with_options(controller='osffpi', cycles=2)
    act = rig.actuators[0]
    assert not act.ageing.healthy
    ref, got = simulate(rig, compiled=False), simulate(rig)
    assert _same(ref, got) == []


def test_controller_state_is_left_as_the_python_loop_leaves_it():
    """After a run the loop's controller objects hold the state the Python loop would have left."""
    from ehas_bringup.offline.simulator import build_loop
    rig = BENCH.with_options(controller='cffpi', frequency=1.0, cycles=0.5)
    cols, _wall, lp = cl.run_columns(rig)
    ref = build_loop(rig)
    ctl = ref.controllers[0]
    for k in range(len(cols['t'])):
        ctl.update((cols['yd'][k], cols['yd1'][k], cols['yd2'][k], cols['yd3'][k]), cols['y'][k])
    got = lp.controllers[0]
    assert got.feedforward.state == ctl.feedforward.state
    assert (got.feedback.error, got.feedback.integral) == (ctl.feedback.error, ctl.feedback.integral)


@pytest.fixture(scope='module')
def leg():
    return load_rig('serial_leg')


@pytest.mark.parametrize('controller', ['pid', 'osffpid'])
def test_serial_leg_every_column_equals_the_python_loop(leg, controller):
    """The serial leg (coupled plant, IK demand, FK of the measured strokes, mechanism channels), one cycle."""
    rig = leg.with_options(controller=controller, cycles=1)
    ref, got = simulate(rig, compiled=False), simulate(rig)
    assert got.meta['loop'] == 'compiled'
    assert _same(ref, got) == []
    assert 'foot/x' in got.columns and 'true/x_f' in got.columns or len(got.columns) > 40


def test_quantize_kernel_equals_quantize():
    """A/D and D/A: ties to even, saturation both ways, -0 -> +0, huge inputs, over the 16-bit converter."""
    bits, rng_v = 16, 10.0
    lsb = 2.0 * rng_v / (1 << bits)
    top = float((1 << (bits - 1)) - 1)
    ties = (np.arange(-40, 40) + 0.5) * lsb
    rnd = np.random.default_rng(3).uniform(-11.0, 11.0, 20000)
    special = [0.0, -0.0, -1e-9, 1e-9, 1e30, -1e30, 10.0, -10.0, 9.99969482421875, -10.0 - lsb, top * lsb]
    for v in np.concatenate([ties, rnd, special]):
        want, got = quantize(float(v), bits, rng_v), cl.quantize_kernel(float(v), lsb, top)
        assert math.copysign(1.0, want) == math.copysign(1.0, got) and want == got, v


@pytest.mark.parametrize('freq', [0.1, 1.0, 2.7, 7.0])
def test_demand_table_equals_the_per_tick_sample(freq):
    """The vectorised bench demand is SinusoidDemand.sample at every tick, to the bit."""
    rig = BENCH.with_options(frequency=freq, cycles=3)
    n, dt = 20000, rig.timing.tick
    table = cl.bench_demand_table(rig, n, dt)
    ref = SinusoidDemand.from_settings(rig.demand).sample_array(np.array([k * dt for k in range(n)]))
    assert table.tobytes() == ref.tobytes()


def test_predrawn_noise_equals_the_sensor_banks_draws():
    """standard_normal((n, 3)) gives the numbers of n SensorBank samples (3 normals each, same order)."""
    from ehas_plant.io.sensors import SensorBank
    rig = load_rig('serial_leg')
    noise, _sens = cl._sensor_rows(rig, 500)
    for i, a in enumerate(rig.actuators):
        bank = SensorBank(a.sensors, seed_offset=i)
        draws = np.array([bank._rng.standard_normal(3) for _ in range(500)])
        assert draws.tobytes() == noise[i].tobytes()


def _pid_python(yd, y, error, integral, derivative, first, kp, ki, kd, dt, filtered, tau, clamp):
    """The feedback law as the Python classes computed it before the kernel (feedback.py, 3.1a,c; spec 3.5)."""
    e = yd - y
    integral = integral + e * dt
    if filtered and ki > 0.0:
        bound = clamp / ki
        integral = bound if integral > bound else (-bound if integral < -bound else integral)
    if first:
        d = 0.0
    elif filtered:
        d = (tau * derivative + e - error) / (tau + dt)
    else:
        d = (e - error) / dt
    return kp * e + ki * integral + kd * d, e, integral, d


def test_pid_kernel_equals_the_python_law():
    """The compiled kernel rounds exactly like Python (no contraction into fused multiply-adds)."""
    r = np.random.default_rng(11)
    for _ in range(5000):
        args = (r.normal(0, 0.02), r.normal(0, 0.02), r.normal(0, 0.01), r.normal(0, 0.01), r.normal(0, 5.0),
                bool(r.integers(2)), r.uniform(0, 500), r.uniform(0, 200), r.uniform(0, 2), 1e-3,
                bool(r.integers(2)), r.uniform(0, 0.01), r.uniform(0.01, 2.0))
        assert compiled_law(pid_kernel)(*args) == _pid_python(*args) == pid_kernel(*args), args


def test_finish_kernel_compiled_equals_interpreted():
    """The controllers run finish_kernel interpreted, the loop compiled: the same floats, signed zeros included."""
    from ehas_control.laws.controllers import finish_kernel
    r = np.random.default_rng(5)
    for _ in range(3000):
        parts = tuple(float(v) for v in r.normal(0, 8.0, 5))
        for negate in (False, True):
            a = compiled_law(finish_kernel)(*parts, negate, 10.0)
            b = finish_kernel(*parts, negate, 10.0)
            assert np.array(a).tobytes() == np.array(b).tobytes()
    assert np.signbit(compiled_law(finish_kernel)(0.0, 0.0, 0.0, 0.0, 0.0, True, 10.0)[2])


def test_non_finite_demand_stops_the_compiled_loop(monkeypatch):
    """A NaN controller input stops the loop at its tick with the SimulationError the Python loop raises."""
    rig = BENCH.with_options(controller='osffpi', cycles=0.2)
    good = cl.bench_demand_table

    def poisoned(r, n, dt):
        t = good(r, n, dt)
        t[17, 1] = float('nan')
        return t
    monkeypatch.setattr(cl, 'bench_demand_table', poisoned)
    with pytest.raises(SimulationError, match='tick 17'):
        simulate(rig)


def test_monitor_runs_on_the_python_loop():
    """With a condition monitor simulate() takes the Python loop (the compiled loop has no monitor)."""
    assert cl.compiled_support(BENCH, monitor=object()) is not None
    assert cl.compiled_support(BENCH) is None


@pytest.fixture(scope='module')
def bank():
    return load_rig('bench_bank').with_overrides({'bank.valves': 5}).with_options(controller='osffpi', cycles=0.3)


def test_bank_threads_give_the_numbers_of_one(bank):
    """The independent benches split over 1, 2, 3 and 5 threads: every column of every actuator the same bytes,
    and those of the Python loop; the objects end in the same state."""
    ref = simulate(bank, compiled=False)
    for threads in (1, 2, 3, 5):
        got = simulate(bank, threads=threads)
        assert got.meta['threads'] == threads
        assert _same(ref, got) == [], threads
    assert simulate(bank, threads=99).meta['threads'] == 5, 'at most one thread per actuator'
    assert cl.bench_groups(12, 2) == [(0, 6), (6, 12)] and cl.bench_groups(5, 2) == [(0, 2), (2, 5)]
    from ehas_bringup.offline.simulator import build_loop
    assert cl.loop_threads(build_loop(load_rig('serial_leg')), 4) == 1, 'a coupled plant runs in one'


_BENCH_AGEING, _SENSOR_ROWS = cl._bench_ageing, cl._sensor_rows


def _poison(monkeypatch, plant_tick=None, sensor=None):
    """A NaN mass of actuator 1 from ``plant_tick`` on (its ageing table), a NaN LVDT normal ``sensor`` = (i, k)."""
    good_ageing, good_rows = _BENCH_AGEING, _SENSOR_ROWS

    def ageing(plants, n, nsub):
        aged, age = good_ageing(plants, n, nsub)
        if plant_tick is None:
            return aged, age
        aged = np.zeros(len(plants), dtype=np.bool_)
        aged[1] = True
        age = np.repeat(np.array([p.params for p in plants])[:, None, :], n, axis=1)
        age[1, plant_tick:, 2] = float('nan')     # the moving mass
        return aged, age

    def rows(rig, n):
        noise, sens = good_rows(rig, n)
        if sensor is not None:
            noise[sensor[0], sensor[1], 0] = float('nan')
        return noise, sens
    monkeypatch.setattr(cl, '_bench_ageing', ageing)
    monkeypatch.setattr(cl, '_sensor_rows', rows)


@pytest.mark.parametrize('threads', [1, 2, 5])
def test_bank_threads_raise_the_first_failure_of_one_pass(monkeypatch, bank, threads):
    """Failures in two threads' actuators at one tick: the error a single pass meets first (sensing before the
    plant step, then actuator order), whatever the split."""
    _poison(monkeypatch, plant_tick=50)
    with pytest.raises(SimulationError, match=r'non-finite at t = 0\.051000 s \(actuator 1\)'):
        simulate(bank, threads=threads)
    _poison(monkeypatch, plant_tick=50, sensor=(4, 50))
    with pytest.raises(SimulationError, match='sensor voltage is not finite at tick 50'):
        simulate(bank, threads=threads)
    _poison(monkeypatch, plant_tick=50, sensor=(4, 51))
    with pytest.raises(SimulationError, match=r'\(actuator 1\)'):
        simulate(bank, threads=threads)
