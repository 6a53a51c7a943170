"""Valve controllers of the thesis (PI, CFFPI, OSFFPI), parameter identification and stability analysis."""
