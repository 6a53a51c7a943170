"""The sensors' block-drawn noise and the rig I/O's one-pass measurement give the numbers of the
per-sample forms they replaced, value for value (the graph and ``ehas sim`` both use them)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from ehas_plant.errors import SimulationError
from ehas_plant.io.crio import IOModule, RigIO
from ehas_plant.rig.description import load_rig
from ehas_plant.io.sensors import FULL_SCALE, RigSensors, SensorBank, SensorVoltages, lvdt_voltage


def _reference_sample(rng, s, position, pp, qp):
    n = rng.standard_normal(3)
    return SensorVoltages(lvdt_voltage(position + s.lvdt_noise * float(n[0]), s),
                          FULL_SCALE * (pp + s.pressure_noise * float(n[1])) / s.pressure_range,
                          FULL_SCALE * (qp + s.flow_noise * float(n[2])) / s.flow_range)


@pytest.fixture(scope='module')
def bank_rig():
    return load_rig('bench_bank').with_overrides({'bank.valves': 3})


def test_block_noise_is_the_per_sample_sequence_across_blocks_and_resets(bank_rig):
    s = bank_rig.actuators[1].sensors
    bank = SensorBank(s, seed_offset=1)
    rng = np.random.default_rng(s.noise_seed + 1)
    for k in range(2 * SensorBank.NOISE_BLOCK + 7):
        y, pp, qp = 0.01 * math.sin(k), 4e6 + k, 1e-4
        assert bank.sample(y, pp, qp) == _reference_sample(rng, s, y, pp, qp)
    bank.reset()
    rng = np.random.default_rng(s.noise_seed + 1)
    assert bank.sample(0.0, 0.0, 0.0) == _reference_sample(rng, s, 0.0, 0.0, 0.0)


@pytest.mark.parametrize('stagger', [1, 341, SensorBank.NOISE_BLOCK - 1])
def test_a_staggered_bank_draws_the_same_sequence(bank_rig, stagger):
    s = bank_rig.actuators[0].sensors
    bank = SensorBank(s, seed_offset=0, stagger=stagger)
    rng = np.random.default_rng(s.noise_seed)
    for k in range(2 * SensorBank.NOISE_BLOCK + 7):
        assert bank.sample(0.01, 4e6 + k, 1e-4) == _reference_sample(rng, s, 0.01, 4e6 + k, 1e-4)
    bank.reset()
    rng = np.random.default_rng(s.noise_seed)
    assert bank.sample(0.0, 0.0, 0.0) == _reference_sample(rng, s, 0.0, 0.0, 0.0)


def test_rig_sensors_match_one_bank_per_actuator(bank_rig):
    """Across several noise blocks, and with the banks refilling at different ticks (staggered first blocks:
    twelve refills in one tick stalled the quadruped's realtime plant for ~5 ms)."""
    acts = bank_rig.actuators
    rig_sensors = RigSensors(acts)
    firsts = [b._first_block for b in rig_sensors.banks]
    assert len(set(firsts)) == len(acts) and firsts[0] == SensorBank.NOISE_BLOCK
    rngs = [np.random.default_rng(a.sensors.noise_seed + i) for i, a in enumerate(acts)]
    for k in range(2 * SensorBank.NOISE_BLOCK + 7):
        pos = [0.001 * (k + i) for i in range(len(acts))]
        got = rig_sensors.sample(pos, 5e6, 2e-4)
        ref = [_reference_sample(r, a.sensors, p, 5e6, 2e-4) for r, a, p in zip(rngs, acts, pos)]
        assert got == [v.lvdt for v in ref] + [ref[0].pump_pressure, ref[0].pump_flow]


def test_rig_io_measures_as_its_modules_and_names_a_bad_channel(bank_rig):
    acts = bank_rig.actuators
    rig_io = RigIO(bank_rig.io, acts)
    mods = [IOModule(bank_rig.io, a.sensors, a.plant.valve.max_voltage) for a in acts]
    rng = np.random.default_rng(3)
    for _ in range(200):
        volts = list(rng.uniform(-11.0, 11.0, len(acts) + 2))
        ms = [m.measure(SensorVoltages(volts[i], volts[-2], volts[-1])) for i, m in enumerate(mods)]
        assert rig_io.measure(volts) == [m.position for m in ms] + [ms[-1].pump_pressure, ms[-1].pump_flow]
    for bad, name in ((1, 'lvdt'), (-2, 'pump_pressure'), (-1, 'pump_flow')):
        volts = [1.0] * (len(acts) + 2)
        volts[bad] = float('nan')
        with pytest.raises(SimulationError, match=f"sensor voltage '{name}' is nan"):
            rig_io.measure(volts)
