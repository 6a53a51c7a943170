"""Demand generation, inverse/forward kinematics and motion-plan publisher."""
