"""Physical parameter blocks of one valve-cylinder-pump actuator (SI units).

The thesis' model of an actuator is :class:`HydraulicModel` (Table 3.1 plus an
identified set, Tables 3.2/3.3). The emulated rig is a :class:`HydraulicModel`
(its *true* values) plus :class:`RigEffects`, the physics the feedforward ignores.
Sensor, I/O and timing blocks describe the cRIO chain. Field metadata carries the
unit, doc, thesis reference and bounds (``schema.param``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from ..errors import ConfigError
from .schema import choice, param

__all__ = ['CylinderParams', 'FrictionParams', 'ValveParams', 'PumpParams', 'HydraulicModel',
           'RigEffects', 'ServoEffects', 'SupplyParams', 'SensorParams', 'IOParams', 'TimingParams', 'VALVE_KINDS']

#: valve kinds: the bench's overlapped proportional valve with spool lag (thesis Ch. 2/3), and the
#: zero-lap servo-proportional valve of the leg and the quadruped (spec manipulators 1.3, 3.2)
VALVE_KINDS = ('proportional', 'zero_lap_servo')


@dataclass(frozen=True, kw_only=True)
class CylinderParams:
    """Double-acting single-rod cylinder with its load (thesis 2.1a-c, Table 3.1) and its piston leakage (4.7j,k)."""

    bore: float = param(unit='m', doc='piston (bore) diameter d_c', ref='Table 3.1', minimum=0, exclusive_minimum=True)
    rod_diameter: float = param(unit='m', doc='rod diameter d_r', ref='Table 3.1', minimum=0, exclusive_minimum=True)
    stroke: float = param(unit='m', doc='usable stroke (end stops at 0 and stroke)', ref='sec. 2.2', minimum=0, exclusive_minimum=True)
    mass: float = param(0.0, unit='kg', doc='moving mass m on the rod (the spring_mass mechanism of the bench, which '
                        'requires it > 0); 0 where a mechanism carries the inertia (the leg\'s links)',
                        ref='Table 3.1', minimum=0)
    spring_rate: float = param(0.0, unit='N/m', doc='load spring stiffness k (spring_mass mechanism; 0: no spring)',
                               ref='Table 3.1', minimum=0)
    spring_preload: float = param(0.0, unit='N', doc='spring force at y = 0 [A13: not quantified, 0]', minimum=0)
    dead_volume_cap: float = param(unit='m^3', doc='cap-side oil volume at y = 0, V0c', ref='Tables 3.2/3.3', minimum=0, exclusive_minimum=True)
    dead_volume_rod: float = param(unit='m^3', doc='rod-side oil volume at y = 0, V0r', ref='Tables 3.2/3.3', minimum=0, exclusive_minimum=True)
    piston_leakage_coefficient: float = param(
        0.0, unit='m^3/(s Pa)', doc='laminar piston (cross-port) leakage c_lc: q_lc = c_lc (P_c - P_r), cap -> rod '
        'chamber; emulated plant only (the Ch. 2/3 feedforwards, stability test and identification omit it)',
        ref='(4.7j,k); Ch. 2/3 neglect it (0)', minimum=0)

    @property
    def cap_area(self) -> float:
        """A_c = pi d_c^2 / 4 (2.1c)."""
        return math.pi * self.bore ** 2 / 4.0

    @property
    def rod_area(self) -> float:
        """Annulus area A_r = pi (d_c^2 - d_r^2) / 4 (2.1c)."""
        return math.pi * (self.bore ** 2 - self.rod_diameter ** 2) / 4.0

    @property
    def area_ratio(self) -> float:
        """lambda = A_r / A_c (2.1c)."""
        return self.rod_area / self.cap_area

    def validate(self, path: str = '') -> None:
        p = f'{path}.' if path else ''
        if self.rod_diameter >= self.bore:
            raise ConfigError(f'parameter {p + "rod_diameter"!r} = {self.rod_diameter} m must be smaller than '
                              f'{p + "bore"!r} = {self.bore} m')
        if self.dead_volume_rod <= self.rod_area * self.stroke:
            raise ConfigError(f'parameter {p + "dead_volume_rod"!r} = {self.dead_volume_rod} m^3 must exceed '
                              f'rod_area*stroke = {self.rod_area * self.stroke:.4g} m^3 (V0r is the rod-side '
                              f'volume at full retraction)')


@dataclass(frozen=True, kw_only=True)
class FrictionParams:
    """Cylinder friction, Stribeck + Coulomb + viscous (2.2a) or Coulomb + viscous (2.2b)."""

    coulomb: float = param(unit='N', doc='Coulomb friction F_c', ref='(2.2a,b), Tables 3.2/3.3', minimum=0)
    viscous: float = param(unit='N s/m', doc='viscous friction coefficient sigma_v', ref='(2.2a,b)', minimum=0)
    static: float = param(0.0, unit='N', doc='breakaway friction F_s (Stribeck model only)', ref='(2.2a), Table 3.2', minimum=0)
    stribeck_velocity: float = param(1e-3, unit='m/s', doc='Stribeck velocity v_s (Stribeck model only)', ref='(2.2a), Table 3.2', minimum=0, exclusive_minimum=True)


@dataclass(frozen=True, kw_only=True)
class ValveParams:
    """Proportional valve metering and leakage (2.3a-d, 2.4c-f, Table 3.1)."""

    valve_coefficient_a: float = param(unit='m^3/(s V Pa^0.5)', doc='metering coefficient of port A, c_vA', ref='Table 3.1', minimum=0, exclusive_minimum=True)
    valve_coefficient_b: float = param(unit='m^3/(s V Pa^0.5)', doc='metering coefficient of port B, c_vB', ref='Table 3.1', minimum=0, exclusive_minimum=True)
    leakage_coefficient_a: float = param(unit='m^3/(s Pa^0.5)', doc='orifice leakage coefficient of port A, c_lA', ref='(2.3c,d), Table 3.1', minimum=0)
    leakage_coefficient_b: float = param(unit='m^3/(s Pa^0.5)', doc='orifice leakage coefficient of port B, c_lB', ref='(2.3c,d), Table 3.1', minimum=0)
    bell_leak_amplitude: float = param(0.0, unit='m^3/s', doc='bell leakage amplitude Q_l0', ref='(2.3a), Table 3.2', minimum=0)
    bell_leak_floor: float = param(0.0, unit='m^3/s', doc='bell leakage floor Q_l1', ref='(2.3a), Table 3.2', minimum=0)
    bell_leak_width: float = param(0.0, unit='1', doc='bell leakage width a_l', ref='(2.3a), Table 3.2', minimum=0)
    max_voltage: float = param(10.0, unit='V', doc='valve command limit V_max', ref='sec. 2.2, (3.17b)', minimum=0, exclusive_minimum=True)
    kind: str = choice('proportional', choices=VALVE_KINDS,
                       doc='proportional: overlapped valve with spool lag (bench, RigEffects); zero_lap_servo: '
                           'critical-lap servo valve, leakage on all four edges, spool dynamics neglected '
                           '(spec manipulators 3.1 item 7, 3.2; ServoEffects)')
    wiring_sign: int = param(1, unit='1', doc='coil wiring s_w: the metering opening is u = s_w V in the '
                             'extension-positive sense. +1: positive voltage opens P->A (the bench\'s 4WREE, '
                             '(2.4c)); -1: negative voltage extends (the leg\'s SM4, spec manipulators 0.2)',
                             ref='spec manipulators 0.2', minimum=-1, maximum=1)

    def validate(self, path: str = '') -> None:
        if self.wiring_sign not in (-1, 1):
            raise ConfigError(f'parameter {(path + ".") if path else ""}wiring_sign = {self.wiring_sign!r} '
                              f'must be +1 or -1')


@dataclass(frozen=True, kw_only=True)
class PumpParams:
    """Pump static characteristic (2.5a) and relief valve (sec. 2.2).

    ``displacement: variable`` (the bench's A10VSO with its compensator) needs the curve
    parameters P_ci and Q_c; ``fixed`` (the leg's gear pump, spec manipulators 1.3) has none.
    """

    nominal_flow: float = param(unit='m^3/s', doc='nominal (maximum) pump discharge Q_p0', ref='Table 3.1', minimum=0, exclusive_minimum=True)
    cutin_pressure: float = param(None, unit='Pa', doc='pump-curve pressure parameter P_ci (acts as dead-head pressure); variable displacement only', ref='(2.5a), Tables 3.2/3.3', minimum=0, exclusive_minimum=True)
    characteristic_flow: float = param(None, unit='m^3/s', doc='pump-curve characteristic flow Q_c; variable displacement only', ref='(2.5a), Tables 3.2/3.3', minimum=0, exclusive_minimum=True)
    relief_pressure: float = param(unit='Pa', doc='relief valve setting in fixed-displacement (FD) mode P_rv', ref='(3.17e), sec. 3.10', minimum=0, exclusive_minimum=True)
    displacement: str = choice('variable', choices=('variable', 'fixed'),
                               doc='variable: pressure-compensated pump (2.5a); fixed: gear pump at the relief '
                                   'setting (spec manipulators 1.3, 3.1 item 2)')

    def validate(self, path: str = '') -> None:
        p = f'{path}.' if path else ''
        for name in ('cutin_pressure', 'characteristic_flow'):
            given = getattr(self, name) is not None
            if self.displacement == 'variable' and not given:
                raise ConfigError(f'missing parameter {p + name!r} (a variable-displacement pump needs its curve, (2.5a))')
            if self.displacement == 'fixed' and given:
                raise ConfigError(f'parameter {p + name!r}: a fixed-displacement pump has no compensator curve')


@dataclass(frozen=True, kw_only=True)
class HydraulicModel:
    """The thesis' model of one actuator: Table 3.1 plus one identified set."""

    cylinder: CylinderParams
    friction: FrictionParams
    valve: ValveParams
    pump: PumpParams
    bulk_modulus: float = param(unit='Pa', doc='effective bulk modulus beta', ref='Table 3.1', minimum=0, exclusive_minimum=True)
    friction_model: str = choice('coulomb', choices=('coulomb', 'stribeck'), doc='friction law: (2.2b) coulomb or (2.2a) stribeck')
    leakage_model: str = choice('orifice', choices=('orifice', 'bell'), doc='leakage law: (2.3c,d) orifice or (2.3a,b) bell')

    @property
    def mismatch_factor(self) -> float:
        """Omega = c_vB / (lambda c_vA) (2.4o)."""
        return self.valve.valve_coefficient_b / (self.cylinder.area_ratio * self.valve.valve_coefficient_a)


@dataclass(frozen=True, kw_only=True)
class RigEffects:
    """Physics of the real rig that the thesis' feedforward model leaves out [A].

    These are what the feedback has to absorb. Each is a named assumption,
    documented with its source in ``docs/assumptions.md``.
    """

    spool_bandwidth: float = param(unit='Hz', doc='natural frequency of the 2nd-order spool lag (valve electronics + spool)', minimum=0, exclusive_minimum=True)
    spool_damping: float = param(unit='1', doc='damping ratio of the spool lag', minimum=0, exclusive_minimum=True)
    overlap_voltage: float = param(unit='V', doc='spool overlap expressed as command voltage: |x| below it opens no metering edge', minimum=0)
    orifice_transition_pressure: float = param(unit='Pa', doc='pressure drop below which orifice flow turns laminar (linear in dp)', minimum=0, exclusive_minimum=True)
    stick_velocity: float = param(unit='m/s', doc='Karnopp stick band: |v| below it with net force below breakaway holds the piston', minimum=0, exclusive_minimum=True)
    end_stop_stiffness: float = param(unit='N/m', doc='contact stiffness of the end stops at 0 and stroke', minimum=0, exclusive_minimum=True)
    end_stop_damping: float = param(unit='N s/m', doc='contact damping of the end stops', minimum=0)
    relief_pressure_vd: float = param(unit='Pa', doc='relief setting in variable-displacement mode [A: 20.5 MPa, the RV rating]', ref='spec 1.7', minimum=0, exclusive_minimum=True)
    relief_gradient: float = param(unit='m^3/(s Pa)', doc='relief valve flow gain above its setting', minimum=0, exclusive_minimum=True)
    min_pressure: float = param(0.0, unit='Pa', doc='floor of the chamber pressures (no cavitation model)', minimum=0)


@dataclass(frozen=True, kw_only=True)
class ServoEffects:
    """Physics of a zero-lap servo valve-cylinder pair the feedforward leaves out [A] (spec manipulators 3.2).

    No spool state: the valve kind ``zero_lap_servo`` neglects spool dynamics (spec 3.1
    item 7), its opening follows the held coil voltage.
    """

    orifice_transition_pressure: float = param(unit='Pa', doc='pressure drop below which orifice flow turns laminar (linear in dp)', minimum=0, exclusive_minimum=True)
    friction_velocity: float = param(unit='m/s', doc='regularisation velocity v_f of the Coulomb term: F_c tanh(v/v_f)', ref='spec manipulators 3.2 (1 mm/s)', minimum=0, exclusive_minimum=True)
    end_stop_stiffness: float = param(unit='N/m', doc='contact stiffness of the end stops at 0 and stroke', minimum=0, exclusive_minimum=True)
    end_stop_damping: float = param(unit='N s/m', doc='contact damping of the end stops', minimum=0)
    min_pressure: float = param(0.0, unit='Pa', doc='floor of the chamber pressures (no cavitation model; spec 3.2 clamps P >= 0)', minimum=0)


@dataclass(frozen=True, kw_only=True)
class SupplyParams:
    """One pump and its relief valve feeding every valve of the rig (spec manipulators 1.3, 3.2 'Apply the supply limit')."""

    type: str = choice('fixed_displacement', choices=('fixed_displacement',),
                       doc='fixed_displacement: gear pump into one line, relief valve at relief_pressure')
    flow: float = param(unit='m^3/s', doc='pump delivery Q_p', ref='spec manipulators 1.3 (0.98e-3 at 1470 rpm)', minimum=0, exclusive_minimum=True)
    relief_pressure: float = param(unit='Pa', doc='relief valve setting P_rv', ref='spec manipulators 1.3 (7 MPa serial, 9 MPa quadruped)', minimum=0, exclusive_minimum=True)
    relief_gradient: float = param(unit='m^3/(s Pa)', doc='relief valve flow gain G_rv above its setting [A]', minimum=0, exclusive_minimum=True)


@dataclass(frozen=True, kw_only=True)
class SensorParams:
    """Analog sensors: LVDT on the piston, pump pressure transducer and flowmeter (sec. 2.2)."""

    lvdt_range: float = param(unit='m', doc='LVDT measuring range', ref='sec. 2.2 (0-200 mm)', minimum=0, exclusive_minimum=True)
    lvdt_voltage_min: float = param(unit='V', doc='LVDT output at 0 m', ref='sec. 2.2 (0.5 V)')
    lvdt_voltage_max: float = param(unit='V', doc='LVDT output at full range', ref='sec. 2.2 (10 V)')
    lvdt_noise: float = param(unit='m', doc='LVDT noise, rms, white [A]', minimum=0)
    pressure_range: float = param(unit='Pa', doc='pressure transducer range for 0-10 V', ref='sec. 2.2 (0-20 MPa)', minimum=0, exclusive_minimum=True)
    pressure_noise: float = param(unit='Pa', doc='pressure transducer noise, rms [A]', minimum=0)
    flow_range: float = param(unit='m^3/s', doc='flowmeter range for 0-10 V', ref='sec. 2.2 (OCR garbled, ~1.7e-3)', minimum=0, exclusive_minimum=True)
    flow_noise: float = param(unit='m^3/s', doc='flowmeter noise, rms [A]', minimum=0)
    noise_seed: int = param(unit='1', doc='seed of the sensor noise generator (same seed = same run)', minimum=0)

    def validate(self, path: str = '') -> None:
        if self.lvdt_voltage_max <= self.lvdt_voltage_min:
            raise ConfigError(f'parameter {path + ".lvdt_voltage_max"!r} must exceed lvdt_voltage_min')


@dataclass(frozen=True, kw_only=True)
class IOParams:
    """cRIO-like I/O module: NI 9215 A/D and NI 9263 D/A (sec. 2.2)."""

    adc_bits: int = param(16, unit='bit', doc='A/D resolution', ref='sec. 2.2 (NI 9215)', minimum=1, maximum=24)
    adc_range: float = param(10.0, unit='V', doc='A/D input range +-', ref='sec. 2.2', minimum=0, exclusive_minimum=True)
    dac_bits: int = param(16, unit='bit', doc='D/A resolution', ref='sec. 2.2 (NI 9263)', minimum=1, maximum=24)
    dac_range: float = param(10.0, unit='V', doc='D/A output range +-', ref='sec. 2.2', minimum=0, exclusive_minimum=True)
    watchdog_ticks: int = param(20, unit='tick', doc='ticks without a command before the coil goes to 0 V; realtime: '
                                'also without a sensor sample (the plant gone) or, in the controller, without a new '
                                'demand (the planner gone) [A]', minimum=1)
    output_watchdog_ticks: int = param(50, unit='tick', doc='realtime: ticks without a coil voltage from the I/O '
                                       'module before the valve amplifiers drop to 0 V (the I/O module gone; longer '
                                       'than watchdog_ticks, so the I/O module acts first) [A]', minimum=1)

    def validate(self, path: str = '') -> None:
        p = f'{path}.' if path else ''
        if not self.output_watchdog_ticks > self.watchdog_ticks:
            raise ConfigError(f'parameter {p + "output_watchdog_ticks"!r} = {self.output_watchdog_ticks} must exceed '
                              f'{p + "watchdog_ticks"!r} = {self.watchdog_ticks} (the I/O module\'s own watchdog '
                              f'acts first)')


@dataclass(frozen=True, kw_only=True)
class TimingParams:
    """Loop period and plant integration step."""

    tick: float = param(1e-3, unit='s', doc='control / cRIO loop period [A14: 1 ms]', minimum=0, exclusive_minimum=True)
    plant_substep: float = param(1e-5, unit='s', doc='fixed integration step of the plant', ref='sec. 3.5 (ODE1, 1e-5 s)', minimum=0, exclusive_minimum=True)
    stiffness_step_limit: float = param(1.0, unit='1', doc='coupled (servo-valve) plant only: largest |lambda| h of '
                                        'the chambers\' stiffness bound before a tick is split into more RK4 steps '
                                        '[A numerics, docs/plant.md]', minimum=0, exclusive_minimum=True, maximum=2.5)

    @property
    def substeps(self) -> int:
        """Plant steps per tick (tick must be an integer multiple of plant_substep)."""
        return int(round(self.tick / self.plant_substep))

    def validate(self, path: str = '') -> None:
        n = self.tick / self.plant_substep
        if abs(n - round(n)) > 1e-9 * n:
            raise ConfigError(f'parameter {path + ".tick"!r} = {self.tick} s must be an integer multiple of '
                              f'plant_substep = {self.plant_substep} s')

