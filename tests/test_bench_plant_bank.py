"""The bench plant of several independent actuators steps them in one compiled call (``advance_bank``) with
the numbers of one ``CylinderPlant.advance`` each, bit for bit; after a reset, with a NaN coil and with
ageing it behaves as the per-actuator loop."""
from __future__ import annotations

import numpy as np
import pytest

from ehas_plant.physics.cylinder_plant import CylinderPlant
from ehas_plant.errors import SimulationError
from ehas_plant.physics.plant import BenchPlant
from ehas_plant.rig.description import load_rig


@pytest.fixture(scope='module')
def rig():
    return load_rig('bench_bank').with_overrides({'bank.valves': 3})


def _singles(rig):
    return [CylinderPlant(a.plant, a.effects, pump_mode=rig.pump_mode, substep=rig.timing.plant_substep,
                          ageing=a.ageing) for a in rig.actuators]


def test_one_call_gives_each_actuators_own_numbers(rig):
    plant, singles = BenchPlant(rig), _singles(rig)
    assert plant._rows is not None
    dt = rig.timing.tick
    rng = np.random.default_rng(0)
    for k in range(400):
        coil = list(rng.uniform(-2.0, 2.0, 3) * np.sin(0.01 * k))
        plant.advance(coil, dt)
        for a, u in zip(singles, coil):
            a.advance(u, dt)
        if k in (150, 151):
            plant.reset() if k == 150 else plant.actuators[1].reset()
            for a in singles if k == 150 else singles[1:2]:
                a.reset()
    for a, b in zip(plant.actuators, singles):
        assert np.array_equal(a.x, b.x) and np.array_equal(a.aux, b.aux) and a.time == b.time
    out = plant.outputs()
    assert np.array_equal(out.position, [b.x[0] for b in singles])


def test_a_nan_coil_is_the_actuators_own_error(rig):
    plant = BenchPlant(rig)
    with pytest.raises(SimulationError, match='coil voltage is nan'):
        plant.advance([0.1, float('nan'), 0.2], rig.timing.tick)
    with pytest.raises(ValueError, match='not a whole number of plant substeps'):
        plant.advance([0.0, 0.0, 0.0], 1.5e-5)


def test_ageing_steps_each_actuator_alone(rig):
    aged = rig.with_overrides({'rig.ageing.fault_leakage_factor': 10})
    plant = BenchPlant(aged)
    if all(a.ageing is None for a in plant.actuators):
        pytest.skip('this override leaves no actuator ageing')
    assert plant._rows is None
