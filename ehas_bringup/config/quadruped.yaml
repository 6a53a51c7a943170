# Quadruped (thesis ch. 2.4, 2.7, 5; spec shared/docs/model_manipulators.md 0.3, 1.2-1.4, 2.4, 2.5, 8): a rigid
# body on four serial legs, each with a lower (knee), upper (hip pitch) and transverse (roll) cylinder,
# 25/12 mm x 60 mm, twelve EATON SM4 zero-lap servo-proportional valves on one Dowty gear pump with its
# relief valve at 9 MPa; the feet on the ground through stiff contacts. Plans heave, walk_representative and
# static_walk (section plan), per-phase laws (controller.phase_modes); results in docs/quadruped.md.
# SI units throughout (angles in rad). Tags: [T] thesis, [R] rebuilt from the OCR, [D] derived,
# [A] assumption (docs/assumptions.md, docs/plant.md).
name: quadruped
description: quadruped with twelve servo valves on one gear pump at 9 MPa (thesis ch. 5)

timing:
  tick: 1.0e-3          # s, cRIO / control loop period [A, spec 7 V8: not stated]
  plant_substep: 5.0e-4 # s [A], largest RK4 step of the coupled plant: 2 per tick, more where the chambers'
                        # stiffness asks (2-3 under N_tight at rest; heave 4e-12 m from the Radau reference,
                        # 100 us: 10 a tick, 2.9x the cost; docs/quadruped_plant.md "Numerics and events")
  stiffness_step_limit: 2.0  # [A] a tick is split further while the chambers' stiffness bound x step > 2 (RK4: 2.78)

io:                     # NI 9215 in / NI 9263 out [T, spec 1.3]
  adc_bits: 16
  adc_range: 10.0
  dac_bits: 16
  dac_range: 10.0
  watchdog_ticks: 20

pump_mode: fd           # the gear pump is fixed displacement (the plant's supply is section 'supply')

supply:                 # one pump for all twelve valves (spec 1.3, 3.2 'Apply the supply limit')
  type: fixed_displacement
  flow: 0.98e-3         # m^3/s [D] Dowty P3146 at the motor's 1470 rpm (1.0e-3 at 1500 rpm)
  relief_pressure: 9.0e6  # Pa [T] relief setting of the quadruped tests (OCR '9IMPa', spec 1.3)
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
  osff:                 # the OSFFPID's model: the catalogue valve (set N, 5.7a at 9 MPa) of the plant's valve set
                        # N_tight; areas, leakage and friction as 'known' (the leg's calibrated valve gain of set C
                        # comes from Table 4.1's voltage levels, which the quadruped has no counterpart of)
    friction_model: coulomb   # F_c sgn + alpha_v (4.5d)

