"""Emulated electrohydraulic rig: cylinder, valve and pump physics, LVDT and transducer models, cRIO-like I/O module."""
