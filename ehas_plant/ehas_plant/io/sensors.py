"""Analog sensors of the rig: LVDT, pump pressure transducer and flowmeter (thesis sec. 2.2).

Each maps a physical quantity to the voltage the cRIO's A/D sees. Noise [A] is
white and drawn from one seeded generator in a fixed order (LVDT, pressure,
flow) per sample, so the same seed gives the same run in the graph and offline.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..rig.params import SensorParams

__all__ = ['SensorVoltages', 'SensorBank', 'lvdt_voltage', 'lvdt_position']

FULL_SCALE = 10.0  # V: transducer and flowmeter output at full range (0-10 V analog outputs) [A]


class SensorVoltages(NamedTuple):
    """Analog sensor voltages at one sample [V]."""

    lvdt: float
    pump_pressure: float
    pump_flow: float


def lvdt_voltage(position: float, s: SensorParams) -> float:
    """LVDT output: linear from lvdt_voltage_min at 0 to lvdt_voltage_max at lvdt_range [V]."""
    return s.lvdt_voltage_min + (s.lvdt_voltage_max - s.lvdt_voltage_min) * position / s.lvdt_range


def lvdt_position(voltage: float, s: SensorParams) -> float:
    """Inverse of :func:`lvdt_voltage`: the I/O module's scaling to metres."""
    return (voltage - s.lvdt_voltage_min) * s.lvdt_range / (s.lvdt_voltage_max - s.lvdt_voltage_min)


class SensorBank:
    """The rig's three analog sensors with their seeded noise.

    The normals are drawn ``NOISE_BLOCK`` samples at a time (``standard_normal((NOISE_BLOCK, 3))`` gives the
    same numbers, in the same order, as that many calls of ``standard_normal(3)``: numpy's Generator keeps
    no state between normals; ``tests/test_sensors_noise.py``), so a sample costs no generator call.
    ``stagger``: the first block is that many samples shorter, so that the banks of a rig refill at different
    ticks (a draw and its ``tolist`` cost ~0.2-0.4 ms per bank; twelve at once were a 5 ms stall of the
    quadruped's realtime plant every 1024 ticks); the numbers are the same."""

    #: samples of noise drawn per generator call
    NOISE_BLOCK = 1024

    def __init__(self, params: SensorParams, seed_offset: int = 0, stagger: int = 0) -> None:
        self.params = params
        self._seed = params.noise_seed + seed_offset
        self._first_block = self.NOISE_BLOCK - stagger % self.NOISE_BLOCK
        self.reset()

    def reset(self) -> None:
        """Restart the noise sequence from the seed."""
        self._rng = np.random.default_rng(self._seed)
        self._block: list[float] = []      # flat: floats are not tracked by the garbage collector (a list per
        self._next = 0                     # sample was: 12 banks x 1024 lists in the young generations, ~1.5 ms
        self._size = self._first_block     # collections every second in the quadruped's loop)

    def noise(self) -> list[float]:
        """The next sample's three standard normals (LVDT, pressure, flow)."""
        if self._next >= len(self._block):
            self._block = self._rng.standard_normal((self._size, 3)).ravel().tolist()
            self._size = self.NOISE_BLOCK
            self._next = 0
        j = self._next
        self._next = j + 3
        return self._block[j:j + 3]

    def sample(self, position: float, pump_pressure: float, pump_flow: float) -> SensorVoltages:
        """Voltages for the true position [m], pump pressure [Pa] and pump flow [m^3/s]."""
        s = self.params
        n = self.noise()
        return SensorVoltages(
            lvdt_voltage(position + s.lvdt_noise * n[0], s),
            FULL_SCALE * (pump_pressure + s.pressure_noise * n[1]) / s.pressure_range,
            FULL_SCALE * (pump_flow + s.flow_noise * n[2]) / s.flow_range,
        )


class RigSensors:
    """Every analog sensor of a rig: one LVDT per actuator, the pump's pressure transducer and flowmeter.

    Actuator i's :class:`SensorBank` (seed offset i) gives its LVDT voltage; the pump channels come
    from actuator 0's bank (the rig has one pump). The voltages are in the order of
    ``topics.sensor_channels`` (LVDTs, then pump pressure, pump flow). The plant node and the
    offline simulator both use it, so both draw the same noise in the same order.
    """

    def __init__(self, actuators) -> None:
        n = len(actuators)
        self.banks = [SensorBank(a.sensors, seed_offset=i, stagger=i * SensorBank.NOISE_BLOCK // max(n, 1))
                      for i, a in enumerate(actuators)]

    def reset(self) -> None:
        for b in self.banks:
            b.reset()

    def sample(self, position, pump_pressure: float, pump_flow: float) -> list[float]:
        """Voltages for the true positions [m] (one per actuator), pump pressure [Pa] and flow [m^3/s]."""
        banks = self.banks
        first = banks[0].sample(float(position[0]), pump_pressure, pump_flow)
        out = [first.lvdt]
        for i in range(1, len(banks)):       # the other banks' pump noise is drawn (and not used) as ever
            bank = banks[i]
            out.append(lvdt_voltage(float(position[i]) + bank.params.lvdt_noise * bank.noise()[0], bank.params))
        out.append(first.pump_pressure)
        out.append(first.pump_flow)
        return out
