"""Valve controllers of the thesis (PI, PID, CFFPI, OSFFPI, OSFFPID; proportional and servo-valve OSFF), parameter identification and stability analysis."""
