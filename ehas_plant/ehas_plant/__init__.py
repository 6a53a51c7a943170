"""Emulated electrohydraulic rig: cylinder, valve and pump physics, LVDT and transducer models, cRIO-like I/O module."""


# console entry points (setup.py): the process starts and makes its DDS participant before the node's
# module is imported (ehas_plant.runtime.launch)


def plant() -> None:
    from ehas_plant.runtime.launch import launch
    launch('ehas_plant.plant_node')


def io_module() -> None:
    from ehas_plant.runtime.launch import launch
    launch('ehas_plant.io_node')
