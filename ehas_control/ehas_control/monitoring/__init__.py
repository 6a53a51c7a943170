"""Condition monitoring from the controller's own signals (thesis 4.6). No rclpy."""
