"""Plant physics: actuator kernels, the shared supply, mechanisms and the plant that steps them as one.

``from ehas_plant.physics import make_plant``; see :mod:`ehas_plant.physics.plant`.
"""
from .plant import BenchPlant, CoupledPlant, PlantState, make_plant

__all__ = ['make_plant', 'PlantState', 'BenchPlant', 'CoupledPlant']
