# Condition-monitoring demonstration (thesis sec. 4.6, issue 4): the single-cylinder bench whose
# valve leakage coefficients c_lA, c_lB (2.3c,d) step to ten times their value at t = 4 s (worn
# metering lands), while the controller keeps the catalogue values of Table 3.1.
#   ./ehas run --rig single_cylinder_valve_wear       (8 cycles of 1 Hz, OSFFPI, recorded)
#   ./ehas analyze runs/<run>/run.mcap                 (condition trend, condition.png)
extends: single_cylinder
name: single_cylinder_valve_wear
description: single-cylinder bench whose valve leakage rises tenfold at 4 s (condition monitoring demo)

rig:
  ageing:
    fault_time: 4.0                   # s: the start of cycle 4 at 1 Hz (cycles 1-2 are the monitor's baseline)
    fault_leakage_factor: 10.0        # c_lA, c_lB x10 [A]

demand: {cycles: 8}
