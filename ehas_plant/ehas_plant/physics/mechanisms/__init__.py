"""Mechanisms of the coupled stepper: what turns the actuators' strokes into loads (the serial leg's
links, the quadruped body on four feet)."""
