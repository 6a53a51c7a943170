"""Stability of the feedforward-feedback loops: the extended Routh test (thesis 3.6-3.8) and the servo-valve
OSFFPID linearisation (thesis 4.10a-g). No rclpy."""
