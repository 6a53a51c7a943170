"""Rig configurations, bringup, MCAP recorder, replay, analysis and the ehas command line."""


# console entry points (setup.py): the process starts and makes its DDS participant before the node's
# module is imported (ehas_plant.runtime.launch)


def recorder() -> None:
    from ehas_plant.runtime.launch import launch
    launch('ehas_bringup.recording.recorder_node')


def rig_container() -> None:
    """The composed arrangements' process (:mod:`ehas_bringup.rig_container`), ended as a node's own process
    is (:func:`ehas_plant.runtime.launch.end_process`)."""
    from ehas_plant.runtime.launch import end_process
    from ehas_plant.runtime.start import without_code_generator
    without_code_generator()
    from .rig_container import main
    end_process(main())