rig:                    # the emulated real quadruped
  valve_set: N_tight    # docs/quadruped_plant.md "Valve set": N_tight (catalogue valve, no piston leak, thesis 2.6);
                        # the leg's sets C and N make this rig fall at the thesis' gains (measured there)
  valve_sets:
    N_tight:            # set N's catalogue valve with c_lc = 0 [T 2.6: leakage past the servo-grade pistons neglected]
      cylinder: {piston_leakage_coefficient: 0.0}
    N:                  # nominal: the catalogue valve, c_lc [A] 1.2e-11 (spec 3.3)
      cylinder: {piston_leakage_coefficient: 1.2e-11}
    C:                  # calibrated on the leg's Table 4.1 [A] (spec 3.3, 5.3): effective valve gain ~1.5 V s/m
      valve: {valve_coefficient_a: 1.5e-7, valve_coefficient_b: 1.5e-7}
      cylinder: {piston_leakage_coefficient: 3.3e-11}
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
  type: quadruped_body  # ehas_plant.rig.quadruped_mechanism, physics ehas_plant.physics.mechanisms.quadruped_body
  geometry:             # ehas_kinematics.quadruped.QuadrupedGeometry; strokes: the cylinders'
    leg:                # the serial leg's LegGeometry (spec 1.1, Table 2.2), as serial_leg.yaml
      hk: 0.350           # m [T]
      kf: 0.470           # m [T]
      hl_c: 0.125         # m [R]
      kl_c: 0.320         # m [R]
      kl_r: 0.060         # m [R]
      hu_c: 0.330         # m [R]
      hu_r: 0.060         # m [R]
      au_c: 0.212         # m [R]
      x_h: 0.0            # m [R] spec 7 G1
      z_h: -0.280         # m [R]
      closed_length_lower: 0.3012   # m [A] spec 7 G2
      closed_length_upper: 0.3188   # m [A]
      kc_l: 0.134         # m [R]
      hc_u: 0.157         # m [R]
      cap_to_body_com: 0.114    # m [R]
      rod_to_piston_com: 0.185  # m [R]
      knee_branch: 1
      initial_alpha: 0.46425758103   # rad [T] 26.6 deg
      initial_beta: 0.64577182324    # rad [T] 37.0 deg
    transverse:         # spec 1.4 [A]
      at_c: 0.300
      at_r: 0.120
      closed_length: 0.29875    # m [A] rest roll at mid-stroke
    masses:             # spec 1.2, Table 2.2 read as kg (7 G3): the plant's masses and the COM estimate's
      body_mass: 60.0           # kg [A] spec 1.2 (range 40-130 kg)
      upper_member_mass: 3.6
      lower_member_mass: 2.5
      lower_cylinder_body_mass: 2.4
      lower_piston_mass: 0.4
    anchor_spacing_x: 0.800     # m [A] S0
    anchor_spacing_y: 0.500     # m [A] B
    foot_offset: 0.100          # m [A] b
    anchor_height: 0.9785       # m [A] z_a
    knee_layout: all_forward    # [A] sigma_j = +1 (spec 1.4)
    roll_model: exact           # spec 2.5 (the plant's roll is always the exact rotation)
  bodies:               # inertias [A] (ehas_plant.rig.quadruped_mechanism.QuadrupedBodies)
    body_inertia_x: 1.3625      # kg m^2 [A] 60 kg box 0.8 x 0.5 x 0.15 m
    body_inertia_y: 3.3125
    body_inertia_z: 4.45
    upper_member_inertia: 0.03675         # kg m^2 [A] slender rods m l^2/12 (as serial_leg.yaml)
    lower_member_inertia: 0.04602
    lower_cylinder_body_inertia: 0.01814
    lower_piston_inertia: 0.00302
  contact:              # spec 8 [A]: stiff foot-ground springs with damping, Coulomb friction regularised by the pad's compliance
    stiffness: 1.0e6            # N/m
    damping: 2.0e3              # N s/m
    damping_depth: 1.0e-4       # m (damping fades in: continuous at touchdown)
    friction_coefficient: 0.8   # rubber pad on the floor
    tangential_stiffness: 1.0e5 # N/m: the pad's bristles (no creep below mu F_n)
    tangential_damping: 300.0   # N s/m
    friction_onset_force: 10.0  # N: friction fades in with the normal force
    ground_height: 0.0          # m
  hose:                 # spec 1.2 [A]: slowly varying 0-50 N per axis, off by default (--set mechanism.hose.enabled=true)
    enabled: false
    amplitude_x: 50.0
    amplitude_y: 50.0
    amplitude_z: -50.0
    frequency: 0.05
    seed: 20240610
  gravity: 9.81
  suspended: false      # [A] true: the body held still in the air (spec 4.5 initialisation)

actuators:              # leg-major (ehas_kinematics.quadruped.ACTUATOR_NAMES); all as the leg's valves
  - name: lower_1       # leg 1 (RF)
  - name: upper_1
  - name: transverse_1
  - name: lower_2       # leg 2 (LB)
  - name: upper_2
  - name: transverse_2
  - name: lower_3       # leg 3 (RB)
  - name: upper_3
  - name: transverse_3
  - name: lower_4       # leg 4 (LF)
  - name: upper_4
  - name: transverse_4

