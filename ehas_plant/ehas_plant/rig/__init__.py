"""The rig description: a rig YAML loaded, validated and typed (no physics, no rclpy)."""
