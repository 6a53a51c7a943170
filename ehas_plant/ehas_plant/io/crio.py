"""The cRIO-like I/O module: 16-bit A/D and D/A at +-10 V, scaling, clamp and watchdog (sec. 2.2).

``IOModule`` is the core of the ``io_module`` node and of the offline simulator's
I/O stage. Quantisation: a converter of ``bits`` over +-``range`` has
LSB = 2 range / 2^bits and codes -2^(bits-1) .. 2^(bits-1) - 1 (two's complement,
like the NI 9215/9263); a voltage maps to the nearest code, saturating.
"""
from __future__ import annotations

import math
from typing import NamedTuple

from ..errors import SimulationError
from ..rig.params import IOParams, SensorParams
from .sensors import FULL_SCALE, SensorVoltages, lvdt_position

__all__ = ['quantize', 'Measurement', 'IOModule']


def quantize(voltage: float, bits: int, full_range: float) -> float:
    """Voltage after an ideal ``bits``-bit converter over +-``full_range`` (round to nearest, saturate)."""
    lsb = 2.0 * full_range / (1 << bits)
    code = round(voltage / lsb)
    top = (1 << (bits - 1)) - 1
    code = max(-top - 1, min(top, code))
    return code * lsb


class Measurement(NamedTuple):
    """Engineering-unit measurements after A/D and scaling (SI)."""

    position: float
    pump_pressure: float
    pump_flow: float


class IOModule:
    """A/D -> scaling on the way in; clamp -> D/A and watchdog on the way out."""

    def __init__(self, io: IOParams, sensors: SensorParams, max_voltage: float) -> None:
        self.io = io
        self.sensors = sensors
        self.max_voltage = float(max_voltage)
        self.reset()

    def reset(self) -> None:
        """Back to power-up: watchdog disarmed until the first command."""
        self.ticks_since_command = 0
        self.watchdog_tripped = False
        self.saturated = False
        self.armed = False

    def measure(self, v: SensorVoltages) -> Measurement:
        """A/D-convert the analog voltages and scale them to SI units."""
        for name, value in zip(SensorVoltages._fields, v):
            if not math.isfinite(value):
                raise SimulationError(f'sensor voltage {name!r} is {value!r}')
        b, r, s = self.io.adc_bits, self.io.adc_range, self.sensors
        return Measurement(
            lvdt_position(quantize(v.lvdt, b, r), s),
            quantize(v.pump_pressure, b, r) * s.pressure_range / FULL_SCALE,
            quantize(v.pump_flow, b, r) * s.flow_range / FULL_SCALE,
        )

    def output(self, command: float) -> float:
        """Coil voltage for a controller command: clamp to +-V_max, then D/A; NaN -> 0 V (safe)."""
        self.ticks_since_command = 0
        self.watchdog_tripped = False
        self.armed = True
        if not math.isfinite(command):
            self.saturated = False
            return 0.0
        c = min(self.max_voltage, max(-self.max_voltage, command))
        self.saturated = c != command
        return quantize(c, self.io.dac_bits, self.io.dac_range)

    def missed_command(self) -> float | None:
        """Called on a tick without a new command: None while holding, 0.0 V once the watchdog trips.

        The watchdog arms with the first command; before it the coil stays at 0 V.
        """
        if not self.armed:
            return 0.0
        self.ticks_since_command += 1
        if self.ticks_since_command >= self.io.watchdog_ticks:
            self.watchdog_tripped = True
            return 0.0
        return None


class RigIO:
    """The I/O module of a whole rig: one :class:`IOModule` per actuator (its LVDT scaling and its valve's
    output stage), and the pump channels scaled by the last actuator's sensor parameters (as the
    io_module node has always done). Order of the measurement vector: ``topics.measurement_channels``."""

    def __init__(self, io: IOParams, actuators) -> None:
        self.modules = [IOModule(io, a.sensors, a.plant.valve.max_voltage) for a in actuators]

    def reset(self) -> None:
        for m in self.modules:
            m.reset()

    def measure(self, volts) -> list[float]:
        """A/D and scaling of a sensor vector (LVDTs, pump pressure, pump flow) -> positions, P_p, Q_p (SI):
        each channel converted once (:meth:`IOModule.measure`'s arithmetic; the pump channels with the last
        actuator's scaling)."""
        mods = self.modules
        if not math.isfinite(sum(volts)):     # name the first bad channel, in IOModule.measure's order
            for i, mod in enumerate(mods):
                mod.measure(SensorVoltages(volts[i], volts[-2], volts[-1]))
        io = mods[0].io
        b, r = io.adc_bits, io.adc_range
        out = [lvdt_position(quantize(volts[i], b, r), mod.sensors) for i, mod in enumerate(mods)]
        s = mods[-1].sensors
        out.append(quantize(volts[-2], b, r) * s.pressure_range / FULL_SCALE)
        out.append(quantize(volts[-1], b, r) * s.flow_range / FULL_SCALE)
        return out
