"""Sensors, cRIO I/O module and the thesis indices (3.17a-e)."""
import math

import numpy as np
import pytest
from ehas_bringup.analysis.indices import power_saved, tracking_indices
from ehas_plant.io.crio import IOModule, quantize
from ehas_plant.io.latency import LatencyWindow
from ehas_plant.rig.description import load_rig
from ehas_plant.io.sensors import SensorBank, lvdt_position, lvdt_voltage

RIG = load_rig('single_cylinder')
ACT = RIG.actuators[0]


def test_quantize_lsb_and_saturation():
    """16-bit +-10 V converter: LSB 20/65536 V, nearest code, saturating at the code range."""
    lsb = 20.0 / 65536
    assert quantize(0.0, 16, 10.0) == 0.0
    assert quantize(lsb * 0.49, 16, 10.0) == 0.0
    assert quantize(lsb * 0.51, 16, 10.0) == pytest.approx(lsb)
    assert quantize(12.0, 16, 10.0) == pytest.approx(32767 * lsb)
    assert quantize(-12.0, 16, 10.0) == pytest.approx(-10.0)


def test_lvdt_scaling_round_trip_and_resolution():
    """LVDT 0.5-10 V over 0-200 mm; after the 16-bit A/D the position resolution is ~6.4 um (A14)."""
    s = ACT.sensors
    assert lvdt_voltage(0.0, s) == pytest.approx(0.5)
    assert lvdt_voltage(0.2, s) == pytest.approx(10.0)
    assert lvdt_position(lvdt_voltage(0.0123, s), s) == pytest.approx(0.0123)
    step = lvdt_position(quantize(5.0 + 20 / 65536, 16, 10), s) - lvdt_position(quantize(5.0, 16, 10), s)
    assert step == pytest.approx(6.43e-6, rel=0.01)


def test_sensor_noise_is_seeded_and_repeatable():
    """The same seed gives the same noise sequence; noise has the configured rms."""
    a, b = SensorBank(ACT.sensors), SensorBank(ACT.sensors)
    xa = [a.sample(0.01, 1e7, 1e-4) for _ in range(2000)]
    xb = [b.sample(0.01, 1e7, 1e-4) for _ in range(2000)]
    assert xa == xb
    y = np.array([lvdt_position(v.lvdt, ACT.sensors) for v in xa])
    assert np.std(y) == pytest.approx(ACT.sensors.lvdt_noise, rel=0.1)
    a.reset()
    assert a.sample(0.01, 1e7, 1e-4) == xa[0]


def test_io_output_clamps_and_nan_is_safe():
    """Commands clamp to +-V_max, pass the D/A, and a NaN command gives 0 V."""
    io = IOModule(RIG.io, ACT.sensors, 10.0)
    assert io.output(25.0) == pytest.approx(10.0, abs=1e-3) and io.saturated
    assert io.output(-25.0) == pytest.approx(-10.0) and io.saturated
    assert io.output(1.23456) == pytest.approx(1.23456, abs=20 / 65536)
    assert io.output(float('nan')) == 0.0


def test_io_watchdog_trips_after_configured_ticks():
    """Without commands the coil holds until watchdog_ticks have passed, then goes to 0 V."""
    io = IOModule(RIG.io, ACT.sensors, 10.0)
    io.output(3.0)
    results = [io.missed_command() for _ in range(RIG.io.watchdog_ticks)]
    assert all(r is None for r in results[:-1]) and results[-1] == 0.0 and io.watchdog_tripped
    io.output(1.0)
    assert not io.watchdog_tripped


def test_io_rejects_nan_sensor_voltage():
    """A NaN analog input raises a SimulationError naming the channel."""
    from ehas_plant.errors import SimulationError
    from ehas_plant.io.sensors import SensorVoltages
    io = IOModule(RIG.io, ACT.sensors, 10.0)
    with pytest.raises(SimulationError, match='lvdt'):
        io.measure(SensorVoltages(math.nan, 1.0, 1.0))


def test_tracking_indices_on_known_signals():
    """IAE, ISCE, IADE, IADCE (3.17a-d) of hand-computable signals."""
    dt, a, vmax = 1e-3, 0.02, 10.0
    n = 3000
    e = np.full(n, 0.002)           # constant 2 mm error: IAE = 0.1, IADE = 0
    v = np.full(n, 5.0)             # constant 5 V: ISCE = 0.25, IADCE = 0
    r = tracking_indices(e, v, dt, a, vmax)
    assert r['IAE'] == pytest.approx(0.1) and r['ISCE'] == pytest.approx(0.25)
    assert r['IADE'] == 0.0 and r['IADCE'] == 0.0
    e2 = np.where(np.arange(n) % 2 == 0, 0.001, -0.001)   # +-1 mm alternating: TV = (n-1) * 2 mm
    v2 = np.where(np.arange(n) % 2 == 0, 1.0, -1.0)
    r2 = tracking_indices(e2, v2, dt, a, vmax)
    assert r2['IADE'] == pytest.approx((n - 1) * 0.002 / a)
    assert r2['IADCE'] == pytest.approx((n - 1) * 2.0 / vmax)
    with pytest.raises(ValueError):
        tracking_indices(e[:10], v[:11], dt, a, vmax)


def test_power_saved_reference():
    """FD reference Q_p0 P_rv = 8.3e-4 * 12.8e6 = 10.6 kW; saving = reference - mean(Q P) (3.17e)."""
    r = power_saved(np.full(10, 10e6), np.full(10, 1e-4), 8.3e-4, 12.8e6)
    assert r['fd_power_w'] == pytest.approx(10624.0)
    assert r['power_saved_w'] == pytest.approx(10624.0 - 1000.0)


def test_the_latency_window_keeps_the_newest_and_summarises_at_the_nearest_ranks():
    """The I/O module's latency ring: empty gives None; p50, p99 and max are the sorted window's values at
    round((n - 1) q); once full only the newest ``size`` latencies count, and the ring itself is not reordered."""
    w = LatencyWindow(200)
    assert w.summary() is None
    rng = np.random.default_rng(3)
    values = rng.exponential(1e-4, 537)
    for i, v in enumerate(values):
        w.add(float(v))
        if i in (0, 1, 99, 199, 536):
            window = np.sort(values[max(0, i + 1 - 200):i + 1])
            n = window.size
            want = (window[int(0.5 * (n - 1) + 0.5)], window[int(0.99 * (n - 1) + 0.5)], window[-1])
            assert w.summary() == tuple(float(x) for x in want), i
    assert sorted(w.ring) == sorted(values[-200:])
    assert w.summary() == w.summary()

