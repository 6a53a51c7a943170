"""Rig-file description of a plant's mechanism (section ``mechanism``): what turns the strokes into loads.

* ``spring_mass`` (the single-cylinder bench, thesis 2.1a-c): each actuator's rod carries its
  own mass and spring (``cylinder.mass``, ``spring_rate``, ``spring_preload``); no coupling.
* ``leg_links`` (the serial leg, spec manipulators 1.1, 1.2, 2.7): the two links, the lower
  cylinder's body and piston (and optionally the upper cylinder's), gravity, an optional floor;
  actuators named ``lower`` and ``upper``. Geometry: :class:`ehas_kinematics.leg.LegGeometry`.

* ``quadruped_body`` (the quadruped, spec manipulators 1.2, 1.4, 2.4, 2.5, 8): the body on four legs and
  their foot contacts, twelve actuators (:mod:`ehas_plant.rig.quadruped_mechanism`); a third type of the
  same coupled plant, not a third plant.
No physics here (:mod:`ehas_plant.physics`).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from .schema import param

__all__ = ['MECHANISM_TYPES', 'LegBodies', 'FloorContact', 'LegMechanism', 'leg_mechanism_from_dict']

MECHANISM_TYPES = ('spring_mass', 'leg_links', 'quadruped_body')


@dataclass(frozen=True, kw_only=True)
class LegBodies:
    """Masses [kg] and inertias about their own COM [kg m^2] of the leg's bodies (spec 1.1, 1.2; 7 G3, G4).

    The COM positions of the members and of the lower cylinder's parts are in the
    geometry (hc_u, kc_l, cap_to_body_com, rod_to_piston_com); the upper cylinder's here.
    """

    upper_member_mass: float = param(unit='kg', doc='W_u, upper member M (h-k), COM at hc_u', ref='Table 2.2, spec 1.1, 7 G3', minimum=0)
    upper_member_inertia: float = param(unit='kg m^2', doc='inertia of M about its COM [A]', minimum=0)
    lower_member_mass: float = param(unit='kg', doc='W_l, lower member L (k-f, with the foot), COM at kc_l', ref='Table 2.2, spec 1.1, 7 G3', minimum=0)
    lower_member_inertia: float = param(unit='kg m^2', doc='inertia of L about its COM [A]', minimum=0)
    lower_cylinder_body_mass: float = param(unit='kg', doc='W_c, lower cylinder body (barrel), COM at l_c c_c from its cap pin', ref='Table 2.2, spec 1.1', minimum=0)
    lower_cylinder_body_inertia: float = param(unit='kg m^2', doc='inertia of the lower cylinder body about its COM [A]', minimum=0)
    lower_piston_mass: float = param(unit='kg', doc='W_p, lower piston + rod, COM at l_r c_p from its rod pin', ref='Table 2.2, spec 1.1', minimum=0)
    lower_piston_inertia: float = param(unit='kg m^2', doc='inertia of the lower piston + rod about its COM [A]', minimum=0)
    upper_cylinder_body_mass: float = param(0.0, unit='kg', doc='upper cylinder body (the thesis does not use it, spec 7 G4)', ref='spec 7 G4', minimum=0)
    upper_cylinder_body_inertia: float = param(0.0, unit='kg m^2', doc='inertia of the upper cylinder body about its COM [A]', minimum=0)
    upper_cap_to_body_com: float = param(0.0, unit='m', doc='upper cap pin u_c -> COM of the upper cylinder body, along u_c->u_r [A]', minimum=0)
    upper_piston_mass: float = param(0.0, unit='kg', doc='upper piston + rod (the thesis does not use it, spec 7 G4)', ref='spec 7 G4', minimum=0)
    upper_piston_inertia: float = param(0.0, unit='kg m^2', doc='inertia of the upper piston + rod about its COM [A]', minimum=0)
    upper_rod_to_piston_com: float = param(0.0, unit='m', doc='upper rod pin u_r -> COM of the upper piston + rod, along u_r->u_c [A]', minimum=0)


@dataclass(frozen=True, kw_only=True)
class FloorContact:
    """Optional floor under the foot [A] (spec manipulators 8: off on the serial bench, foot in the air)."""

    enabled: bool = param(False, unit='', doc='floor contact on the foot tip')
    clearance: float = param(0.0, unit='m', doc='floor height below the rest foot z_f0 (0: the floor at the initial foot height, spec 8)')
    stiffness: float = param(1.0e6, unit='N/m', doc='push-only normal contact stiffness [A] (spec 8: e.g. 1e6)', minimum=0, exclusive_minimum=True)
    damping: float = param(2.0e3, unit='N s/m', doc='normal contact damping [A]', minimum=0)


@dataclass(frozen=True, kw_only=True)
class LegMechanism:
    """The serial leg as a mechanism: geometry (LegGeometry), bodies, gravity, floor."""

    geometry: Any
    bodies: LegBodies
    gravity: float = param(9.81, unit='m/s^2', doc='gravitational acceleration g (along -z)', minimum=0)
    floor: FloorContact = FloorContact()


def leg_mechanism_from_dict(data: Any, path: str = 'mechanism', stroke: float | None = None) -> LegMechanism:
    """Build a :class:`LegMechanism` (the geometry's ``stroke`` defaults to the cylinders' ``stroke``)."""
    from ehas_kinematics.leg import LegGeometry

    from ..errors import ConfigError
    from .schema import from_dict
    if not isinstance(data, dict):
        raise ConfigError(f'{path!r}: expected a mapping, got {type(data).__name__}')
    extra = sorted(set(data) - {'type', 'geometry', 'bodies', 'gravity', 'floor'})
    if extra:
        raise ConfigError(f'{path!r}: unknown key(s) {extra}; valid keys are '
                          f"['bodies', 'floor', 'geometry', 'gravity', 'type']")
    geo = dict(data.get('geometry') or {})
    if stroke is not None:
        if 'stroke' in geo and abs(float(geo['stroke']) - stroke) > 1e-12:
            raise ConfigError(f"parameter '{path}.geometry.stroke' = {geo['stroke']} m differs from the cylinders' "
                              f'stroke {stroke} m')
        geo.setdefault('stroke', stroke)
    geometry = from_dict(LegGeometry, geo, f'{path}.geometry')
    if 'bodies' not in data:
        raise ConfigError(f"missing parameter '{path}.bodies' (the leg's masses and inertias)")
    bodies = from_dict(LegBodies, data['bodies'], f'{path}.bodies')
    rest = {k: v for k, v in data.items() if k in ('gravity',)}
    floor = from_dict(FloorContact, data.get('floor') or {}, f'{path}.floor')
    gravity = from_dict(_Gravity, rest, path).gravity
    return LegMechanism(geometry=geometry, bodies=bodies, gravity=gravity, floor=floor)


@dataclass(frozen=True, kw_only=True)
class _Gravity:
    gravity: float = param(9.81, unit='m/s^2', doc='gravitational acceleration g (along -z)', minimum=0)
