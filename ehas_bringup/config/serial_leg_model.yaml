# Identification-model variant of the serial leg (thesis sec. 4.6, spec manipulators 3.7; docs/identification.md
# "Serial leg"). It extends serial_leg.yaml and changes only what the identification model of
# ehas_control.identification.leg_kernel does not have, so a friction identification on a recording of it has
# a known answer:
# * no sensor noise (the LVDT reading keeps only its 16-bit A/D quantisation);
# * a stiff relief valve: the supply sits at the relief setting (the model's P_p = P_RV, spec 3.1 item 2)
#   instead of 0.05 MPa above it;
# * true friction (4.5d) away from the thesis' 22.5 N / 259.5 N s/m (the bounds' middle is neither), so an
#   estimate that stays at the thesis values or mid-bounds fails the test.
# What stays: compressible chambers (beta 1.3 GPa; the model is incompressible), the links' rigid-body
# dynamics (the model takes them as the inverse-dynamics load along the recorded strokes), the tanh friction
# (as the model's, v_f = 1 mm/s), the stiff end stops (not reached).
extends: serial_leg
name: serial_leg_model
description: serial leg whose rig has the friction identification model's structure (thesis sec. 4.6)

known:
  friction: {coulomb: 32.0, viscous: 340.0}   # N, N s/m [A] true friction of this rig (both actuators): both
                                              # >= 8 % of their bound range from its middle (5-70 N, 50-800 N s/m)

supply:
  relief_gradient: 1.96e-6   # m^3/(s Pa) [A] 100x the rig's: the relief passes the pump flow 0.5 kPa above its setting

rig:
  sensors:
    lvdt_noise: 0.0
    pressure_noise: 0.0
    flow_noise: 0.0
