# Condition-monitoring demonstration (thesis sec. 4.6, issue 4): the single-cylinder bench whose
# piston clearance opens at t = 4 s. The true rig gains a laminar cross-port leak c_lc (4.7j,k)
# while the controller keeps its Table 3.3 model, so the feedback has to supply the bias flow.
#   ./ehas run --rig single_cylinder_piston_wear      (8 cycles of 1 Hz, OSFFPI, recorded)
#   ./ehas analyze runs/<run>/run.mcap                 (condition trend, condition.png)
# The controller node publishes valve_controller/cylinder/condition on /diagnostics: OK for the
# baseline cycles, WARN one cycle after the onset, ERROR the next, cause "piston clearance".
extends: single_cylinder
name: single_cylinder_piston_wear
description: single-cylinder bench whose piston clearance opens at 4 s (condition monitoring demo)

rig:
  ageing:
    fault_time: 4.0                   # s: the start of cycle 4 at 1 Hz (cycles 1-2 are the monitor's baseline)
    fault_piston_leakage: 3.0e-11     # m^3/(s Pa): 3e-5 m^3/s at 1 MPa across the piston [A]

demand: {cycles: 8}
