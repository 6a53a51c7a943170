"""The thesis' tables and figures reproduced on the emulated rigs, and the reports of identification,
stability and condition monitoring."""
