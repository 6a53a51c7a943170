# Single-cylinder bench (thesis ch. 2.2, 2.5, 3): one proportional valve (Rexroth 4WREE 10 E50),
# a 40/20 mm single-rod cylinder loaded by a 20 kN/m spring, a pressure-compensated
# variable-displacement pump (A10VSO 45 DR). SI units throughout.
# Tags: [T] thesis, [T-R] thesis rebuilt from OCR, [I] inferred, [A] assumption (docs/assumptions.md).
name: single_cylinder
description: single-cylinder bench with variable-displacement pump (thesis ch. 3)

timing:
  tick: 1.0e-3          # s, cRIO / control loop period [A14]
  plant_substep: 2.0e-4 # s, fixed RK4 step of the plant (5 per tick, events located; see docs/plant.md)

io:                     # NI 9215 in / NI 9263 out [T]
  adc_bits: 16
  adc_range: 10.0
  dac_bits: 16
  dac_range: 10.0
  watchdog_ticks: 20

pump_mode: vd           # vd: compensator active; fd: full displacement, relief valve at relief_pressure

known:                  # Table 3.1, common to the rig and to every controller model [T, T-R]
  bulk_modulus: 1.3e9
  cylinder: {bore: 0.040, rod_diameter: 0.020, stroke: 0.200, mass: 2.5, spring_rate: 2.0e4, spring_preload: 0.0}
  valve:
    valve_coefficient_a: 3.46e-8
    valve_coefficient_b: 1.73e-8    # cvA = 2 cvB [T-R, A6]
    leakage_coefficient_a: 3.8e-9
    leakage_coefficient_b: 1.9e-9   # clA = 2 clB [T-R, A6]
    max_voltage: 10.0
  pump: {nominal_flow: 8.3e-4, relief_pressure: 12.8e6}

identified:             # converged means of the thesis' RCGA (the controllers' models)
  osff:                 # Table 3.3
    friction_model: coulomb
    leakage_model: orifice
    friction: {coulomb: 53.1, viscous: 461.6}
    cylinder: {dead_volume_cap: 3.30e-4, dead_volume_rod: 3.05e-4}
    pump: {characteristic_flow: 1.7e-4, cutin_pressure: 12.8e6}
  cff:                  # Table 3.2
    friction_model: stribeck
    leakage_model: bell
    friction: {coulomb: 55.0, static: 85.0, stribeck_velocity: 5.17e-3, viscous: 482.0}
    cylinder: {dead_volume_cap: 3.40e-4, dead_volume_rod: 3.10e-4}
    valve: {bell_leak_amplitude: 3.72e-6, bell_leak_floor: 1.15e-6, bell_leak_width: 0.0015}
    pump: {characteristic_flow: 2.5e-4, cutin_pressure: 12.77e6}

rig:                    # the emulated real rig: its true values and what the models leave out
  model:                # true values, within one thesis SD of the identified means [A]
    friction_model: stribeck
    leakage_model: orifice
    friction: {coulomb: 56.0, static: 80.0, stribeck_velocity: 5.0e-3, viscous: 470.0}
    cylinder: {dead_volume_cap: 3.35e-4, dead_volume_rod: 3.08e-4}
    pump: {characteristic_flow: 2.0e-4, cutin_pressure: 12.78e6}
  effects:
    spool_bandwidth: 15.0             # Hz [A] calibrated: `ehas calibrate` (docs/assumptions.md)
    spool_damping: 0.7                # [A]
    overlap_voltage: 0.8              # V [A] calibrated: `ehas calibrate`
    orifice_transition_pressure: 1.0e5  # Pa [A]
    stick_velocity: 1.0e-4            # m/s [A]
    end_stop_stiffness: 1.0e8         # N/m [A]
    end_stop_damping: 3.0e4           # N s/m [A]
    relief_pressure_vd: 20.5e6        # Pa [A, spec 1.7]
    relief_gradient: 1.66e-8          # m^3/(s Pa) [A]: 0.05 MPa override at Q_p0
    min_pressure: 0.0
  sensors:
    lvdt_range: 0.200                 # m [T]
    lvdt_voltage_min: 0.5             # V [T]
    lvdt_voltage_max: 10.0            # V [T]
    lvdt_noise: 3.0e-6                # m rms [A]
    pressure_range: 20.0e6            # Pa for 10 V [T range]
    pressure_noise: 1.0e4             # Pa rms [A]
    flow_range: 1.7e-3                # m^3/s for 10 V [T-R]
    flow_noise: 1.0e-6                # m^3/s rms [A]
    noise_seed: 20240601

actuators:
  - name: cylinder

controller:
  type: osffpi
  gains: {kp: 180.0, ki: 100.0, kd: 0.0}   # sec. 3.6 [T]
  retraction_signs: physical
  min_pump_pressure: 2.0e6
  pressure_margin: 1.0e4

demand: {amplitude: 0.020, frequency: 1.0, cycles: 3}