graph:                  # how ./ehas run places the nodes (--arrangement overrides): twelve valves in one container
  arrangement: composed-all   # (issue 9's measured choice: docs/timing.md, the scaling table)

controller:             # (issue 10, controllers) the valves' laws; the selected one is --controller {pid,osffpid}
  type: pid
  gain_sets:            # [T] spec 3.5, the quadruped's sets, chosen by hand in the thesis ("lower gains give larger
                        # errors"), one per law, on every lower and upper valve; 'controller.gains' (e.g. --set
                        # controller.gains.kp=12) overrides the selected law's key by key, 'actuators[i].controller.gains' per valve
    pid: {kp: 25.0, ki: 15.0, kd: 0.2}
    osffpid: {kp: 10.0, ki: 5.0, kd: 0.1}
  valve_polarity: negative_extends        # spec 0.2: v_b = -PID(e)
  integral_start: holding                 # [A] the run starts standing under control: each integral where its valve
                                          # holds the rest (a 0 V start sags before the integrals build; docs/quadruped.md)
  feedforward: servo                      # the servo OSFF (4.4, 4.7a-o, 5.7a-c) of OSFFPID
  phase_modes:          # per-phase laws (ehas_plant.rig.description.PhaseModes, ehas_control.laws.phased; spec 3.5, 4.5, 8)
    transverse_law: pid                   # [T] spec 3.5: the transverse valves on PID only, always (they hold position)
    transverse_gains: {kp: 25.0, ki: 15.0, kd: 0.2}   # [A] spec 3.5: not stated; the quadruped's PID set
    ramp_law: pid                         # [T] spec 3.5, 4.5: the initialization ramp (and the hold) on PID
    ramp_gains: current_run               # [T] spec 3.5: "with the gains of the current run" (option pid_set)
    handover: bumpless                    # [A] the integral back-calculated at a law switch (option carry)

plan:                   # the body and foot plan (ehas_kinematics.plans.body.QuadrupedPlanSettings, spec 4.2-4.5);
                        # --plan {heave,walk_representative,static_walk}, --freq (heave), --set plan.<key>=...
  type: heave           # 40 mm body heave, all feet grounded (spec 4.2)
  heave_length: 0.040   # m [T] l_com (the body goes down 40 mm and back, spec 7 M4)
  frequency: 0.1        # Hz [T] 0.1, 0.2
  cycles: 3             # [A] not stated (spec 4.2, 7 K5)
  settle_time: 10.0     # s [A] the standing pose held under control first (heave, standing static walk)
  stride: 0.160         # m [T] s_f (spec 4.5)
  lift: 0.070           # m [T] s_z
  phase_time: 5.0       # s [T] T per phase (T_SW/6 in the static walk)
  swing_blend: 0.25     # [A] a_f, not given (spec 4.5, 7 K5)
  body_blend: 0.5       # [T] purely sinusoidal body X (5.2a)
  lift_profile: sine    # [T] 2.11h
  dwell: 1.0            # s [T] representative experiment, between phases 1 and 2
  init_time: 10.0       # s [T] T_i, initialization ramp, robot suspended (5.8a,b)
  hold_time: 5.0        # s [T] tau_h, hold (lowered by hand)
  init_mode: literal    # spec 4.5 (option centred, 7 K3)
  gait_cycles: 1        # [A] static-walk cycles
  static_walk_start: initialization   # [A] the only documented way into the parallelogram (option standing)
  static_walk_dwell: 0.0              # s (none in Fig. 2.15)
  stroke_margin: 0.002                # m [A] every planned stroke this far from its ends
  required_support_margin: 0.0        # m [A] strictly inside the support triangle (spec 4.4)
  support_margin_kind: body_line_x    # spec 4.4 X-margin (option edge_distance)
  support_com: estimate               # [A] COM of body and links (option body_centre)
