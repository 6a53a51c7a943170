# Serial leg bench (thesis ch. 2.3, 2.6, 4; spec shared/docs/model_manipulators.md): one quadruped leg on a
# support, hip (upper) and knee (lower) cylinders, 25/12 mm x 60 mm, each driven by an EATON SM4 zero-lap
# servo-proportional valve, both fed by one Dowty gear pump with its relief valve at 7 MPa. Foot in the air.
# SI units throughout (angles in rad). Tags: [T] thesis, [R] rebuilt from the OCR, [D] derived,
# [A] assumption (docs/assumptions.md, docs/plant.md).
name: serial_leg
description: serial leg with two servo valves on one gear pump at 7 MPa (thesis ch. 4)

timing:
  tick: 1.0e-3          # s, cRIO / control loop period [A, spec 7 V8: not stated]
  plant_substep: 1.0e-4 # s, largest RK4 step of the coupled plant (10 per tick; docs/plant.md "Serial leg")
  stiffness_step_limit: 2.0  # [A] a tick is split further while the chambers' stiffness bound x step > 2 (RK4: 2.78)

io:                     # NI 9215 in / NI 9263 out [T, spec 1.3]
  adc_bits: 16
  adc_range: 10.0
  dac_bits: 16
  dac_range: 10.0
  watchdog_ticks: 20

pump_mode: fd           # the gear pump is fixed displacement (the plant's supply is section 'supply')

supply:                 # one pump for both valves (spec 1.3, 3.2 'Apply the supply limit')
  type: fixed_displacement
  flow: 0.98e-3         # m^3/s [D] Dowty P3146 at the motor's 1470 rpm (1.0e-3 at 1500 rpm)
  relief_pressure: 7.0e6  # Pa [T] relief setting of the serial tests
  relief_gradient: 1.96e-8  # m^3/(s Pa) [A]: 0.05 MPa override when the relief passes the whole pump flow

known:                  # common to the rig and to the controllers' models (spec 1.3, 3.3)
  bulk_modulus: 1.3e9   # Pa [A] spec 3.2 compressible variant (the thesis' model is incompressible)
  cylinder:
    bore: 0.025                     # m [T]
    rod_diameter: 0.012             # m [T]
    stroke: 0.060                   # m [T]
    dead_volume_cap: 2.0e-5         # m^3 [A] spec 3.2: 2e-5 per side
    dead_volume_rod: 4.2667e-5      # m^3 [A] 2e-5 + A_r * stroke (the rod side's volume at y = 0)
  friction: {coulomb: 22.5, viscous: 259.5}   # N, N s/m [T] RCGA (4.5d; 'N-s/mm' read as N s/m, spec 7 V6)
  valve:                            # EATON SM4-10(10)38-20/200-10 [T], catalogue = spec 3.3 set N
    kind: zero_lap_servo            # critical lap, spool dynamics neglected (spec 3.1 items 3, 7)
    wiring_sign: -1                 # [T] spec 0.2: negative coil voltage -> P->A, B->T -> extension
    valve_coefficient_a: 5.98e-8    # m^3/(s V Pa^0.5) [T value, R exponent] Q_rated/(4 V sqrt(7 MPa))
    valve_coefficient_b: 5.98e-8    # [R/A] c_vB = c_vA (spec 7 V2)
    leakage_coefficient_a: 8.82e-9  # m^3/(s Pa^0.5) [T value, R exponent] Q_null/sqrt(7 MPa)
    leakage_coefficient_b: 8.82e-9  # [R] c_lB = c_lA
    max_voltage: 10.0               # V [T] NI 9263 / ICE input range

identified:             # the controllers' models
  osff:                 # the OSFFPID's model: catalogue areas, leakage and friction, with the valve gain of the
                        # calibrated set C [A] (spec 3.3, 5.3): the voltages of Table 4.1 imply an effective valve
                        # gain of ~1.5 V s/m in the experiments, so the feedforward that produced them used it (the
                        # catalogue c_v of set N, 3.74 V s/m, over-drives the valve 2.5x; docs/assumptions.md)
    friction_model: coulomb   # F_c sgn + alpha_v (4.5d)
    valve: {valve_coefficient_a: 1.5e-7, valve_coefficient_b: 1.5e-7}

