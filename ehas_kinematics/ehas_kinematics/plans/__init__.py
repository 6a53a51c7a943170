"""Motion plans: the demand sinusoid, the foot plans of the leg, the body plans and gait of the quadruped,
and the per-actuator plan every rig runs. No rclpy."""
