"""Valve controllers of the thesis (PI, PID, CFFPI, OSFFPI, OSFFPID; proportional and servo-valve OSFF), parameter identification and stability analysis."""


# console entry points (setup.py): the process starts and makes its DDS participant before the node's
# module is imported (ehas_plant.runtime.launch)


def valve_controller() -> None:
    from ehas_plant.runtime.launch import launch
    launch('ehas_control.controller_node')
