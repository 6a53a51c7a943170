"""The node runtime shared by every rig node: spin, routes, parameters, codecs, guards (imports rclpy
where it must; the core modules never import this)."""
