"""Control laws of the thesis: feedback (3.1a, 3.1c), CFF, OSFF (proportional and servo valve) and the
controllers that combine them. No rclpy."""
