"""Plant physics: actuator kernels, the shared supply, mechanisms and the plant that steps them as one.

See :mod:`ehas_plant.physics.plant` (``make_plant``). This package imports nothing itself: a light module of
it (the ageing profiles, the component laws) does not load the compiled stepper.
"""
