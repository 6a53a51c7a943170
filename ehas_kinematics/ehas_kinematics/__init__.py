"""Demand generation, inverse/forward kinematics and motion-plan publisher."""


# console entry points (setup.py): the process starts and makes its DDS participant before the node's
# module is imported (ehas_plant.runtime.launch)


def motion_planner() -> None:
    from ehas_plant.runtime.launch import launch
    launch('ehas_kinematics.planner_node')


def forward_kinematics() -> None:
    from ehas_plant.runtime.launch import launch
    launch('ehas_kinematics.fk_node')