rig:                    # the emulated real leg
  valve_set: C          # spec 3.3: C (calibrated: the Table 4.1 voltage levels, spec 5.3), N (nominal) or C_tight
  valve_sets:
    N:                  # nominal: the catalogue valve, c_lc [A] 1.2e-11 (spec 3.3)
      cylinder: {piston_leakage_coefficient: 1.2e-11}
    C:                  # calibrated [A] (spec 3.3, 5.3): effective valve gain ~1.5 V s/m; the piston leak c_lc
                        # carries the ~0.13/0.17 V holding bias of Table 4.1 (docs/serial_leg.md: it also makes
                        # that bias depend on the rod force, 0.34-0.35 mV/N, which the OSFFPID's feedback must track)
      valve: {valve_coefficient_a: 1.5e-7, valve_coefficient_b: 1.5e-7}
      cylinder: {piston_leakage_coefficient: 3.3e-11}
    C_tight:            # [A] set C's valve gain with the piston leakage neglected, c_lc = 0: the thesis text's
                        # reading (2.6: leakage past the piston of the servo-grade cylinders neglected; (4.4): the
                        # leakage-sustaining voltage far below the motive one; 4.7.4: leakage terms negligible, new
                        # valves; feedback nearly constant at 0.1-0.2 Hz). Its voltage levels are ~10x below Table
                        # 4.1's (docs/serial_leg.md "Two readings of the holding voltage")
      valve: {valve_coefficient_a: 1.5e-7, valve_coefficient_b: 1.5e-7}
      cylinder: {piston_leakage_coefficient: 0.0}
  model:                # true friction, areas, volumes: as 'known'
    friction_model: coulomb   # (4.5d), tanh-regularised in the plant (effects.friction_velocity)
    leakage_model: orifice    # spec 3.2 edge leakage
  effects:
    orifice_transition_pressure: 1.0e5   # Pa [A] laminar core of the orifice root (as the bench)
    friction_velocity: 1.0e-3            # m/s [A] spec 3.2: F_c tanh(v / 1 mm/s)
    end_stop_stiffness: 1.0e7            # N/m [A] push-only contact at 0 and 60 mm
    end_stop_damping: 2.0e4              # N s/m [A]
    min_pressure: 0.0                    # Pa [A] spec 3.2: P >= 0
  sensors:
    lvdt_range: 0.200                    # m [T] Gefran LVDT, 0.2 m stroke (spec 1.3)
    lvdt_voltage_min: 0.0                # V [A] spec 7 V8: 50 V/m
    lvdt_voltage_max: 10.0               # V [A] 50 V/m x 0.2 m
    lvdt_noise: 5.0e-6                   # m rms [A] spec 7 V8: sigma = 5 um
    pressure_range: 20.0e6               # Pa for 10 V [A] (the thesis gives no pressure transducer on this rig)
    pressure_noise: 1.0e4                # Pa rms [A]
    flow_range: 1.7e-3                   # m^3/s for 10 V [A]
    flow_noise: 1.0e-6                   # m^3/s rms [A]
    noise_seed: 20240602

mechanism:
  type: leg_links
  geometry:             # ehas_kinematics.leg.LegGeometry (spec 1.1, Table 2.2); stroke: the cylinders'
    hk: 0.350           # m [T]
    kf: 0.470           # m [T]
    hl_c: 0.125         # m [R]
    kl_c: 0.320         # m [R]
    kl_r: 0.060         # m [R]
    hu_c: 0.330         # m [R]
    hu_r: 0.060         # m [R]
    au_c: 0.212         # m [R]
    x_h: 0.0            # m [R] spec 7 G1 (alternative reading 0.065)
    z_h: -0.280         # m [R] ah = 280 mm
    closed_length_lower: 0.3012   # m [A] spec 7 G2: rest at mid-stroke
    closed_length_upper: 0.3188   # m [A]
    kc_l: 0.134         # m [R]
    hc_u: 0.157         # m [R]
    cap_to_body_com: 0.114    # m [R] l_c c_c
    rod_to_piston_com: 0.185  # m [R] l_r c_p
    knee_branch: 1
    initial_alpha: 0.46425758103   # rad [T] 26.6 deg
    initial_beta: 0.64577182324    # rad [T] 37.0 deg
  bodies:               # Table 2.2 'N' read as kg (spec 7 G3); inertias [A] slender rods m l^2/12
    upper_member_mass: 3.6               # kg [T]
    upper_member_inertia: 0.03675        # kg m^2 [A] 3.6 x 0.350^2 / 12
    lower_member_mass: 2.5               # kg [T]
    lower_member_inertia: 0.04602        # kg m^2 [A] 2.5 x 0.470^2 / 12
    lower_cylinder_body_mass: 2.4        # kg [T]
    lower_cylinder_body_inertia: 0.01814 # kg m^2 [A] 2.4 x 0.3012^2 / 12 (closed length)
    lower_piston_mass: 0.4               # kg [T]
    lower_piston_inertia: 0.00302        # kg m^2 [A] 0.4 x 0.3012^2 / 12
    upper_cylinder_body_mass: 0.0        # kg [T] spec 7 G4: not used by the thesis
    upper_piston_mass: 0.0               # kg [T] spec 7 G4
  gravity: 9.81
  floor: {enabled: false}                # [A] spec 8: the serial bench's foot hangs in the air

actuators:
  - name: lower         # knee cylinder C_l
  - name: upper         # hip cylinder C_u

graph:                  # how ./ehas run places the nodes (--arrangement overrides): seven 1 kHz nodes in one container
  arrangement: composed-all   # (issue 8: a process each took 1.81 cores of 2 and missed 2.6-4.5 % of its ticks;
                              # composed-all 998.6-999.1 Hz, 0.09-0.14 %, 0.65-0.67 cores: docs/timing.md)

controller:
  type: pid
  gain_sets:            # [T] spec 3.5: one set per law, both valves, RCGA minimising IAE_f on the 70 mm vertical
                        # plan at 0.5 Hz; the selected law runs with its own set, 'controller.gains' (e.g. --set
                        # controller.gains.kp=19) overrides it key by key, 'actuators[i].controller.gains' per valve
    pid: {kp: 27.0, ki: 10.5, kd: 0.22}
    osffpid: {kp: 9.5, ki: 3.8, kd: 0.14}
  valve_polarity: negative_extends        # spec 0.2: v_b = -PID(e)
  feedforward: servo

plan:                   # the foot plan (spec 4.1): vertical reciprocation (4.9a) or circle (4.9b), from the rest pose
  type: circle
  frequency: 0.5        # Hz [T] 0.1, 0.2, 0.5, 1.0
  cycles: 2             # [R] n = 2 (spec 7 M2)
  vertical_stroke: 0.070  # m [T] L_s (a = 35 mm)
  circle_radius: 0.040    # m [T] rho
  circle_centre: rest     # [R] spec 7 K1: centre z_f0 + rho (the printed z_f0 reading: 'printed')
  settle_time: 10.0       # s [A] the rest pose held under control first; scored over the plan only
