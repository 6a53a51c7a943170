"""The rig's instruments: the analog sensors (LVDT, pressure transducer, flowmeter) and the cRIO-like
I/O module (A/D, D/A, clamp, watchdog; thesis sec. 2.2). No rclpy."""
