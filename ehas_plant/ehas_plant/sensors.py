"""Analog sensors of the rig: LVDT, pump pressure transducer and flowmeter (thesis sec. 2.2).

Each maps a physical quantity to the voltage the cRIO's A/D sees. Noise [A] is
white and drawn from one seeded generator in a fixed order (LVDT, pressure,
flow) per sample, so the same seed gives the same run in the graph and offline.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .params import SensorParams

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
    """The rig's three analog sensors with their seeded noise."""

    def __init__(self, params: SensorParams, seed_offset: int = 0) -> None:
        self.params = params
        self._seed = params.noise_seed + seed_offset
        self.reset()

    def reset(self) -> None:
        """Restart the noise sequence from the seed."""
        self._rng = np.random.default_rng(self._seed)

    def sample(self, position: float, pump_pressure: float, pump_flow: float) -> SensorVoltages:
        """Voltages for the true position [m], pump pressure [Pa] and pump flow [m^3/s]."""
        s = self.params
        n = self._rng.standard_normal(3)
        return SensorVoltages(
            lvdt_voltage(position + s.lvdt_noise * float(n[0]), s),
            FULL_SCALE * (pump_pressure + s.pressure_noise * float(n[1])) / s.pressure_range,
            FULL_SCALE * (pump_flow + s.flow_noise * float(n[2])) / s.flow_range,
        )


class RigSensors:
    """Every analog sensor of a rig: one LVDT per actuator, the pump's pressure transducer and flowmeter.

    Actuator i's :class:`SensorBank` (seed offset i) gives its LVDT voltage; the pump channels come
    from actuator 0's bank (the rig has one pump). The voltages are in the order of
    ``topics.sensor_channels`` (LVDTs, then pump pressure, pump flow). The plant node and the
    offline simulator both use it, so both draw the same noise in the same order.
    """

    def __init__(self, actuators) -> None:
        self.banks = [SensorBank(a.sensors, seed_offset=i) for i, a in enumerate(actuators)]

    def reset(self) -> None:
        for b in self.banks:
            b.reset()

    def sample(self, position, pump_pressure: float, pump_flow: float) -> list[float]:
        """Voltages for the true positions [m] (one per actuator), pump pressure [Pa] and flow [m^3/s]."""
        out: list[float] = []
        pump: tuple[float, float] = (0.0, 0.0)
        for i, bank in enumerate(self.banks):
            v = bank.sample(float(position[i]), pump_pressure, pump_flow)
            out.append(v.lvdt)
            if i == 0:
                pump = (v.pump_pressure, v.pump_flow)
        return out + list(pump)
