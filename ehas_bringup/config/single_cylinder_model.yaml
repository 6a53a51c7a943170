# Identification-model variant of the single-cylinder bench (thesis sec. 3.5).
# Same as single_cylinder.yaml except the rig block: the emulated rig here has exactly
# the structure of the OSFF identification model of ehas_control.identification
# (Coulomb + viscous friction (2.2b), orifice leakage (2.3c,d), no spool overlap, no
# sensor noise) and true values inside the Table 3.3 bounds that differ from the
# Table 3.3 means, so an identification run on a recording of it has a known answer.
# The spool lag is a required RigEffects field (there is no switch to turn it off): a
# 20 kHz critically damped spool delays the flow by 2*zeta/omega_n = 16 us, a position
# shift of <= 2.5 um at the 1.5 Hz identification demand, below the 6.4 um LSB of the
# LVDT reading. The plant step is 1e-5 s (the thesis' step) so that RK4 integrates
# this spool stably (omega_n h = 1.26). With the 2000 Hz spool of the first draft the
# lag (0.16 ms, ~26 um) made Is of the true parameters 9x the quantisation floor; here
# it is ~1.5x (tests/test_identification.py::test_true_parameters_cost_is_quantisation_only).
# Original header:
# Single-cylinder bench (thesis ch. 2.2, 2.5, 3): one proportional valve (Rexroth 4WREE 10 E50),
# a 40/20 mm single-rod cylinder loaded by a 20 kN/m spring, a pressure-compensated
# variable-displacement pump (A10VSO 45 DR). SI units throughout.
# Tags: [T] thesis, [T-R] thesis rebuilt from OCR, [I] inferred, [A] assumption (docs/assumptions.md).
name: single_cylinder_model
description: single-cylinder bench whose rig has the OSFF identification-model structure (thesis sec. 3.5)

timing:
  tick: 1.0e-3          # s, cRIO / control loop period [A14]
  plant_substep: 1.0e-5 # s, fixed RK4 step of the plant (100 per tick): integrates the 20 kHz spool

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

rig:                    # the emulated rig: OSFF identification-model structure, known true values
  model:                # true values inside the Table 3.3 bounds, != the Table 3.3 means [A]
    friction_model: coulomb           # (2.2b), as the OSFF identification model
    leakage_model: orifice            # (2.3c,d), as the OSFF identification model
    # V0c, V0r, Qc, Pci sit away from the middle of their bounds, so an estimate stuck at
    # mid-bounds fails the test. Fc and sigma_v are identifiable from this experiment only
    # in the combination Fc + sigma_v*0.13 m/s (Is has a flat valley along it); the pair is
    # placed near the middle of that valley within the bounds, where the RCGA mean lands.
    friction: {coulomb: 52.0, viscous: 475.0}                       # N, N s/m  (means 53.1, 461.6)
    cylinder: {dead_volume_cap: 3.20e-4, dead_volume_rod: 2.92e-4}  # m^3 (means 3.30e-4, 3.05e-4)
    pump: {characteristic_flow: 2.6e-4, cutin_pressure: 12.3e6}     # m^3/s, Pa (means 1.7e-4, 12.8e6)
  effects:
    spool_bandwidth: 20000.0          # Hz: fast spool, lag 16 us (the model has none) [A]
    spool_damping: 1.0                # critically damped, no overshoot
    overlap_voltage: 0.0              # no overlap (the model has none)
    orifice_transition_pressure: 1.0e5  # Pa, the same laminar core as the identification model [A]
    stick_velocity: 1.0e-4            # m/s [A]
    end_stop_stiffness: 1.0e8         # N/m [A]
    end_stop_damping: 3.0e4           # N s/m [A]
    relief_pressure_vd: 20.5e6        # Pa [A, spec 1.7]
    relief_gradient: 1.66e-8          # m^3/(s Pa) [A]
    min_pressure: 0.0
  sensors:
    lvdt_range: 0.200                 # m [T]
    lvdt_voltage_min: 0.5             # V [T]
    lvdt_voltage_max: 10.0            # V [T]
    lvdt_noise: 0.0                   # no sensor noise: only the ADC quantisation remains
    pressure_range: 20.0e6            # Pa for 10 V [T range]
    pressure_noise: 0.0
    flow_range: 1.7e-3                # m^3/s for 10 V [T-R]
    flow_noise: 0.0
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
