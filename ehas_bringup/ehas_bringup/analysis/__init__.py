"""Analysis of recorded runs: per-tick arrays, the thesis indices, calibration of the rig effects."""
